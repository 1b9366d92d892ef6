// The stereo guidance layers; see safety_layer.h.
#include "core/track/safety_layer.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/point_cloud.h"
#include "core/track/roi_case.h"
#include "core/track/safety.h"
#include "core/track/safety_case.h"

namespace resectar::track {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

cv::Scalar LevelColour(const std::string& level) {
  if (level == "danger") return cv::Scalar(40, 40, 230);
  if (level == "warning") return cv::Scalar(30, 200, 240);
  return cv::Scalar(60, 200, 60);
}

void DrawOutline(cv::Mat* img, const cv::Mat& mask, const cv::Scalar& colour) {
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  if (contours.empty()) return;
  cv::Mat tint = img->clone();
  cv::drawContours(tint, contours, -1, colour, cv::FILLED);
  cv::addWeighted(tint, 0.25, *img, 0.75, 0.0, *img);
  cv::drawContours(*img, contours, -1, colour, 2, cv::LINE_AA);
}

// The gauge (seed 000 Fig. 8): a bar in the top-right corner, fuller as the nearest tool
// approaches, green / amber / red by band, with the distance.
void DrawGauge(cv::Mat* img, double distance, double near_mm, double far_mm) {
  const int w = 22, h = std::max(60, img->rows / 3), x0 = img->cols - w - 14, y0 = 14;
  cv::rectangle(*img, cv::Rect(x0, y0, w, h), cv::Scalar(30, 30, 30), cv::FILLED);
  if (std::isfinite(distance)) {
    const double range = far_mm * 1.5;
    const double fill = std::clamp(1.0 - distance / range, 0.0, 1.0);
    const std::string level = GaugeLevel(distance, near_mm, far_mm);
    const int fh = static_cast<int>(fill * (h - 4));
    cv::rectangle(*img, cv::Rect(x0 + 2, y0 + h - 2 - fh, w - 4, fh), LevelColour(level), cv::FILLED);
    char t[32];
    std::snprintf(t, sizeof(t), "%.1f mm", distance);
    cv::putText(*img, t, cv::Point(x0 - 78, y0 + 16), cv::FONT_HERSHEY_SIMPLEX, 0.5, LevelColour(level), 2, cv::LINE_AA);
  }
  cv::rectangle(*img, cv::Rect(x0, y0, w, h), cv::Scalar(230, 230, 230), 1);
}

}  // namespace

