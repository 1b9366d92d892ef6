// `safety-volume` on a stereo case; see safety_case.h.
#include "core/track/safety_case.h"
#include "core/track/safety_layer.h"
#include "core/track/stereo_live.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <future>
#include <memory>
#include <numeric>
#include <set>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/format.h"
#include "core/base/file_util.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/base/staged_dir.h"
#include "core/base/stats.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/point_cloud.h"
#include "core/io/video.h"
#include "core/recon/stereo_depth.h"

namespace resectar::track {

namespace fs = std::filesystem;
using json = nlohmann::json;

// ------------------------------------------------------------------ files

SafetyArea ReadSafetyArea(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw base::IoError(path.string(), "cannot be read");
  json j;
  try {
    in >> j;
  } catch (const json::exception& e) {
    throw base::FormatError(path.string(), std::string("not JSON: ") + e.what());
  }
  SafetyArea a;
  try {
    a.frame = j.at("frame").get<int>();
    for (const json& p : j.at("polygon")) a.polygon.emplace_back(p.at(0).get<double>(), p.at(1).get<double>());
  } catch (const json::exception& e) {
    throw base::FormatError(path.string(), std::string("fields frame, polygon [[x, y], …]: ") + e.what());
  }
  if (a.frame < 0) throw base::FormatError(path.string(), "frame must be ≥ 0", "frame");
  if (a.polygon.size() < 3) throw base::FormatError(path.string(), "the polygon needs at least 3 vertices", "polygon");
  for (const auto& p : a.polygon)
    if (!p.allFinite()) throw base::FormatError(path.string(), "a vertex is not a finite number", "polygon");
  return a;
}

std::string SafetyAreaJson(const SafetyArea& a) {
  json poly = json::array();
  for (const auto& p : a.polygon) poly.push_back({p.x(), p.y()});
  return json{{"frame", a.frame}, {"polygon", poly}, {"pixels", "raw left image of that live-video frame"}}.dump(2) + "\n";
}

ToolTips ReadToolTips(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw base::IoError(path.string(), "cannot be read");
  std::string line;
  if (!std::getline(in, line) || line.rfind("frame,tool,x_mm,y_mm,z_mm", 0) != 0)
    throw base::FormatError(path.string(), "expected the header frame,tool,x_mm,y_mm,z_mm", "line 1");
  ToolTips tips;
  int number = 1;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty()) continue;
    std::stringstream ss(line);
    std::string c;
    std::vector<std::string> cells;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    if (cells.size() < 5) throw base::FormatError(path.string(), "expected 5 columns", "line " + std::to_string(number));
    try {
      const int frame = std::stoi(cells[0]), tool = std::stoi(cells[1]);
      const Eigen::Vector3d p(std::stod(cells[2]), std::stod(cells[3]), std::stod(cells[4]));
      if (!p.allFinite() || frame < 0) throw std::invalid_argument("range");
      tips[frame].emplace_back(tool, p);
    } catch (const std::exception&) {
      throw base::FormatError(path.string(), "not a frame, tool and finite tip", "line " + std::to_string(number));
    }
  }
  return tips;
}

// ------------------------------------------------------------------ options

void SafetyCaseOptions::Declare(base::OptionSet& set) {
  set.Path("area", area, "the safety area: area.json with the live-video frame and the polygon in raw left pixels");
  set.Flag("simulate", simulate, "take the safety area from a phantom's ground truth (a tissue patch near the image centre)");
  set.Int("frame", frame, "", "with --simulate: the live-video frame the area is drawn on", base::AtLeast(0));
  set.Double("radius", radius_mm, "mm", "with --simulate: radius of the simulated area's tissue patch", {2.0, 40.0});
  set.Path("tool-tips", tool_tips, "instrument tips per frame (CSV frame,tool,x_mm,y_mm,z_mm, left camera)");
  set.Enum("shape", shape,
           {{VolumeShape::kEllipsoid, "ellipsoid"}, {VolumeShape::kPca, "pca"}, {VolumeShape::kOffset, "offset"}},
           "the safety volume: ellipsoid (seed 000: camera axes), pca (aligned with the cloud), offset (the surface grown by --offset)");
  set.Double("offset", offset_mm, "mm", "margin of the offset surface", {0.0, 50.0});
  set.Double("near", near_mm, "mm", "the gauge's danger distance", {0.0, 100.0});
  set.Double("far", far_mm, "mm", "the gauge's warning distance", {0.1, 500.0});
  set.Int("height", height, "px", "reconstruction height (seed 000 §2.3: 288)", {64, 4096});
  set.Int("reconstruct-every", reconstruct_every, "",
          "0: reconstruct in a worker thread whenever it is free; N: every N-th frame on the loop (repeatable)", base::AtLeast(0));
  set.NoFlag("realtime", realtime, "do not pace the video at its frame rate (as a live scope would): run as fast as possible");
  set.Int("max-frames", max_frames, "", "stop after this many frames (0: to the end)", base::AtLeast(0));
  set.NoFlag("video", write_video, "do not write safety/overlay.avi");
}

