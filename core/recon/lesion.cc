// Lesion localisation by colour; see lesion.h.
#include "core/recon/lesion.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/staged_dir.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/image_io.h"
#include "core/recon/reconstruct.h"

namespace resectar::recon {

namespace fs = std::filesystem;
using nlohmann::json;

ColourRange ParseColourRange(const std::string& text) {
  if (text == "blue") return {200, 250, 110, 40};
  if (text == "green") return {90, 160, 90, 40};
  ColourRange c;
  char dash = 0, comma1 = 0, comma2 = 0;
  std::istringstream in(text.rfind("hsv:", 0) == 0 ? text.substr(4) : std::string());
  if (!(in >> c.h_min_deg >> dash >> c.h_max_deg >> comma1 >> c.s_min >> comma2 >> c.v_min) || dash != '-' || comma1 != ',' ||
      comma2 != ',' || !(in >> std::ws).eof())
    throw base::InputError("--colour \"" + text + "\": expected blue, green or hsv:H1-H2,SMIN,VMIN (H in degrees, S and V 0–255)");
  if (c.h_min_deg < 0 || c.h_min_deg > 360 || c.h_max_deg < 0 || c.h_max_deg > 360 || c.s_min < 0 || c.s_min > 255 ||
      c.v_min < 0 || c.v_min > 255)
    throw base::InputError("--colour \"" + text + "\": H must be within 0–360 degrees, S and V within 0–255");
  return c;
}

void LocalizeOptions::Declare(base::OptionSet& set) {
  set.String("colour", colour, "the lesion's colour: blue, green or hsv:H1-H2,SMIN,VMIN (H in degrees)");
  set.Int("min-pixels", min_pixels, "px", "the smallest patch of the colour that counts as seen", {1, 1000000});
  set.Double("max-reprojection", max_reprojection_px, "px", "a view whose patch centre misses the triangulated centre by more is dropped",
             {0.1, 100});
  set.Double("min-angle", min_angle_deg, "deg", "the widest angle between the used views' rays must reach this", {0, 90});
}

bool LocalizeOptions::Check() const {
  RESECTAR_CHECK_OPTION(min_pixels >= 1);
  RESECTAR_CHECK_OPTION(max_reprojection_px > 0);
  RESECTAR_CHECK_OPTION(min_angle_deg >= 0 && min_angle_deg < 90);
  return true;
}

bool NearestPointToRays(const std::vector<Eigen::Vector3d>& centres, const std::vector<Eigen::Vector3d>& directions,
                        Eigen::Vector3d* point) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < centres.size(); ++i) {
    const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - directions[i] * directions[i].transpose();
    A += P;
    b += P * centres[i];
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(A);
  if (centres.size() < 2 || eig.eigenvalues()(0) < 1e-6 * std::max(1.0, eig.eigenvalues()(2))) return false;
  *point = A.ldlt().solve(b);
  return point->allFinite();
}

namespace {

struct View {
  int frame = 0;
  std::string image;
  Eigen::Isometry3d camera_from_world;
  bool found = false;
  int pixels = 0;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  std::vector<cv::Point> outline;
  double reprojection_px = -1;
  bool used = false;
};

// The colour's mask of a BGR image: hue in range (wrapping), saturation and value above their
// minima, opened by a 2 px disc.
cv::Mat ColourMask(const cv::Mat& bgr, const ColourRange& c) {
  cv::Mat hsv;
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);  // H in 0–179 (2° steps)
  const int h0 = static_cast<int>(std::floor(c.h_min_deg / 2.0)), h1 = static_cast<int>(std::ceil(c.h_max_deg / 2.0));
  cv::Mat mask;
  if (h0 <= h1) {
    cv::inRange(hsv, cv::Scalar(h0, c.s_min, c.v_min), cv::Scalar(std::min(h1, 179), 255, 255), mask);
  } else {
    cv::Mat a, b;
    cv::inRange(hsv, cv::Scalar(h0, c.s_min, c.v_min), cv::Scalar(179, 255, 255), a);
    cv::inRange(hsv, cv::Scalar(0, c.s_min, c.v_min), cv::Scalar(h1, 255, 255), b);
    mask = a | b;
  }
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(5, 5)));
  return mask;
}

Eigen::Vector2d Project(const Eigen::Matrix3d& K, const Eigen::Isometry3d& T, const Eigen::Vector3d& X) {
  const Eigen::Vector3d q = K * (T * X);
  return q.head<2>() / q.z();
}

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI;
}

}  // namespace