void DrawSafetyEye(cv::Mat* img, const SafetyEyeDrawing& d, const cv::Mat& K, const cv::Mat& distortion, double near_mm,
                   double far_mm) {
  const std::string level = std::isfinite(d.distance_mm) ? GaugeLevel(d.distance_mm, near_mm, far_mm) : "";
  if (!d.volume.empty()) DrawOutline(img, d.volume, LevelColour(level));
  if (!d.polygon.empty()) {
    std::vector<cv::Point> poly;
    for (const auto& p : d.polygon) poly.emplace_back(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
    cv::polylines(*img, std::vector<std::vector<cv::Point>>{poly}, true, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  std::vector<cv::Point3f> tips;
  for (const Eigen::Vector3d& t : d.tips)
    if (t.z() > 1.0) tips.emplace_back(static_cast<float>(t.x()), static_cast<float>(t.y()), static_cast<float>(t.z()));
  if (!tips.empty()) {
    std::vector<cv::Point2f> px;
    cv::projectPoints(tips, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, distortion, px);
    for (const auto& p : px) cv::drawMarker(*img, p, cv::Scalar(255, 0, 255), cv::MARKER_CROSS, 14, 2);
  }
  DrawGauge(img, d.distance_mm, near_mm, far_mm);
  if (!d.caption.empty())
    // Above the AR view's status line (bottom left).
    cv::putText(*img, d.caption, cv::Point(12, img->rows - 44), cv::FONT_HERSHEY_SIMPLEX, 0.5,
                d.caption_alert ? cv::Scalar(60, 60, 230) : cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
}

void DrawDeformationAlarm(cv::Mat* img, double non_affine) {
  const int h = std::max(28, img->rows / 14);
  cv::Mat band = (*img)(cv::Rect(0, 0, img->cols, h));
  cv::Mat orange(band.size(), band.type(), cv::Scalar(0, 140, 255));
  cv::addWeighted(orange, 0.75, band, 0.25, 0.0, band);
  char t[120];
  std::snprintf(t, sizeof(t), "TISSUE DEFORMING (%.1f %% non-rigid) - re-register", 100.0 * non_affine);
  const double scale = h / 40.0;
  cv::putText(*img, t, cv::Point(10, static_cast<int>(0.72 * h)), cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255),
              std::max(1, static_cast<int>(std::lround(2 * scale))), cv::LINE_AA);
}

// ------------------------------------------------------------------ the safety layer

struct SafetyLayer::Impl {
  fs::path dir;
  std::map<int, SafetyTrackRow> rows;
  VolumeShape shape = VolumeShape::kEllipsoid;
  double offset_mm = 2.0, near_mm = 2.0, far_mm = 20.0;
  ToolTips tips;
  cv::Mat K, D, KR, DR;
  bool stereo = false;
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  cv::Size size;
  // The offset shape's clouds (the last two used: playback moves forward).
  std::map<int, AreaSurface> clouds;

  const AreaSurface& Cloud(int frame) {
    auto it = clouds.find(frame);
    if (it != clouds.end()) return it->second;
    if (clouds.size() >= 2) clouds.erase(clouds.begin());
    AreaSurface s;
    s.points = ReadSafetyCloud(dir.parent_path(), frame);
    return clouds.emplace(frame, std::move(s)).first->second;
  }

  cv::Mat Project(const SafetyTrackRow& row, const Eigen::Isometry3d& eye_from_left, const cv::Mat& k, const cv::Mat& d) {
    if (shape == VolumeShape::kOffset)
      return ProjectOffsetSurface(Cloud(row.volume_frame), offset_mm, eye_from_left * Eigen::Isometry3d(row.current_from_volume),
                                  k, d, size);
    return ProjectEllipsoid(eye_from_left * row.centre, eye_from_left.linear() * row.axes, row.radii, k, d, size);
  }

  double Nearest(const SafetyTrackRow& row) const {
    double best = std::nan("");
    for (const auto& [tool, d] : row.tools)
      if (std::isfinite(d.second) && !(d.second >= best)) best = d.second;
    return best;
  }
};

bool SafetyLayer::Available(const fs::path& case_dir) {
  std::error_code ec;
  return fs::exists(case_dir / "safety" / "track.csv", ec) && fs::exists(case_dir / "safety" / "safety.json", ec);
}

SafetyLayer::SafetyLayer(const fs::path& case_dir) : impl_(std::make_unique<Impl>()) {
  Impl& im = *impl_;
  im.dir = case_dir / "safety";
  const fs::path meta_path = im.dir / "safety.json";
  std::ifstream in(meta_path);
  if (!in) throw base::InputError(meta_path.string() + ": missing (run safety-volume first)");
  json meta;
  try {
    meta = json::parse(in);
    const std::string shape = meta.at("shape").get<std::string>();
    im.shape = shape == "offset" ? VolumeShape::kOffset : shape == "pca" ? VolumeShape::kPca : VolumeShape::kEllipsoid;
    im.offset_mm = meta.at("offset_mm").get<double>();
    im.near_mm = meta.at("gauge_mm").at(0).get<double>();
    im.far_mm = meta.at("gauge_mm").at(1).get<double>();
  } catch (const json::exception& e) {
    throw base::FormatError(meta_path.string(), std::string("not a safety-volume summary: ") + e.what());
  }
  for (SafetyTrackRow& r : ReadSafetyTrack(im.dir / "track.csv")) {
    const int f = r.frame;
    im.rows[f] = std::move(r);
  }
  if (im.rows.empty()) throw base::FormatError((im.dir / "track.csv").string(), "no frames");
  if (fs::exists(im.dir / "tool_tips.csv")) im.tips = ReadToolTips(im.dir / "tool_tips.csv");
  const io::CaseManifest m = io::LoadCase(case_dir);
  const io::Calibration c = io::ReadCalibration(case_dir / m.calibration);
  im.K = io::CameraMatrix(c.left);
  im.D = io::DistortionRow(c.left);
  im.size = cv::Size(c.left.width, c.left.height);
  if (c.right && c.stereo) {
    im.stereo = true;
    im.KR = io::CameraMatrix(*c.right);
    im.DR = io::DistortionRow(*c.right);
    im.right_from_left.linear() = c.stereo->right_from_left_R;
    im.right_from_left.translation() = c.stereo->right_from_left_t;
  }
}

SafetyLayer::~SafetyLayer() = default;

int SafetyLayer::first_frame() const { return impl_->rows.begin()->first; }
int SafetyLayer::last_frame() const { return impl_->rows.rbegin()->first; }

double SafetyLayer::Distance(int frame) const {
  auto it = impl_->rows.find(frame);
  return it == impl_->rows.end() || it->second.volume_frame < 0 ? std::nan("") : impl_->Nearest(it->second);
}

std::string SafetyLayer::Level(int frame) const {
  const double d = Distance(frame);
  return std::isfinite(d) ? GaugeLevel(d, impl_->near_mm, impl_->far_mm) : "";
}

bool SafetyLayer::Draw(int frame, cv::Mat* left, cv::Mat* right) {
  Impl& im = *impl_;
  auto it = im.rows.find(frame);
  if (it == im.rows.end()) return false;
  const SafetyTrackRow& row = it->second;
  if (left->size() != im.size)
    throw base::InputError("the safety layer is for " + std::to_string(im.size.width) + "×" + std::to_string(im.size.height) +
                           " frames (the calibration's), not " + std::to_string(left->cols) + "×" + std::to_string(left->rows));
  const bool shown = row.volume_frame >= 0;
  const bool seen = row.status != "lost";
  std::vector<Eigen::Vector3d> tips;
  if (auto t = im.tips.find(frame); t != im.tips.end())
    for (const auto& [tool, tip] : t->second) tips.push_back(tip);
  SafetyEyeDrawing d;
  d.distance_mm = shown ? im.Nearest(row) : std::nan("");
  d.caption = "safety area: " + row.status;
  d.caption_alert = !seen;
  if (shown) d.volume = im.Project(row, Eigen::Isometry3d::Identity(), im.K, im.D);
  if (seen) d.polygon = row.polygon;
  d.tips = tips;
  DrawSafetyEye(left, d, im.K, im.D, im.near_mm, im.far_mm);
  if (right && im.stereo) {
    SafetyEyeDrawing r;
    r.distance_mm = d.distance_mm;
    if (shown) r.volume = im.Project(row, im.right_from_left, im.KR, im.DR);
    for (const Eigen::Vector3d& t : tips) r.tips.push_back(im.right_from_left * t);
    DrawSafetyEye(right, r, im.KR, im.DR, im.near_mm, im.far_mm);
  }
  return true;
}

// ------------------------------------------------------------------ the deformation alarm

bool DeformationAlarm::Available(const fs::path& case_dir) {
  std::error_code ec;
  return fs::exists(case_dir / "roi" / "track.csv", ec);
}

DeformationAlarm::DeformationAlarm(const fs::path& case_dir) {
  for (const RoiTrackRow& r : ReadRoiTrack(case_dir / "roi" / "track.csv"))
    if (r.alarm) raised_.emplace_back(r.frame, r.non_affine);
  std::sort(raised_.begin(), raised_.end());
}

bool DeformationAlarm::Raised(int frame, double* non_affine) const {
  auto it = std::lower_bound(raised_.begin(), raised_.end(), std::make_pair(frame, -1e300));
  if (it == raised_.end() || it->first != frame) return false;
  if (non_affine) *non_affine = it->second;
  return true;
}

int DeformationAlarm::raised_frames() const { return static_cast<int>(raised_.size()); }

// ------------------------------------------------------------------ both

GuidanceLayers::GuidanceLayers(const fs::path& case_dir, bool safety, bool deformation_alarm, bool require_safety) {
  if (safety) {
    if (SafetyLayer::Available(case_dir)) {
      safety_ = std::make_shared<SafetyLayer>(case_dir);
    } else if (require_safety) {
      throw base::InputError((case_dir / "safety" / "track.csv").string() +
                             ": missing: the case has no safety-volume result for --safety (run safety-volume first)");
    }
  }
  if (deformation_alarm && DeformationAlarm::Available(case_dir)) alarm_ = std::make_shared<DeformationAlarm>(case_dir);
}

void GuidanceLayers::Draw(int frame, cv::Mat* left, cv::Mat* right, bool safety, bool alarm) const {
  if (safety_ && safety) safety_->Draw(frame, left, right);
  double non_affine = 0.0;
  if (alarm_ && alarm && alarm_->Raised(frame, &non_affine)) {
    DrawDeformationAlarm(left, non_affine);
    if (right) DrawDeformationAlarm(right, non_affine);
  }
}

}  // namespace resectar::track