bool SafetyCaseOptions::Check() const {
  if (area.empty() == !simulate) return base::internal::OptionCheckFailedWith("give one of --area FILE and --simulate");
  RESECTAR_CHECK_OPTION(frame >= 0 && radius_mm >= 2.0);
  RESECTAR_CHECK_OPTION(offset_mm >= 0 && near_mm >= 0 && far_mm > near_mm);
  RESECTAR_CHECK_OPTION(height >= 64);
  RESECTAR_CHECK_OPTION(reconstruct_every >= 0 && max_frames >= 0);
  return true;
}

namespace {

std::string Fmt(double v, int digits = 3) { return base::FixedOrEmpty(v, digits); }

double Ms(std::chrono::steady_clock::time_point a) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count();
}

// One reconstruction of the area: the volume, and the tracked corners' 3D positions at its frame.
struct Reconstruction {
  int frame = -1;
  std::shared_ptr<const SafetyVolume> volume;
  std::map<int, Eigen::Vector3d> corners;  // corner id → left camera of `frame` [mm], on the tissue
  std::vector<int> off_surface;            // corners more than 2 mm off the area's surface (instruments)
  double ms = 0.0, valid_fraction = 0.0;
  double coverage = 0.0;                   // share of the area's pixels the volume's surface covers
  std::string error;                       // why there is no volume
};

struct ReconstructionJob {
  int frame = 0;
  cv::Mat left, right, mask;
  std::vector<int> ids;
  std::vector<cv::Point2f> points;
  std::vector<Eigen::Vector2d> polygon;  // the area in this frame (raw left px, may leave the image)
  double prior_depth_mm = std::numeric_limits<double>::quiet_NaN();  // AreaSurface::prior_depth_mm
};

Reconstruction Reconstruct(const ReconstructionJob& job, const recon::StereoRectifier& rectifier,
                           const recon::StereoDepthOptions& depth_options, const SafetyVolumeOptions& volume_options,
                           const cv::Mat& K, const cv::Mat& D) {
  const auto t0 = std::chrono::steady_clock::now();
  Reconstruction r;
  r.frame = job.frame;
  try {
    // Specular highlights are left out of the area rather than filled: the refinement's planes
    // filled a highlight inside an area 60–200 mm behind the tissue (its superpixels hold too few
    // valid disparities), and the volume and gauge must rest on measured tissue only.
    cv::Mat mask = job.mask.clone();
    if (depth_options.mask_highlights) mask.setTo(0, recon::HighlightMask(job.left, depth_options));
    const recon::StereoDepthResult d = recon::ComputeStereoDepth(job.left, job.right, rectifier, mask, depth_options);
    r.valid_fraction = d.valid_fraction();
    // The surface on a grid of one matching-resolution pixel (in raw pixels).
    const int step = std::max(1, static_cast<int>(std::lround(1.0 / rectifier.scale())));
    AreaSurface s = SurfaceFromDepth(d.depth, mask, K, D, step);
    s.prior_depth_mm = job.prior_depth_mm;
    r.volume = std::make_shared<SafetyVolume>(std::move(s), volume_options);
    // Against the whole polygon, the part outside the image included: an area leaving the view
    // gives a reconstruction of its visible part only, which then does not replace the fuller
    // carried one (the coverage rule in RunSafetyVolume).
    std::vector<cv::Point2f> poly;
    for (const auto& p : job.polygon) poly.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
    const double area_pixels = poly.size() >= 3 ? std::abs(cv::contourArea(poly)) : cv::countNonZero(job.mask);
    r.coverage = area_pixels > 0 ? static_cast<double>(r.volume->surface().points.size()) * step * step / area_pixels : 0.0;
    std::vector<cv::Point2f> px;
    std::vector<int> ids;
    std::vector<float> z;
    for (std::size_t i = 0; i < job.points.size(); ++i) {
      const int x = static_cast<int>(std::lround(job.points[i].x)), y = static_cast<int>(std::lround(job.points[i].y));
      if (x < 0 || y < 0 || x >= d.depth.cols || y >= d.depth.rows) continue;
      const float depth = d.depth.at<float>(y, x);
      if (!(depth > 0)) continue;
      px.push_back(job.points[i]);
      ids.push_back(job.ids[i]);
      z.push_back(depth);
    }
    if (!px.empty()) {
      std::vector<cv::Point2f> n;
      cv::undistortPoints(px, n, K, D);
      for (std::size_t i = 0; i < n.size(); ++i) {
        const Eigen::Vector3d p(n[i].x * z[i], n[i].y * z[i], z[i]);
        if (r.volume->DistanceToSurface(p) > 2.0) {
          r.off_surface.push_back(ids[i]);
        } else {
          r.corners[ids[i]] = p;
        }
      }
    }
  } catch (const base::Error& e) {
    r.volume.reset();
    r.error = e.what();
  }
  r.ms = Ms(t0);
  return r;
}

