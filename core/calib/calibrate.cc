#include "core/calib/calibrate.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <numeric>
#include <set>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"

namespace resectar::calib {
namespace {

int ModelFlags(DistortionModel m) {
  switch (m) {
    case DistortionModel::kK4: return cv::CALIB_FIX_K3;
    case DistortionModel::kK5: return 0;
    case DistortionModel::kRational: return cv::CALIB_RATIONAL_MODEL;
    case DistortionModel::kThinPrism: return cv::CALIB_RATIONAL_MODEL | cv::CALIB_THIN_PRISM_MODEL;
  }
  return 0;
}

int ModelCoefficients(DistortionModel m) {
  switch (m) {
    case DistortionModel::kK4: return 4;
    case DistortionModel::kK5: return 5;
    case DistortionModel::kRational: return 8;
    case DistortionModel::kThinPrism: return 12;
  }
  return 5;
}

int Flags(const CalibrationSettings& s) {
  int f = ModelFlags(s.model);
  if (s.fix_principal_point) f |= cv::CALIB_FIX_PRINCIPAL_POINT;
  if (s.fix_aspect_ratio) f |= cv::CALIB_FIX_ASPECT_RATIO;
  return f;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

io::CameraIntrinsics ToIntrinsics(const cv::Mat& K, const cv::Mat& D, cv::Size size, DistortionModel m) {
  io::CameraIntrinsics c;
  c.width = size.width;
  c.height = size.height;
  for (int r = 0; r < 3; ++r)
    for (int col = 0; col < 3; ++col) c.K(r, col) = K.at<double>(r, col);
  const int n = ModelCoefficients(m);
  c.distortion = Eigen::VectorXd::Zero(n);
  for (int i = 0; i < n && i < static_cast<int>(D.total()); ++i) c.distortion[i] = D.at<double>(i);
  return c;
}

const cv::TermCriteria kCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, DBL_EPSILON);

}  // namespace

DistortionModel ParseDistortionModel(const std::string& name) {
  if (name == "k4") return DistortionModel::kK4;
  if (name == "k5") return DistortionModel::kK5;
  if (name == "rational") return DistortionModel::kRational;
  if (name == "thin-prism") return DistortionModel::kThinPrism;
  throw base::InputError("--distortion " + name + ": expected k4, k5, rational or thin-prism");
}

const char* ToString(DistortionModel m) {
  switch (m) {
    case DistortionModel::kK4: return "k4";
    case DistortionModel::kK5: return "k5";
    case DistortionModel::kRational: return "rational";
    case DistortionModel::kThinPrism: return "thin-prism";
  }
  return "?";
}

EyeCalibration CalibrateEye(const Pattern& pattern, const std::vector<Detection>& views, cv::Size image_size,
                            const CalibrationSettings& settings) {
  EyeCalibration out;
  std::vector<int> usable;
  for (int i = 0; i < static_cast<int>(views.size()); ++i) {
    if (views[i].found && static_cast<int>(views[i].size()) >= pattern.min_points()) {
      usable.push_back(i);
    } else {
      out.dropped.push_back({i, -1.0});
    }
  }
  const int max_drops = static_cast<int>(usable.size()) / 3;
  for (int round = 0;; ++round) {
    if (static_cast<int>(usable.size()) < settings.min_views) {
      throw base::InputError("only " + std::to_string(usable.size()) + " usable view(s) of the pattern (need " +
                             std::to_string(settings.min_views) + ")");
    }
    std::vector<std::vector<cv::Point3f>> obj;
    std::vector<std::vector<cv::Point2f>> img;
    for (int i : usable) {
      obj.push_back(ObjectPoints(pattern, views[i]));
      img.push_back(views[i].pixels);
    }
    cv::Mat K, D, std_int, std_ext, per_view;
    std::vector<cv::Mat> rvecs, tvecs;
    const double rms = cv::calibrateCamera(obj, img, image_size, K, D, rvecs, tvecs, std_int, std_ext, per_view,
                                           Flags(settings), kCriteria);
    std::vector<double> errors(per_view.begin<double>(), per_view.end<double>());
    const double median = Median(errors);
    const auto worst = std::max_element(errors.begin(), errors.end());
    const double limit = std::max(settings.outlier_factor * median, settings.outlier_min_px);
    if (*worst > limit && round < max_drops && static_cast<int>(usable.size()) > settings.min_views) {
      const int k = static_cast<int>(worst - errors.begin());
      out.dropped.push_back({usable[k], *worst});
      usable.erase(usable.begin() + k);
      continue;
    }
    out.camera = ToIntrinsics(K, D, image_size, settings.model);
    out.rms_px = rms;
    out.views = usable;
    out.view_rms_px = errors;
    const int n = 4 + ModelCoefficients(settings.model);
    for (int i = 0; i < n && i < static_cast<int>(std_int.total()); ++i) out.std_dev.push_back(std_int.at<double>(i));
    for (std::size_t i = 0; i < rvecs.size(); ++i) {
      out.rvecs.push_back(cv::Vec3d(rvecs[i]));
      out.tvecs.push_back(cv::Vec3d(tvecs[i]));
    }
    return out;
  }
}

void CommonPoints(const Pattern& pattern, const Detection& a, const Detection& b, std::vector<cv::Point3f>* object,
                  std::vector<cv::Point2f>* pa, std::vector<cv::Point2f>* pb) {
  object->clear();
  pa->clear();
  pb->clear();
  std::size_t j = 0;
  // Both are sorted by id (Detect's promise); a chessboard's full grid is 0..n−1 in both.
  for (std::size_t i = 0; i < a.size(); ++i) {
    while (j < b.size() && b.ids[j] < a.ids[i]) ++j;
    if (j < b.size() && b.ids[j] == a.ids[i]) {
      object->push_back(pattern.ObjectPoint(a.ids[i]));
      pa->push_back(a.pixels[i]);
      pb->push_back(b.pixels[j]);
    }
  }
}

StereoCalibration CalibrateStereo(const Pattern& pattern, const std::vector<Detection>& left,
                                  const std::vector<Detection>& right, cv::Size image_size,
                                  const CalibrationSettings& settings) {
  if (left.size() != right.size()) {
    throw base::InputError("stereo: " + std::to_string(left.size()) + " left and " + std::to_string(right.size()) +
                           " right views");
  }
  StereoCalibration out;
  // The points both eyes saw, per pair; a pair with too few is not used by either eye.
  std::vector<Detection> l(left.size()), r(right.size());
  for (std::size_t i = 0; i < left.size(); ++i) {
    if (!left[i].found || !right[i].found) continue;
    for (std::size_t k = 0, j = 0; k < left[i].size(); ++k) {
      while (j < right[i].size() && right[i].ids[j] < left[i].ids[k]) ++j;
      if (j < right[i].size() && right[i].ids[j] == left[i].ids[k]) {
        l[i].ids.push_back(left[i].ids[k]);
        l[i].pixels.push_back(left[i].pixels[k]);
        r[i].ids.push_back(right[i].ids[j]);
        r[i].pixels.push_back(right[i].pixels[j]);
      }
    }
    l[i].found = r[i].found = static_cast<int>(l[i].size()) >= pattern.min_points();
  }
  out.left = CalibrateEye(pattern, l, image_size, settings);
  out.right = CalibrateEye(pattern, r, image_size, settings);
  std::vector<int> both;
  std::set_intersection(out.left.views.begin(), out.left.views.end(), out.right.views.begin(), out.right.views.end(),
                        std::back_inserter(both));
  for (std::size_t i = 0; i < left.size(); ++i) {
    if (!std::binary_search(both.begin(), both.end(), static_cast<int>(i))) out.dropped.push_back({static_cast<int>(i), -1.0});
  }
  cv::Mat K1 = CameraMatrix(out.left.camera), D1 = DistortionRow(out.left.camera), K2 = CameraMatrix(out.right.camera),
          D2 = DistortionRow(out.right.camera);
  const int flags = settings.fix_intrinsics ? cv::CALIB_FIX_INTRINSIC : (cv::CALIB_USE_INTRINSIC_GUESS | Flags(settings));
  out.intrinsics_fixed = settings.fix_intrinsics;
  auto solve = [&](const std::vector<int>& use, cv::Mat* R, cv::Mat* T, cv::Mat* F, cv::Mat* per_view, cv::Mat* k1, cv::Mat* d1,
                   cv::Mat* k2, cv::Mat* d2) {
    std::vector<std::vector<cv::Point3f>> obj;
    std::vector<std::vector<cv::Point2f>> pl, pr;
    for (int i : use) {
      obj.push_back(ObjectPoints(pattern, l[i]));
      pl.push_back(l[i].pixels);
      pr.push_back(r[i].pixels);
    }
    *k1 = K1.clone();
    *d1 = D1.clone();
    *k2 = K2.clone();
    *d2 = D2.clone();
    cv::Mat E;
    return cv::stereoCalibrate(obj, pl, pr, *k1, *d1, *k2, *d2, image_size, *R, *T, E, *F, *per_view, flags, kCriteria);
  };
  const int max_drops = static_cast<int>(both.size()) / 3;
  for (int round = 0;; ++round) {
    if (static_cast<int>(both.size()) < settings.min_views) {
      throw base::InputError("stereo: only " + std::to_string(both.size()) + " pair(s) usable in both eyes (need " +
                             std::to_string(settings.min_views) + ")");
    }
    cv::Mat R, T, F, per_view, k1, d1, k2, d2;
    const double rms = solve(both, &R, &T, &F, &per_view, &k1, &d1, &k2, &d2);
    std::vector<double> errors;
    for (int i = 0; i < per_view.rows; ++i) {
      const double a = per_view.at<double>(i, 0), b = per_view.at<double>(i, 1);
      errors.push_back(std::sqrt(0.5 * (a * a + b * b)));
    }
    const double median = Median(errors);
    const auto worst = std::max_element(errors.begin(), errors.end());
    if (*worst > std::max(settings.outlier_factor * median, settings.outlier_min_px) && round < max_drops &&
        static_cast<int>(both.size()) > settings.min_views) {
      const int k = static_cast<int>(worst - errors.begin());
      out.dropped.push_back({both[k], *worst});
      both.erase(both.begin() + k);
      continue;
    }
    out.rms_px = rms;
    out.pairs = both;
    out.pair_rms_px = errors;
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) out.extrinsics.right_from_left_R(a, b) = R.at<double>(a, b);
      out.extrinsics.right_from_left_t[a] = T.at<double>(a);
    }
    if (!settings.fix_intrinsics) {
      out.left.camera = ToIntrinsics(k1, d1, image_size, settings.model);
      out.right.camera = ToIntrinsics(k2, d2, image_size, settings.model);
    }
    // The epipolar error on undistorted pixels: F of stereoCalibrate relates those.
    double sum2 = 0.0;
    int n = 0;
    for (int i : both) {
      std::vector<cv::Point2f> ul, ur;
      cv::undistortPoints(l[i].pixels, ul, k1, d1, cv::noArray(), k1);
      cv::undistortPoints(r[i].pixels, ur, k2, d2, cv::noArray(), k2);
      std::vector<cv::Vec3f> lines;
      cv::computeCorrespondEpilines(ul, 1, F, lines);
      for (std::size_t j = 0; j < ur.size(); ++j) {
        const double dist = std::abs(lines[j][0] * ur[j].x + lines[j][1] * ur[j].y + lines[j][2]);
        sum2 += dist * dist;
        out.epipolar_max_px = std::max(out.epipolar_max_px, dist);
        ++n;
      }
    }
    out.epipolar_rms_px = n ? std::sqrt(sum2 / n) : 0.0;
    break;
  }
  // Jackknife of the baseline over the pairs.
  if (both.size() >= 3) {
    std::vector<double> b;
    for (std::size_t skip = 0; skip < both.size(); ++skip) {
      std::vector<int> use;
      for (std::size_t i = 0; i < both.size(); ++i)
        if (i != skip) use.push_back(both[i]);
      cv::Mat R, T, F, per_view, k1, d1, k2, d2;
      solve(use, &R, &T, &F, &per_view, &k1, &d1, &k2, &d2);
      b.push_back(cv::norm(T));
    }
    const double mean = std::accumulate(b.begin(), b.end(), 0.0) / b.size();
    double ss = 0.0;
    for (double v : b) ss += (v - mean) * (v - mean);
    out.baseline_jackknife_std_mm = std::sqrt((b.size() - 1.0) / b.size() * ss);
  }
  return out;
}