LocalizeResult RunLocalize(const fs::path& case_dir, const LocalizeOptions& options, const base::Progress& progress) {
  base::CheckOptions(options, "localize");
  const ColourRange colour = ParseColourRange(options.colour);
  const io::CaseManifest m = io::LoadCase(case_dir);
  const fs::path keyframes_json = case_dir / "keyframes" / "keyframes.json";
  if (!fs::exists(keyframes_json))
    throw base::InputError(keyframes_json.string() + " is not there: localize needs posed keyframes (run reconstruct)");
  const std::vector<KeyframeRecord> keyframes = ReadKeyframes(case_dir);
  if (keyframes.size() < 2)
    throw base::InputError(keyframes_json.string() + ": " + std::to_string(keyframes.size()) +
                           " posed keyframe(s); localize needs at least two");
  const io::Calibration calibration = io::ReadCalibration(case_dir / m.calibration);
  const Eigen::Matrix3d K = ReadKeyframeCamera(case_dir, calibration.left.K).K;

  LocalizeResult result;
  result.inputs = {"keyframes/keyframes.json"};
  std::vector<View> views;
  for (std::size_t i = 0; i < keyframes.size(); ++i) {
    progress.Report(0.8 * i / keyframes.size(), "segmenting keyframe " + std::to_string(keyframes[i].frame));
    progress.ThrowIfCancelled();
    View v;
    v.frame = keyframes[i].frame;
    v.image = keyframes[i].image;
    v.camera_from_world = keyframes[i].camera_from_world;
    const fs::path image = case_dir / keyframes[i].image;
    const cv::Mat bgr = cv::imread(image.string(), cv::IMREAD_COLOR);
    if (bgr.empty()) throw base::IoError(image.string(), "cannot be read as an image");
    const cv::Mat mask = ColourMask(bgr, colour);
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(mask, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
    int best = -1;
    double best_area = 0;
    for (std::size_t c = 0; c < contours.size(); ++c) {
      const double a = cv::contourArea(contours[c]);
      if (a > best_area) best_area = a, best = static_cast<int>(c);
    }
    if (best >= 0) {
      // The patch's pixels (its filled outline), their centroid.
      cv::Mat patch = cv::Mat::zeros(mask.size(), CV_8U);
      cv::drawContours(patch, contours, best, cv::Scalar(255), cv::FILLED);
      patch &= mask;
      const cv::Moments mo = cv::moments(patch, true);
      v.pixels = static_cast<int>(mo.m00);
      if (v.pixels >= options.min_pixels) {
        v.found = true;
        v.centroid = Eigen::Vector2d(mo.m10 / mo.m00, mo.m01 / mo.m00);
        v.outline = contours[best];
      }
    }
    views.push_back(std::move(v));
  }
  progress.Report(0.85, "triangulating");
  std::vector<int> used;
  for (int i = 0; i < static_cast<int>(views.size()); ++i)
    if (views[i].found) used.push_back(i);
  json views_json = json::array();
  auto finish_views = [&]() {
    for (const View& v : views) {
      json j = {{"frame", v.frame}, {"found", v.found}, {"pixels", v.pixels}, {"used", v.used}};
      if (v.found) j["centroid_px"] = {v.centroid.x(), v.centroid.y()};
      if (v.reprojection_px >= 0) j["reprojection_px"] = v.reprojection_px;
      views_json.push_back(j);
    }
    result.metrics["views"] = views_json;
    result.metrics["views_found"] = static_cast<int>(std::count_if(views.begin(), views.end(), [](const View& v) { return v.found; }));
    result.metrics["views_used"] = static_cast<int>(used.size());
  };
  if (used.size() < 2) {
    finish_views();
    result.message = "the colour " + options.colour + " was seen in " + std::to_string(used.size()) + " of " +
                     std::to_string(views.size()) + " keyframes (patches of ≥ " + std::to_string(options.min_pixels) +
                     " px); localize needs two: is the lesion in view of the exploration, and is the colour right?";
    return result;
  }
  // Least-squares rays, the worst view dropped while it misses by more than the limit.
  Eigen::Vector3d X = Eigen::Vector3d::Zero();
  const Eigen::Matrix3d Kinv = K.inverse();
  for (;;) {
    std::vector<Eigen::Vector3d> c, d;
    for (int i : used) {
      const Eigen::Isometry3d world_from_camera = views[i].camera_from_world.inverse();
      c.push_back(world_from_camera.translation());
      d.push_back((world_from_camera.linear() * (Kinv * views[i].centroid.homogeneous())).normalized());
    }
    if (!NearestPointToRays(c, d, &X)) {
      used.clear();
      break;
    }
    int worst = -1;
    double worst_px = 0;
    for (int i : used) {
      const double e = (views[i].camera_from_world * X).z() > 0 ? (Project(K, views[i].camera_from_world, X) - views[i].centroid).norm()
                                                                 : 1e9;
      if (e > worst_px) worst_px = e, worst = i;
    }
    if (worst_px <= options.max_reprojection_px || used.size() <= 2) {
      if (worst_px > options.max_reprojection_px) used.clear();
      break;
    }
    used.erase(std::find(used.begin(), used.end(), worst));
  }
  double angle = 0;
  for (int a : used)
    for (int b : used) {
      const Eigen::Vector3d ca = views[a].camera_from_world.inverse().translation(), cb = views[b].camera_from_world.inverse().translation();
      angle = std::max(angle, AngleDeg(ca - X, cb - X));
    }
  for (View& v : views) {
    if (v.found && (v.camera_from_world * X).z() > 0 && !used.empty())
      v.reprojection_px = (Project(K, v.camera_from_world, X) - v.centroid).norm();
  }
  for (int i : used) views[i].used = true;
  finish_views();
  if (used.size() < 2) {
    result.message = "the colour's patches in " + std::to_string(result.metrics["views_found"].get<int>()) +
                     " keyframes do not agree on one point (no two within " + std::to_string(options.max_reprojection_px) +
                     " px): a second patch of that colour, or the wrong colour?";
    return result;
  }
  if (angle < options.min_angle_deg) {
    result.message = "the lesion was seen from only " + std::to_string(angle) + "° apart (≥ " + std::to_string(options.min_angle_deg) +
                     "° needed to place it in depth)";
    return result;
  }

  // The reference frame's scale: the registration's, else a stereo reconstruction's.
  double scale = 0;
  std::string scale_source = "none";
  const fs::path reg = case_dir / "registration" / "result.json";
  if (fs::exists(reg)) {
    const json rj = json::parse(base::ReadFileBytes(reg), nullptr, false);
    if (rj.is_object() && rj.value("status", "") == "ok" && rj.value("scale_mm_per_sfm_unit", 0.0) > 0) {
      scale = rj["scale_mm_per_sfm_unit"].get<double>();
      scale_source = "registration";
      result.inputs.push_back("registration/result.json");
    }
  }
  if (scale <= 0) {
    scale = ReadKeyframeCamera(case_dir, K).stereo_scale;
    if (scale > 0) scale_source = "stereo";
  }
  if (scale <= 0)
    result.warnings.push_back("the reconstruction has no scale yet (mono, not registered): the centre is in SfM units only");

  json out = {{"schema_version", 1},
              {"colour", options.colour},
              {"centre_world", {X.x(), X.y(), X.z()}},
              {"frame", "centre_world: the SfM world of keyframes.json; centre_reference_mm: the reference frame (the world × s, DESIGN.md §4)"},
              {"scale_mm_per_sfm_unit", scale},
              {"scale_source", scale_source},
              {"triangulation_angle_deg", angle},

              {"views", views_json}};
  if (scale > 0) out["centre_reference_mm"] = {scale * X.x(), scale * X.y(), scale * X.z()};
  std::vector<double> repro;
  for (int i : used) repro.push_back(views[i].reprojection_px);
  out["reprojection_rms_px"] = std::sqrt(std::inner_product(repro.begin(), repro.end(), repro.begin(), 0.0) / repro.size());

  progress.Report(0.9, "writing lesion/");
  base::ResultTransaction tx("localize");
  const fs::path stage = tx.Stage(case_dir / "lesion");
  base::WriteFileAtomic(stage / "lesion.json", out.dump(2) + "\n");
  // The check image: the keyframe with the largest used patch, its outline, the centre.
  int show = used.front();
  for (int i : used)
    if (views[i].pixels > views[show].pixels) show = i;
  cv::Mat check = cv::imread((case_dir / views[show].image).string(), cv::IMREAD_COLOR);
  cv::polylines(check, std::vector<std::vector<cv::Point>>{views[show].outline}, true, cv::Scalar(0, 255, 255), 1, cv::LINE_AA);
  const Eigen::Vector2d p = Project(K, views[show].camera_from_world, X);
  const cv::Point q(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
  cv::drawMarker(check, q, cv::Scalar(0, 255, 0), cv::MARKER_CROSS, 16, 2, cv::LINE_AA);
  cv::putText(check, "lesion: frame " + std::to_string(views[show].frame) + ", " + std::to_string(used.size()) + " views, " +
                         std::to_string(static_cast<int>(std::lround(angle))) + " deg",
              cv::Point(10, check.rows - 12), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  io::WriteImageAtomic(stage / "check.png", check);
  tx.Commit();
  result.ok = true;
  result.centre_world = X;
  result.outputs = {"lesion/lesion.json", "lesion/check.png"};
  result.metrics["centre_world"] = out["centre_world"];
  if (out.contains("centre_reference_mm")) result.metrics["centre_reference_mm"] = out["centre_reference_mm"];
  result.metrics["scale_source"] = scale_source;
  result.metrics["triangulation_angle_deg"] = angle;

  result.metrics["reprojection_rms_px"] = out["reprojection_rms_px"];
  result.message = "lesion placed from " + std::to_string(used.size()) + " of " + std::to_string(views.size()) + " keyframes";
  return result;
}

}  // namespace resectar::recon