// The rigid motion from the reconstruction's frame to the current one: PnP of the corners it placed in 3D against their pixels now.
// False when fewer than 6 agree. A 3D–3D fit against the corners triangulated in each frame
// (Lucas–Kanade into the right image) was measured too: with the phantom's 5 mm baseline at 75 mm
// a pixel of disparity is 2.5 mm of depth, a quarter of the corners passed a 1 px forward–backward
// and 2 px ray check, and half of those agreed within 1.5 mm — it failed more often than PnP.
// PnP on a small, nearly flat area trades rotation against translation, but both keep the
// corners, and so the area, where the image shows them.
bool CarryForward(const Reconstruction& rec, const AreaTrackFrame& f, const cv::Mat& K, const cv::Mat& D,
                  Eigen::Isometry3d* current_from_volume, int* inliers) {
  std::vector<cv::Point3f> obj;
  std::vector<cv::Point2f> img;
  for (std::size_t i = 0; i < f.ids.size(); ++i) {
    auto it = rec.corners.find(f.ids[i]);
    if (it == rec.corners.end()) continue;
    obj.emplace_back(static_cast<float>(it->second.x()), static_cast<float>(it->second.y()), static_cast<float>(it->second.z()));
    img.push_back(f.points[i]);
  }
  *inliers = 0;
  if (obj.size() < 6) return false;
  cv::Mat R0;
  cv::Vec3d rvec, tvec;
  Eigen::Matrix3d Rm = current_from_volume->linear();
  cv::Mat Rcv(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) Rcv.at<double>(r, c) = Rm(r, c);
  cv::Rodrigues(Rcv, rvec);
  tvec = cv::Vec3d(current_from_volume->translation().x(), current_from_volume->translation().y(),
                   current_from_volume->translation().z());
  // Levenberg–Marquardt from the last frame's motion on the tracker's corners (already checked
  // forward–backward and against the frame step), then again without those over 3 px. RANSAC's
  // minimal solvers ignore the guess and, on an area this flat, flipped between the two poses
  // that explain it (translations jumping 8–28 mm between frames).
  std::vector<int> in(obj.size());
  std::iota(in.begin(), in.end(), 0);
  for (int round = 0; round < 2; ++round) {
    std::vector<cv::Point3f> o;
    std::vector<cv::Point2f> p;
    for (int k : in) {
      o.push_back(obj[k]);
      p.push_back(img[k]);
    }
    if (o.size() < 6) return false;
    cv::solvePnPRefineLM(o, p, K, D, rvec, tvec);
    std::vector<cv::Point2f> proj;
    cv::projectPoints(obj, rvec, tvec, K, D, proj);
    in.clear();
    for (std::size_t k = 0; k < obj.size(); ++k)
      if (cv::norm(proj[k] - img[k]) < 3.0) in.push_back(static_cast<int>(k));
  }
  if (in.size() < 6 || in.size() < obj.size() / 2) return false;
  cv::Rodrigues(rvec, R0);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = R0.at<double>(r, c);
  T.translation() = Eigen::Vector3d(tvec[0], tvec[1], tvec[2]);
  if (!T.matrix().allFinite()) return false;
  *current_from_volume = T;
  *inliers = static_cast<int>(in.size());
  return true;
}

}  // namespace

// ------------------------------------------------------------------ the loop