cv::Mat CoverageMap(const std::vector<Detection>& views, const std::vector<int>& used,
                    cv::Size image_size, double* covered_fraction) {
  const double scale = std::min(1.0, 960.0 / std::max(1, image_size.width));
  const cv::Size size(std::max(1, static_cast<int>(image_size.width * scale)), std::max(1, static_cast<int>(image_size.height * scale)));
  cv::Mat canvas(size, CV_8UC3, cv::Scalar(40, 40, 40));
  constexpr int kCols = 8, kRows = 6;
  std::set<int> cells;
  for (std::size_t k = 0; k < used.size(); ++k) {
    const Detection& d = views[used[k]];
    if (d.pixels.empty()) continue;
    cv::Mat hue(1, 1, CV_8UC3, cv::Scalar(static_cast<int>(180.0 * k / std::max<std::size_t>(1, used.size())), 200, 255));
    cv::cvtColor(hue, hue, cv::COLOR_HSV2BGR);
    const cv::Vec3b c = hue.at<cv::Vec3b>(0, 0);
    const cv::Scalar colour(c[0], c[1], c[2]);
    std::vector<cv::Point> pts;
    for (const auto& p : d.pixels) {
      pts.push_back(cv::Point(static_cast<int>(p.x * scale), static_cast<int>(p.y * scale)));
      const int cx = std::clamp(static_cast<int>(p.x / image_size.width * kCols), 0, kCols - 1);
      const int cy = std::clamp(static_cast<int>(p.y / image_size.height * kRows), 0, kRows - 1);
      cells.insert(cy * kCols + cx);
    }
    std::vector<cv::Point> hull;
    cv::convexHull(pts, hull);
    cv::Mat layer = canvas.clone();
    cv::fillConvexPoly(layer, hull, colour, cv::LINE_AA);
    cv::addWeighted(layer, 0.25, canvas, 0.75, 0.0, canvas);
    cv::polylines(canvas, hull, true, colour, 1, cv::LINE_AA);
    for (const auto& p : pts) cv::circle(canvas, p, 1, colour, cv::FILLED);
  }
  for (int i = 1; i < kCols; ++i) cv::line(canvas, {size.width * i / kCols, 0}, {size.width * i / kCols, size.height}, {90, 90, 90});
  for (int i = 1; i < kRows; ++i) cv::line(canvas, {0, size.height * i / kRows}, {size.width, size.height * i / kRows}, {90, 90, 90});
  const double frac = static_cast<double>(cells.size()) / (kCols * kRows);
  if (covered_fraction) *covered_fraction = frac;
  char text[128];
  std::snprintf(text, sizeof text, "%zu views; corners in %d of %d cells (%.0f %%)", used.size(), static_cast<int>(cells.size()),
                kCols * kRows, 100.0 * frac);
  cv::putText(canvas, text, {10, size.height - 12}, cv::FONT_HERSHEY_SIMPLEX, 0.6, {255, 255, 255}, 1, cv::LINE_AA);
  return canvas;
}

cv::Mat ViewErrorPlot(const std::vector<std::string>& names, const std::vector<double>& rms_px,
                      const std::vector<bool>& dropped) {
  const int n = static_cast<int>(rms_px.size());
  const int width = std::max(480, 60 + 28 * n), height = 340, left = 50, bottom = 112, top = 30;
  cv::Mat canvas(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  double top_value = 0.0;
  for (double v : rms_px) top_value = std::max(top_value, v);
  top_value = std::max(top_value * 1.15, 0.1);
  const int plot_h = height - bottom - top;
  auto y_of = [&](double v) { return top + plot_h - static_cast<int>(plot_h * v / top_value); };
  cv::line(canvas, {left, top}, {left, top + plot_h}, {0, 0, 0});
  cv::line(canvas, {left, top + plot_h}, {width - 10, top + plot_h}, {0, 0, 0});
  for (int t = 0; t <= 4; ++t) {
    const double v = top_value * t / 4.0;
    char label[32];
    std::snprintf(label, sizeof label, "%.2f", v);
    cv::putText(canvas, label, {4, y_of(v) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.35, {0, 0, 0}, 1, cv::LINE_AA);
  }
  std::vector<double> kept;
  for (int i = 0; i < n; ++i)
    if (!dropped[i] && rms_px[i] >= 0) kept.push_back(rms_px[i]);
  for (int i = 0; i < n; ++i) {
    const int x0 = left + 8 + 28 * i;
    const cv::Scalar colour = dropped[i] ? cv::Scalar(40, 40, 220) : cv::Scalar(180, 120, 40);
    if (rms_px[i] >= 0) cv::rectangle(canvas, {x0, y_of(rms_px[i])}, {x0 + 18, top + plot_h}, colour, cv::FILLED);
    std::string name = i < static_cast<int>(names.size()) ? names[i] : std::to_string(i);
    if (name.size() > 14) name = name.substr(name.size() - 14);
    // The name written along the bar's axis, reading downwards from under the bar.
    const int room = height - top - plot_h - 6;
    cv::Mat text(18, room, CV_8UC3, cv::Scalar(255, 255, 255));
    cv::putText(text, name, {2, 13}, cv::FONT_HERSHEY_SIMPLEX, 0.38, {0, 0, 0}, 1, cv::LINE_AA);
    cv::Mat rotated;
    cv::rotate(text, rotated, cv::ROTATE_90_CLOCKWISE);
    const cv::Rect roi(x0, top + plot_h + 4, rotated.cols, rotated.rows);
    if (roi.x + roi.width <= width && roi.y + roi.height <= height) rotated.copyTo(canvas(roi));
  }
  if (!kept.empty()) {
    const double med = Median(kept);
    cv::line(canvas, {left, y_of(med)}, {width - 10, y_of(med)}, {0, 160, 0}, 1, cv::LINE_AA);
    char label[64];
    std::snprintf(label, sizeof label, "median %.3f px", med);
    cv::putText(canvas, label, {width - 150, y_of(med) - 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 120, 0}, 1, cv::LINE_AA);
  }
  cv::putText(canvas, "per-view reprojection RMS [px] (red: dropped)", {left, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 0, 0}, 1,
              cv::LINE_AA);
  return canvas;
}

}  // namespace resectar::calib