LiveResult RunSafetyVolume(const fs::path& case_dir, const SafetyArea& area, const SafetyCaseOptions& options,
                           const base::Progress& progress) {
  base::CheckOptions(options, "safety-volume");
  StereoLive in = OpenStereoLive(case_dir, "safety-volume", area.frame,
                                 "the safety area's frame " + std::to_string(area.frame));
  const io::CaseManifest& m = in.manifest;
  const io::Calibration& calibration = in.calibration;
  const io::VideoInfo info = in.info;
  LiveResult result;
  result.inputs = in.Files();
  ToolTips tips;
  if (!options.tool_tips.empty()) {
    tips = ReadToolTips(options.tool_tips);
    result.inputs.push_back(options.tool_tips);
  }
  std::set<int> tool_ids;
  for (const auto& [frame, list] : tips)
    for (const auto& t : list) tool_ids.insert(t.first);

  for (const auto& p : area.polygon)
    if (p.x() < 0 || p.y() < 0 || p.x() > info.width - 1 || p.y() > info.height - 1)
      throw base::InputError("the safety area's vertex (" + Fmt(p.x(), 1) + ", " + Fmt(p.y(), 1) + ") lies outside the " +
                             std::to_string(info.width) + "×" + std::to_string(info.height) + " image");
  const cv::Size size(info.width, info.height);
  const cv::Mat K = io::CameraMatrix(calibration.left), D = io::DistortionRow(calibration.left);
  const cv::Mat KR = io::CameraMatrix(*calibration.right), DR = io::DistortionRow(*calibration.right);
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  right_from_left.linear() = calibration.stereo->right_from_left_R;
  right_from_left.translation() = calibration.stereo->right_from_left_t;
  const recon::StereoRectifier rectifier(calibration, size, std::min(options.height, info.height));
  recon::StereoDepthOptions depth_options;
  depth_options.height = std::min(options.height, info.height);
  SafetyVolumeOptions volume_options;
  volume_options.shape = options.shape;
  volume_options.offset_mm = options.offset_mm;

  cv::Mat l, r, gray;
  ReadStereoFrame(&in, area.frame, &l, &r);
  cv::cvtColor(l, gray, cv::COLOR_BGR2GRAY);
  progress.Report(0.01, "the safety area: first reconstruction");
  AreaTracker tracker(gray, area.polygon);
  AreaTrackFrame f = tracker.Track(gray);  // the reference frame: its own corners, identity
  f.status = AreaStatus::kTracked;
  // The first volume before the loop starts (the seed's SA definition step).
  auto make_job = [&](int frame, const AreaTrackFrame& tf) {
    ReconstructionJob job;
    job.frame = frame;
    job.left = l.clone();
    job.right = r.clone();
    job.mask = PolygonMask(tf.polygon, size);
    job.polygon = tf.polygon;
    job.ids = tf.ids;
    job.points = tf.points;
    return job;
  };
  Reconstruction current = Reconstruct(make_job(area.frame, f), rectifier, depth_options, volume_options, K, D);
  // The carried volume's median depth in this frame: the prior of the next reconstruction.
  auto prior_depth = [&](const Eigen::Isometry3d& current_from_volume) {
    std::vector<double> zs;
    const auto& pts = current.volume->surface().points;
    const std::size_t stride = std::max<std::size_t>(1, pts.size() / 500);
    for (std::size_t i = 0; i < pts.size(); i += stride) zs.push_back((current_from_volume * pts[i]).z());
    return zs.empty() ? std::numeric_limits<double>::quiet_NaN() : base::Median(zs);
  };
  if (!current.volume)
    throw base::InputError("the safety area could not be reconstructed at frame " + std::to_string(area.frame) + ": " + current.error);
  if (current.valid_fraction < 0.5)
    result.warnings.push_back("only " + Fmt(100 * current.valid_fraction, 0) +
                              " % of the safety area has a depth at its first frame: the volume may be too small");

  const double fps = info.fps > 0 ? info.fps : 25.0;
  base::ResultTransaction tx("safety-volume");
  const fs::path stage = tx.Stage(case_dir / "safety");
  fs::create_directories(stage / "clouds");
  std::vector<std::string> clouds;
  auto save_cloud = [&](const Reconstruction& rec) {
    io::PointCloud pc;
    const auto& pts = rec.volume->surface().points;
    pc.points.resize(static_cast<Eigen::Index>(pts.size()), 3);
    for (std::size_t i = 0; i < pts.size(); ++i) pc.points.row(static_cast<Eigen::Index>(i)) = pts[i].transpose();
    const std::string name = SafetyCloudPath(rec.frame);  // safety/clouds/…
    io::WritePointCloud(stage / fs::path(name).lexically_relative("safety"), pc);
    clouds.push_back(name);
  };
  save_cloud(current);
  cv::VideoWriter writer;
  if (options.write_video) {
    writer.open((stage / "overlay.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps,
                cv::Size(2 * info.width, info.height));
    if (!writer.isOpened()) throw base::IoError((stage / "overlay.avi").string(), "cannot open a Motion JPEG writer");
  }
  std::ostringstream csv;
  csv << "frame,time_s,status,corners,inliers,volume_frame,carry_inliers,centre_x,centre_y,centre_z,radius_a,radius_b,radius_c,"
         "q_w,q_x,q_y,q_z,r00,r01,r02,r10,r11,r12,r20,r21,r22,t_x,t_y,t_z,nearest_tool,nearest_volume_mm,nearest_surface_mm,gauge";
  for (int t : tool_ids) csv << ",tool" << t << "_volume_mm,tool" << t << "_surface_mm";
  csv << ",polygon\n";

  Eigen::Isometry3d current_from_volume = Eigen::Isometry3d::Identity();
  std::future<Reconstruction> pending;
  bool busy = false;
  std::vector<double> loop_ms, recon_ms{current.ms}, valid{current.valid_fraction}, ages, nearest;
  int frames = 0, counts[3] = {0, 0, 0}, reconstructions = 1, failed_reconstructions = 0, stale_frames = 0, warned = 0,
      danger = 0;
  std::string last_recon_error;
  const std::int64_t total = info.frame_count > 0 ? info.frame_count : -1;
  const std::int64_t end = options.max_frames > 0 ? area.frame + options.max_frames : total;
  // A reconstruction that covers much less of the area than the carried one (a highlight or an
  // instrument over it) does not replace it while that one is still carried: its smaller volume
  // would leave part of the area unprotected.
  int kept_previous = 0, dropped_corners = 0;
  auto adopt = [&](Reconstruction rec, bool carried) {
    if (rec.volume && carried && rec.coverage < 0.7 && rec.coverage < 0.9 * current.coverage) {
      ++kept_previous;
      return false;
    }
    if (rec.volume) {
      tracker.DropCorners(rec.off_surface);
      dropped_corners += static_cast<int>(rec.off_surface.size());
      current = std::move(rec);
      current_from_volume = Eigen::Isometry3d::Identity();
      ++reconstructions;
      recon_ms.push_back(current.ms);
      valid.push_back(current.valid_fraction);
      save_cloud(current);
      return true;
    }
    ++failed_reconstructions;
    last_recon_error = rec.error;
    return false;
  };

  int frame = area.frame;
  bool shown_last = true;  // the volume was placed in the previous frame
  auto t_frame = std::chrono::steady_clock::now();
  for (;;) {
    const bool reference = frame == area.frame;
    if (!reference) {
      if (end >= 0 && frame >= end) break;
      t_frame = std::chrono::steady_clock::now();
      const StereoLive::Read read = in.Next(&l, &r);
      if (read == StereoLive::Read::kEnd) break;
      if (read == StereoLive::Read::kRightEnded) {
        result.warnings.push_back(m.live_video_right + " ends before " + m.live_video + " (at frame " + std::to_string(frame) + ")");
        break;
      }
      cv::cvtColor(l, gray, cv::COLOR_BGR2GRAY);
      f = tracker.Track(gray);
    }
    ++frames;
    ++counts[static_cast<int>(f.status)];
    const bool seen = f.status != AreaStatus::kLost;
    // A finished reconstruction replaces the carried one; a free worker gets this frame.
    if (!reference && busy && pending.wait_for(std::chrono::seconds(0)) == std::future_status::ready) {
      busy = false;
      adopt(pending.get(), shown_last);  // placed at its own frame: carried from there to this one below
    }
    int carry_inliers = 0;
    bool shown = seen;  // a volume is shown: the area is seen and the volume placed in this frame
    if (seen && !reference) {
      // Not carried (its corners were lost, e.g. after a re-detection): nothing is shown until
      // the next reconstruction rather than a volume in the wrong place.
      if (current.frame != frame && !CarryForward(current, f, K, D, &current_from_volume, &carry_inliers)) {
        ++stale_frames;
        shown = false;
      }
      auto prior = [&] { return shown ? prior_depth(current_from_volume) : std::numeric_limits<double>::quiet_NaN(); };
      if (options.reconstruct_every > 0) {
        if ((frame - area.frame) % options.reconstruct_every == 0) {
          ReconstructionJob job = make_job(frame, f);
          job.prior_depth_mm = prior();
          if (adopt(Reconstruct(job, rectifier, depth_options, volume_options, K, D), shown_last && shown)) shown = true;
        }
      } else if (!busy) {
        ReconstructionJob job = make_job(frame, f);
        job.prior_depth_mm = prior();
        pending = std::async(std::launch::async, [job = std::move(job), &rectifier, &depth_options, &volume_options, &K, &D] {
          return Reconstruct(job, rectifier, depth_options, volume_options, K, D);
        });
        busy = true;
      }
    }
    // The volume in this frame, and the tools' distances.
    const SafetyVolume& vol = *current.volume;
    const Eigen::Isometry3d volume_from_current = current_from_volume.inverse();
    std::map<int, std::pair<double, double>> dist;
    int nearest_tool = -1;
    double nearest_volume = NAN, nearest_surface = NAN;
    if (shown) {
      auto it = tips.find(frame);
      if (it != tips.end()) {
        for (const auto& [tool, tip] : it->second) {
          const Eigen::Vector3d p = volume_from_current * tip;
          const double dv = vol.DistanceToVolume(p), ds = vol.DistanceToSurface(p);
          dist[tool] = {dv, ds};
          if (nearest_tool < 0 || ds < nearest_surface) {
            nearest_tool = tool;
            nearest_volume = dv;
            nearest_surface = ds;
          }
        }
      }
    }
    const std::string level = shown && nearest_tool >= 0 ? GaugeLevel(nearest_surface, options.near_mm, options.far_mm) : "";
    if (level == "warning") ++warned;
    if (level == "danger") ++danger;
    if (nearest_tool >= 0) nearest.push_back(nearest_surface);
    // The row.
    csv << frame << "," << Fmt(frame / fps, 4) << "," << (reference ? "reference" : ToString(f.status)) << "," << f.corners
        << "," << f.inliers << ",";
    if (shown) {
      const Eigen::Vector3d c = current_from_volume * vol.centre();
      const Eigen::Matrix3d A = current_from_volume.linear() * vol.axes();
      const Eigen::Quaterniond q(A);
      csv << current.frame << "," << carry_inliers << "," << Fmt(c.x()) << "," << Fmt(c.y()) << "," << Fmt(c.z()) << ","
          << Fmt(vol.radii()(0)) << "," << Fmt(vol.radii()(1)) << "," << Fmt(vol.radii()(2)) << "," << Fmt(q.w(), 6) << ","
          << Fmt(q.x(), 6) << "," << Fmt(q.y(), 6) << "," << Fmt(q.z(), 6);
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) csv << "," << Fmt(current_from_volume.linear()(i, j), 6);
      for (int i = 0; i < 3; ++i) csv << "," << Fmt(current_from_volume.translation()(i), 4);
      ages.push_back(frame - current.frame);
    } else {
      csv << ",";
      for (int i = 0; i < 22; ++i) csv << ",";
    }
    csv << "," << (nearest_tool >= 0 ? std::to_string(nearest_tool) : "") << "," << Fmt(nearest_volume) << ","
        << Fmt(nearest_surface) << "," << level;
    for (int t : tool_ids) {
      auto it = dist.find(t);
      csv << "," << (it != dist.end() ? Fmt(it->second.first) : "") << "," << (it != dist.end() ? Fmt(it->second.second) : "");
    }
    csv << ",";
    for (std::size_t i = 0; i < f.polygon.size(); ++i) csv << (i ? ";" : "") << Fmt(f.polygon[i].x(), 2) << ":" << Fmt(f.polygon[i].y(), 2);
    csv << "\n";
    // The overlay: both eyes side by side.
    if (writer.isOpened()) {
      cv::Mat both(info.height, 2 * info.width, CV_8UC3);
      cv::Mat lv = both.colRange(0, info.width), rv = both.colRange(info.width, 2 * info.width);
      l.copyTo(lv);
      r.copyTo(rv);
      SafetyEyeDrawing dl, dr;
      dl.distance_mm = dr.distance_mm = shown ? nearest_surface : NAN;
      if (shown) {
        dl.volume = ProjectVolume(vol, current_from_volume, K, D, size);
        dr.volume = ProjectVolume(vol, right_from_left * current_from_volume, KR, DR, size);
      }
      if (seen) dl.polygon = f.polygon;
      if (auto it = tips.find(frame); it != tips.end()) {
        for (const auto& [tool, tip] : it->second) {
          dl.tips.push_back(tip);
          dr.tips.push_back(right_from_left * tip);
        }
      }
      dl.caption = "safety area: " + std::string(reference ? "reference" : ToString(f.status));
      dl.caption_alert = !seen;
      DrawSafetyEye(&lv, dl, K, D, options.near_mm, options.far_mm);
      DrawSafetyEye(&rv, dr, KR, DR, options.near_mm, options.far_mm);
      writer.write(both);
    }
    shown_last = shown;
    if (!reference) loop_ms.push_back(Ms(t_frame));
    // Paced as a live feed: the next frame arrives one frame interval after this one did.
    if (options.realtime && !reference) std::this_thread::sleep_until(t_frame + std::chrono::microseconds(static_cast<long>(1e6 / fps)));
    if (frames % 10 == 0) {
      progress.ThrowIfCancelled();
      const double frac = end > 0 ? static_cast<double>(frame - area.frame) / std::max<std::int64_t>(1, end - area.frame) : 0.5;
      progress.Report(0.02 + 0.95 * frac, "frame " + std::to_string(frame) + (end > 0 ? " of " + std::to_string(end) : ""));
    }
    ++frame;
  }
  if (busy) pending.wait();  // its result is not used: the video has ended
  writer.release();
  base::WriteFileAtomic(stage / "track.csv", csv.str());
  base::WriteFileAtomic(stage / "area.json", SafetyAreaJson(area));
  // The tips of the frames run, so that safety/ alone can be drawn again (`overlay --safety`).
  if (!tips.empty()) {
    std::ostringstream t;
    t << "frame,tool,x_mm,y_mm,z_mm\n";
    for (const auto& [tf, list] : tips) {
      if (tf < area.frame || tf >= frame) continue;
      for (const auto& [tool, p] : list) t << tf << "," << tool << "," << Fmt(p.x(), 4) << "," << Fmt(p.y(), 4) << "," << Fmt(p.z(), 4) << "\n";
    }
    base::WriteFileAtomic(stage / "tool_tips.csv", t.str());
  }
  const double loop_median = loop_ms.empty() ? 0.0 : base::Median(loop_ms);
  json meta = {{"area_frame", area.frame},
               {"shape", ToString(options.shape)},
               {"offset_mm", options.offset_mm},
               {"gauge_mm", {options.near_mm, options.far_mm}},
               {"reconstruction_height_px", depth_options.height},
               {"reconstruct_every", options.reconstruct_every},
               {"realtime", options.realtime},
               {"tool_tips", options.tool_tips},
               {"tools", std::vector<int>(tool_ids.begin(), tool_ids.end())},
               {"frames", frames},
               {"reconstructions", reconstructions},
               {"clouds", clouds},
               {"calibration", m.calibration},
               {"videos", {m.live_video, m.live_video_right}},
               {"frame_convention", "3D in the unrectified left camera of each frame [mm]; pixels raw (distorted)"}};
  base::WriteFileAtomic(stage / "safety.json", meta.dump(2) + "\n");
  tx.Commit();
  for (const char* o : {"safety/track.csv", "safety/area.json", "safety/safety.json"}) result.outputs.push_back(o);
  if (!tips.empty()) result.outputs.push_back("safety/tool_tips.csv");
  if (options.write_video) result.outputs.push_back("safety/overlay.avi");
  auto& mt = result.metrics;
  mt["frames"] = frames;
  mt["frames_tracked"] = counts[0];
  mt["frames_redetected"] = counts[1];
  mt["frames_lost"] = counts[2];
  mt["reconstructions"] = reconstructions;
  mt["reconstructions_failed"] = failed_reconstructions;
  mt["frames_not_carried"] = stale_frames;
  mt["reconstructions_not_adopted"] = kept_previous;
  mt["corners_dropped_off_surface"] = dropped_corners;
  mt["reconstruction_ms"] = base::Distribution(recon_ms);
  mt["valid_fraction"] = base::Distribution(valid);
  mt["volume_age_frames"] = base::Distribution(ages);
  mt["loop_ms"] = base::Distribution(loop_ms);
  mt["loop_fps"] = loop_median > 0 ? 1000.0 / loop_median : 0.0;
  mt["nearest_tool_surface_mm"] = base::Distribution(nearest);
  mt["frames_warning"] = warned;
  mt["frames_danger"] = danger;
  result.ok = true;
  char msg[300];
  std::snprintf(msg, sizeof(msg),
                "%d frames from %d: area tracked in %d, re-detected in %d, lost in %d; %d reconstructions (%.0f ms median); "
                "loop %.1f ms per frame (median, %.0f fps)",
                frames, area.frame, counts[0], counts[1], counts[2], reconstructions, base::Median(recon_ms), loop_median,
                loop_median > 0 ? 1000.0 / loop_median : 0.0);
  result.message = msg;
  if (failed_reconstructions > 0)
    result.warnings.push_back(std::to_string(failed_reconstructions) + " reconstructions gave no volume (last: " +
                              last_recon_error + "); the previous one was carried on");
  if (danger > 0)
    result.warnings.push_back("an instrument came within " + Fmt(options.near_mm, 1) + " mm of the safety area in " +
                              std::to_string(danger) + " frames");
  progress.Report(1.0, "done");
  return result;
}

// ------------------------------------------------------------------ reading back

std::string SafetyCloudPath(int frame) {
  char name[64];
  std::snprintf(name, sizeof(name), "safety/clouds/frame_%06d.ply", frame);
  return name;
}

std::vector<Eigen::Vector3d> ReadSafetyCloud(const fs::path& case_dir, int frame) {
  std::vector<Eigen::Vector3d> pts;
  const fs::path p = case_dir / SafetyCloudPath(frame);
  if (!fs::exists(p)) return pts;
  const io::PointCloud pc = io::ReadPointCloud(p);
  pts.reserve(static_cast<std::size_t>(pc.points.rows()));
  for (Eigen::Index i = 0; i < pc.points.rows(); ++i) pts.push_back(pc.points.row(i).transpose());
  return pts;
}

std::vector<SafetyTrackRow> ReadSafetyTrack(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw base::IoError(path.string(), "cannot be read");
  std::string line;
  if (!std::getline(in, line) || line.rfind("frame,time_s,status,corners,inliers,volume_frame", 0) != 0)
    throw base::FormatError(path.string(), "not a safety-volume table (header)", "line 1");
  std::vector<std::string> header;
  {
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) header.push_back(c);
  }
  std::vector<std::pair<int, std::size_t>> tool_cols;  // tool id, column of its volume distance
  for (std::size_t i = 0; i < header.size(); ++i) {
    const std::string& h = header[i];
    if (h.rfind("tool", 0) == 0 && h.size() > 14 && h.compare(h.size() - 10, 10, "_volume_mm") == 0)
      tool_cols.emplace_back(std::stoi(h.substr(4, h.size() - 14)), i);
  }
  std::vector<SafetyTrackRow> rows;
  int number = 1;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty()) continue;
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    if (cells.size() + 1 < header.size())
      throw base::FormatError(path.string(), "too few columns", "line " + std::to_string(number));
    cells.resize(header.size());
    SafetyTrackRow r;
    try {
      r.frame = std::stoi(cells[0]);
      r.status = cells[2];
      if (!cells[5].empty()) {
        r.volume_frame = std::stoi(cells[5]);
        r.centre = Eigen::Vector3d(std::stod(cells[7]), std::stod(cells[8]), std::stod(cells[9]));
        r.radii = Eigen::Vector3d(std::stod(cells[10]), std::stod(cells[11]), std::stod(cells[12]));
        r.axes = Eigen::Quaterniond(std::stod(cells[13]), std::stod(cells[14]), std::stod(cells[15]), std::stod(cells[16]))
                     .normalized()
                     .toRotationMatrix();
        for (int i = 0; i < 3; ++i) {
          for (int j = 0; j < 3; ++j) r.current_from_volume(i, j) = std::stod(cells[17 + 3 * i + j]);
          r.current_from_volume(i, 3) = std::stod(cells[26 + i]);
        }
      }
      for (const auto& [tool, col] : tool_cols)
        if (!cells[col].empty()) r.tools[tool] = {std::stod(cells[col]), std::stod(cells[col + 1])};
      std::stringstream ps(cells.back());
      std::string v;
      while (std::getline(ps, v, ';')) {
        const auto colon = v.find(':');
        if (colon == std::string::npos) throw std::invalid_argument("vertex");
        r.polygon.emplace_back(std::stod(v.substr(0, colon)), std::stod(v.substr(colon + 1)));
      }
    } catch (const std::exception&) {
      throw base::FormatError(path.string(), "not a number", "line " + std::to_string(number));
    }
    rows.push_back(r);
  }
  return rows;
}

}  // namespace resectar::track
