// The safety volume's pieces; see safety.h (seed 000 §2.2.3–§2.2.5).
#include "core/track/safety.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include <Eigen/Eigenvalues>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/base/error.h"
#include "core/geometry/surface_repair.h"

namespace resectar::track {

namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Vector2d Apply(const Eigen::Matrix3d& H, const Eigen::Vector2d& p) {
  const Eigen::Vector3d q = H * p.homogeneous();
  return q.hnormalized();
}

cv::Point2f Apply(const Eigen::Matrix3d& H, const cv::Point2f& p) {
  const Eigen::Vector2d q = Apply(H, Eigen::Vector2d(p.x, p.y));
  return {static_cast<float>(q.x()), static_cast<float>(q.y())};
}

Eigen::Matrix3d ToEigen(const cv::Mat& H) {
  Eigen::Matrix3d M;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) M(r, c) = H.at<double>(r, c);
  return M;
}

// Tissue has low contrast: a FAST threshold of 7 instead of ORB's 20 (which found ~100 corners in
// a whole phantom frame and none in a 90 px area), small patches for small areas.
cv::Ptr<cv::ORB> Orb(int features) { return cv::ORB::create(features, 1.2f, 4, 15, 0, 2, cv::ORB::HARRIS_SCORE, 15, 7); }

// Contrast-limited histogram equalisation before ORB: weakly textured tissue (a darker capsule,
// faint vessels) gave too few distinctive corners to find the area again after a loss.
cv::Mat Enhance(const cv::Mat& gray) {
  cv::Mat out;
  cv::createCLAHE(2.0, cv::Size(8, 8))->apply(gray, out);
  return out;
}

double SignedArea(const std::vector<Eigen::Vector2d>& polygon) {
  double a = 0.0;
  for (std::size_t i = 0; i < polygon.size(); ++i) {
    const Eigen::Vector2d& p = polygon[i];
    const Eigen::Vector2d& q = polygon[(i + 1) % polygon.size()];
    a += p.x() * q.y() - q.x() * p.y();
  }
  return 0.5 * a;
}

}  // namespace

bool AreaTrackerOptions::Check(std::string* why) const {
  auto fail = [&](const char* w) {
    if (why) *why = w;
    return false;
  };
  if (max_corners < min_inliers || min_inliers < 4) return fail("max_corners ≥ min_inliers ≥ 4");
  if (klt_window < 5 || klt_levels < 0) return fail("klt_window ≥ 5, klt_levels ≥ 0");
  if (!(forward_backward_px > 0) || !(ransac_px > 0)) return fail("forward_backward_px, ransac_px > 0");
  if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1) || !(max_area_change > 1)) return fail("thresholds out of range");
  if (orb_features < 100 || !(ratio_test > 0 && ratio_test < 1) || min_redetect_inliers < 4) return fail("re-detection");
  return true;
}

const char* ToString(AreaStatus s) {
  switch (s) {
    case AreaStatus::kTracked: return "tracked";
    case AreaStatus::kRedetected: return "redetected";
    case AreaStatus::kLost: return "lost";
  }
  return "?";
}

const char* ToString(VolumeShape s) {
  switch (s) {
    case VolumeShape::kEllipsoid: return "ellipsoid";
    case VolumeShape::kPca: return "pca";
    case VolumeShape::kOffset: return "offset";
  }
  return "?";
}

std::vector<Eigen::Vector2d> MapPolygon(const Eigen::Matrix3d& H, const std::vector<Eigen::Vector2d>& polygon) {
  std::vector<Eigen::Vector2d> out;
  out.reserve(polygon.size());
  for (const Eigen::Vector2d& p : polygon) out.push_back(Apply(H, p));
  return out;
}

cv::Mat PolygonMask(const std::vector<Eigen::Vector2d>& polygon, cv::Size size) {
  cv::Mat mask = cv::Mat::zeros(size, CV_8U);
  std::vector<cv::Point> pts;
  for (const Eigen::Vector2d& p : polygon) {
    if (!p.allFinite() || std::abs(p.x()) > 1e5 || std::abs(p.y()) > 1e5) return mask;
    pts.emplace_back(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
  }
  if (pts.size() >= 3) cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{pts}, cv::Scalar(255));
  return mask;
}

// ------------------------------------------------------------------ AreaTracker

AreaTracker::AreaTracker(const cv::Mat& gray, const std::vector<Eigen::Vector2d>& polygon, const AreaTrackerOptions& options)
    : options_(options), reference_polygon_(polygon) {
  std::string why;
  if (!options_.Check(&why)) throw base::InputError("area tracker options: " + why);
  if (polygon.size() < 3) throw base::InputError("the safety area needs at least 3 vertices");
  reference_area_ = SignedArea(polygon);
  if (std::abs(reference_area_) < 100.0)
    throw base::InputError("the safety area is smaller than 100 px² (" + std::to_string(std::abs(reference_area_)) + ")");
  previous_ = gray.clone();
  Seed(gray, Eigen::Matrix3d::Identity());
  if (static_cast<int>(points_.size()) < options_.min_inliers)
    throw base::InputError("the safety area has too little texture to track: " + std::to_string(points_.size()) +
                           " corners, at least " + std::to_string(options_.min_inliers) + " needed");
  models_.push_back(MakeModel(gray, Eigen::Matrix3d::Identity()));
}

void AreaTracker::Seed(const cv::Mat& gray, const Eigen::Matrix3d& H) {
  cv::Mat mask = PolygonMask(MapPolygon(H, reference_polygon_), gray.size());
  for (const cv::Point2f& p : points_) cv::circle(mask, p, static_cast<int>(options_.min_corner_distance_px), cv::Scalar(0), -1);
  const int wanted = options_.max_corners - static_cast<int>(points_.size());
  if (wanted <= 0 || cv::countNonZero(mask) == 0) return;
  std::vector<cv::Point2f> corners;
  cv::goodFeaturesToTrack(gray, corners, wanted, options_.corner_quality, options_.min_corner_distance_px, mask, 5);
  const Eigen::Matrix3d Hinv = H.inverse();
  for (const cv::Point2f& c : corners) {
    points_.push_back(c);
    reference_points_.push_back(Apply(Hinv, c));
    ids_.push_back(next_id_++);
  }
}

AreaTracker::Model AreaTracker::MakeModel(const cv::Mat& gray, const Eigen::Matrix3d& H) const {
  Model m;
  cv::Mat mask = PolygonMask(MapPolygon(H, reference_polygon_), gray.size());
  // Context around the area, as wide as the area's own radius: the tissue around it is part of
  // its look, and a 90 px area alone held 42 ORB corners, too few to find it again after the
  // view changed.
  const int grow = std::max(15, static_cast<int>(std::sqrt(std::abs(reference_area_) / 3.14159)));
  cv::dilate(mask, mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * grow + 1, 2 * grow + 1)));
  cv::Ptr<cv::ORB> orb = Orb(options_.orb_features / 2);
  orb->detectAndCompute(Enhance(gray), mask, m.keypoints, m.descriptors);
  const Eigen::Matrix3d Hinv = H.inverse();
  for (const cv::KeyPoint& k : m.keypoints) m.reference.push_back(Apply(Hinv, k.pt));
  return m;
}

bool AreaTracker::Accept(const Eigen::Matrix3d& H, int inliers, int total) const {
  if (!H.allFinite() || inliers < options_.min_inliers) return false;
  if (total > 0 && inliers < options_.min_inlier_ratio * total) return false;
  const double area = SignedArea(MapPolygon(H, reference_polygon_));
  const double ratio = area / reference_area_;  // negative: the area flipped over
  if (!(ratio > 1.0 / options_.max_area_change && ratio < options_.max_area_change)) return false;
  // A strongly projective H folds the area near its horizon line: the homogeneous scale must keep
  // its sign over the area and vary by less than 1.5× across it.
  double w_min = std::numeric_limits<double>::infinity(), w_max = -w_min;
  for (const Eigen::Vector2d& p : reference_polygon_) {
    const double w = (H.row(2) * p.homogeneous())(0);
    w_min = std::min(w_min, w);
    w_max = std::max(w_max, w);
  }
  if (!(w_min * w_max > 0) || std::max(std::abs(w_min), std::abs(w_max)) > 1.5 * std::min(std::abs(w_min), std::abs(w_max)))
    return false;
  return true;
}

bool AreaTracker::Redetect(const cv::Mat& gray, Eigen::Matrix3d* H, int* inliers) const {
  cv::Ptr<cv::ORB> orb = Orb(options_.orb_features);
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  orb->detectAndCompute(Enhance(gray), cv::noArray(), keypoints, descriptors);
  if (descriptors.rows < options_.min_redetect_inliers) return false;
  cv::BFMatcher matcher(cv::NORM_HAMMING);
  int best = 0;
  Eigen::Matrix3d best_H;
  for (const Model& m : models_) {
    if (m.descriptors.rows < options_.min_redetect_inliers) continue;
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(m.descriptors, descriptors, knn, 2);
    std::vector<cv::Point2f> from, to;
    for (const auto& k : knn) {
      if (k.size() == 2 && k[0].distance < options_.ratio_test * k[1].distance) {
        from.push_back(m.reference[k[0].queryIdx]);
        to.push_back(keypoints[k[0].trainIdx].pt);
      }
    }
    if (static_cast<int>(from.size()) < options_.min_redetect_inliers) continue;
    cv::Mat inlier_mask;
    cv::Mat Hcv = cv::findHomography(from, to, cv::RANSAC, options_.ransac_px, inlier_mask, 2000, 0.995);
    if (Hcv.empty()) continue;
    const int n = cv::countNonZero(inlier_mask);
    const Eigen::Matrix3d Hm = ToEigen(Hcv);
      if (n >= options_.min_redetect_inliers && n > best && Accept(Hm, n, 0)) {
      best = n;
      best_H = Hm;
    }
  }
  if (best == 0) return false;
  *H = best_H;
  *inliers = best;
  return true;
}

void AreaTracker::DropCorners(const std::vector<int>& drop) {
  if (drop.empty()) return;
  std::vector<int> sorted = drop;
  std::sort(sorted.begin(), sorted.end());
  std::size_t k = 0;
  for (std::size_t i = 0; i < ids_.size(); ++i) {
    if (std::binary_search(sorted.begin(), sorted.end(), ids_[i])) continue;
    points_[k] = points_[i];
    reference_points_[k] = reference_points_[i];
    ids_[k] = ids_[i];
    ++k;
  }
  points_.resize(k);
  reference_points_.resize(k);
  ids_.resize(k);
}

AreaTrackFrame AreaTracker::Track(const cv::Mat& gray) {
  AreaTrackFrame f;
  bool ok = false;
  if (!lost_ && points_.size() >= 4) {
    std::vector<cv::Point2f> next, back;
    std::vector<unsigned char> st1, st2;
    std::vector<float> err;
    const cv::Size window(options_.klt_window, options_.klt_window);
    const cv::TermCriteria term(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
    // Each corner starts where the last frame step would take it (constant velocity): the scope's
    // fast pans move the area further per frame than the pyramid's reach from a standing start.
    next.reserve(points_.size());
    for (const cv::Point2f& p : points_) next.push_back(Apply(last_step_, p));
    cv::calcOpticalFlowPyrLK(previous_, gray, points_, next, st1, err, window, options_.klt_levels, term,
                             cv::OPTFLOW_USE_INITIAL_FLOW);
    cv::calcOpticalFlowPyrLK(gray, previous_, next, back, st2, err, window, options_.klt_levels, term);
    std::vector<cv::Point2f> kept, kept_prev, kept_ref;
    std::vector<int> kept_ids;
    for (std::size_t i = 0; i < points_.size(); ++i) {
      if (!st1[i] || !st2[i]) continue;
      const cv::Point2f d = back[i] - points_[i];
      if (std::hypot(d.x, d.y) > options_.forward_backward_px) continue;
      if (next[i].x < 0 || next[i].y < 0 || next[i].x >= gray.cols || next[i].y >= gray.rows) continue;
      kept.push_back(next[i]);
      kept_prev.push_back(points_[i]);
      kept_ref.push_back(reference_points_[i]);
      kept_ids.push_back(ids_[i]);
    }
    f.corners = static_cast<int>(kept.size());
    if (kept.size() >= 4) {
      // Frame to frame, composed onto the last: a curved area's parallax grows with the viewpoint's
      // change since the reference, which one homography from the reference does not absorb. The
      // step is affine: composed homographies of a small area random-walk in their projective
      // terms (the homogeneous scale varied 1.5× across a 90 px area within 35 frames).
      cv::Mat inlier_mask;
      cv::Mat A = cv::estimateAffine2D(kept_prev, kept, inlier_mask, cv::RANSAC, options_.ransac_px, 2000, 0.995);
      if (!A.empty()) {
        Eigen::Matrix3d step = Eigen::Matrix3d::Identity();
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 3; ++c) step(r, c) = A.at<double>(r, c);
        Eigen::Matrix3d H = step * H_;
        last_step_ = step;
        H /= H(2, 2);
        const int n = cv::countNonZero(inlier_mask);
        if (Accept(H, n, static_cast<int>(kept.size()))) {
          ok = true;
          H_ = H;
          f.status = AreaStatus::kTracked;
          f.inliers = n;
          points_.clear();
          reference_points_.clear();
          ids_.clear();
          for (std::size_t i = 0; i < kept.size(); ++i) {
            if (!inlier_mask.at<unsigned char>(static_cast<int>(i))) continue;
            points_.push_back(kept[i]);
            reference_points_.push_back(kept_ref[i]);
            ids_.push_back(kept_ids[i]);
          }
          if (static_cast<int>(points_.size()) < options_.max_corners / 2) Seed(gray, H_);
          confident_run_ = (n >= 0.8 * kept.size()) ? confident_run_ + 1 : 0;
          if (confident_run_ >= options_.model_update_frames && models_.size() < 4) {
            models_.push_back(MakeModel(gray, H_));
            confident_run_ = 0;
          }
        }
      }
    }
  }
  if (!ok) {
    Eigen::Matrix3d H;
    int n = 0;
    confident_run_ = 0;
    if (Redetect(gray, &H, &n)) {
      ok = true;
      lost_ = false;
      H_ = H;
      f.status = AreaStatus::kRedetected;
      last_step_ = Eigen::Matrix3d::Identity();
      f.inliers = n;
      points_.clear();
      reference_points_.clear();
      ids_.clear();
      Seed(gray, H_);
      f.corners = static_cast<int>(points_.size());
    } else {
      lost_ = true;
      last_step_ = Eigen::Matrix3d::Identity();
      points_.clear();
      reference_points_.clear();
      ids_.clear();
      f.status = AreaStatus::kLost;
    }
  }
  previous_ = gray.clone();
  if (ok) {
    f.H = H_;
    f.polygon = MapPolygon(H_, reference_polygon_);
    f.ids = ids_;
    f.points = points_;
  }
  return f;
}

// ------------------------------------------------------------------ surfaces and volumes

AreaSurface SurfaceFromDepth(const cv::Mat& depth, const cv::Mat& mask, const cv::Mat& K, const cv::Mat& distortion,
                             int step, double max_jump_mm) {
  AreaSurface s;
  step = std::max(1, step);
  const int gw = (depth.cols + step - 1) / step, gh = (depth.rows + step - 1) / step;
  std::vector<int> index(static_cast<std::size_t>(gw) * gh, -1);
  std::vector<cv::Point2f> pixels;
  std::vector<float> z;
  for (int gy = 0; gy < gh; ++gy)
    for (int gx = 0; gx < gw; ++gx) {
      const int x = gx * step, y = gy * step;
      const float d = depth.at<float>(y, x);
      if (!(d > 0) || (!mask.empty() && !mask.at<unsigned char>(y, x))) continue;
      index[static_cast<std::size_t>(gy) * gw + gx] = static_cast<int>(pixels.size());
      pixels.emplace_back(static_cast<float>(x), static_cast<float>(y));
      z.push_back(d);
    }
  if (pixels.empty()) return s;
  std::vector<cv::Point2f> normalised;
  cv::undistortPoints(pixels, normalised, K, distortion);
  s.points.reserve(pixels.size());
  for (std::size_t i = 0; i < pixels.size(); ++i)
    s.points.emplace_back(normalised[i].x * z[i], normalised[i].y * z[i], z[i]);
  std::vector<Eigen::Vector3i> faces;
  auto at = [&](int gx, int gy) { return index[static_cast<std::size_t>(gy) * gw + gx]; };
  auto flat = [&](int a, int b, int c) {
    const double lo = std::min({z[a], z[b], z[c]}), hi = std::max({z[a], z[b], z[c]});
    return hi - lo < max_jump_mm;
  };
  for (int gy = 0; gy + 1 < gh; ++gy)
    for (int gx = 0; gx + 1 < gw; ++gx) {
      const int a = at(gx, gy), b = at(gx + 1, gy), c = at(gx, gy + 1), d = at(gx + 1, gy + 1);
      if (a >= 0 && b >= 0 && c >= 0 && flat(a, b, c)) faces.emplace_back(a, c, b);
      if (b >= 0 && c >= 0 && d >= 0 && flat(b, c, d)) faces.emplace_back(b, c, d);
    }
  s.mesh.V.resize(static_cast<Eigen::Index>(s.points.size()), 3);
  for (std::size_t i = 0; i < s.points.size(); ++i) s.mesh.V.row(static_cast<Eigen::Index>(i)) = s.points[i].transpose();
  s.mesh.F.resize(static_cast<Eigen::Index>(faces.size()), 3);
  for (std::size_t i = 0; i < faces.size(); ++i) s.mesh.F.row(static_cast<Eigen::Index>(i)) = faces[i].transpose();
  return s;
}

int RejectSurfaceOutliers(AreaSurface* s, double min_band_mm) {
  std::vector<Eigen::Vector3d>& pts = s->points;
  const int n = static_cast<int>(pts.size());
  if (n < 12) return 0;
  // Stereo outliers lie along the viewing rays (a wrong disparity moves a point in depth only),
  // so the robust model is the depth over the image: z = quadric(x/z, y/z) in the camera the
  // points are given in. It starts from the median depth with a band of 3 σ (σ from the median
  // absolute deviation); each round refits on the points inside the band and narrows it to 3 σ of
  // their residuals (never wider: a wider band lets outliers into the next fit). A fitted
  // surface in 3D (a plane, then a quadric over it) was tried first: its RANSAC plane ran along
  // the rays through a highlight and kept a quarter of an area 50–200 mm behind the tissue.
  std::vector<double> z(n), r(n);
  for (int i = 0; i < n; ++i) z[i] = pts[i].z();
  std::vector<double> tmp = z;
  std::nth_element(tmp.begin(), tmp.begin() + n / 2, tmp.end());
  double z_median = tmp[n / 2];
  tmp.clear();
  if (std::isfinite(s->prior_depth_mm)) {
    // The spread about the prior, from the points within 15 mm of it (a tilted patch spans ±6 mm).
    z_median = s->prior_depth_mm;
    for (int i = 0; i < n; ++i)
      if (std::abs(z[i] - z_median) < 15.0) tmp.push_back(std::abs(z[i] - z_median));
    if (tmp.size() < 12) return 0;  // nothing near the prior: left to the next reconstruction
  } else {
    for (int i = 0; i < n; ++i) tmp.push_back(std::abs(z[i] - z_median));
  }
  std::nth_element(tmp.begin(), tmp.begin() + tmp.size() / 2, tmp.end());
  double band = std::max(2.0 * min_band_mm, 3.0 * 1.4826 * tmp[tmp.size() / 2]);
  for (int i = 0; i < n; ++i) r[i] = z[i] - z_median;
  for (int round = 0; round < 4; ++round) {
    std::vector<int> in;
    for (int i = 0; i < n; ++i)
      if (std::abs(r[i]) <= band) in.push_back(i);
    if (in.size() < 12) break;
    Eigen::MatrixXd A(static_cast<Eigen::Index>(in.size()), 6);
    Eigen::VectorXd b(static_cast<Eigen::Index>(in.size()));
    for (std::size_t k = 0; k < in.size(); ++k) {
      const Eigen::Vector3d& p = pts[in[k]];
      const double x = p.x() / p.z(), y = p.y() / p.z();
      A.row(static_cast<Eigen::Index>(k)) << 1, x, y, x * x, x * y, y * y;
      b(static_cast<Eigen::Index>(k)) = p.z();
    }
    const Eigen::VectorXd q = A.colPivHouseholderQr().solve(b);
    std::vector<double> abs_r;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d& p = pts[i];
      const double x = p.x() / p.z(), y = p.y() / p.z();
      r[i] = p.z() - (q(0) + q(1) * x + q(2) * y + q(3) * x * x + q(4) * x * y + q(5) * y * y);
      if (std::abs(r[i]) <= band) abs_r.push_back(std::abs(r[i]));
    }
    if (abs_r.size() < 12) break;
    const std::size_t mid = abs_r.size() / 2;
    std::nth_element(abs_r.begin(), abs_r.begin() + static_cast<std::ptrdiff_t>(mid), abs_r.end());
    band = std::min(band, std::max(min_band_mm, 3.0 * 1.4826 * abs_r[mid]));
  }
  std::vector<int> remap(n, -1);
  std::vector<Eigen::Vector3d> kept;
  for (int i = 0; i < n; ++i) {
    if (std::abs(r[i]) > band) continue;
    remap[i] = static_cast<int>(kept.size());
    kept.push_back(pts[i]);
  }
  const int removed = n - static_cast<int>(kept.size());
  if (removed == 0) return 0;
  std::vector<Eigen::Vector3i> faces;
  for (Eigen::Index f = 0; f < s->mesh.F.rows(); ++f) {
    const int a = remap[s->mesh.F(f, 0)], b = remap[s->mesh.F(f, 1)], c = remap[s->mesh.F(f, 2)];
    if (a >= 0 && b >= 0 && c >= 0) faces.emplace_back(a, b, c);
  }
  pts = std::move(kept);
  s->mesh.V.resize(static_cast<Eigen::Index>(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) s->mesh.V.row(static_cast<Eigen::Index>(i)) = pts[i].transpose();
  s->mesh.F.resize(static_cast<Eigen::Index>(faces.size()), 3);
  for (std::size_t i = 0; i < faces.size(); ++i) s->mesh.F.row(static_cast<Eigen::Index>(i)) = faces[i].transpose();
  return removed;
}

SafetyVolume::SafetyVolume(AreaSurface surface, const SafetyVolumeOptions& options)
    : options_(options), surface_(std::move(surface)) {
  outliers_ = options_.outlier_band_mm > 0 ? RejectSurfaceOutliers(&surface_, options_.outlier_band_mm) : 0;
  const std::vector<Eigen::Vector3d>& all = surface_.points;
  if (all.size() < 10)
    throw base::InputError("the safety area's cloud has " + std::to_string(all.size()) + " points, at least 10 needed");
  // The fit uses a subsample (every k-th point) of the cloud.
  const std::size_t stride = std::max<std::size_t>(1, all.size() / static_cast<std::size_t>(std::max(10, options_.max_points)));
  std::vector<Eigen::Vector3d> pts;
  for (std::size_t i = 0; i < all.size(); i += stride) pts.push_back(all[i]);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : pts) cov += (p - mean) * (p - mean).transpose();
  cov /= static_cast<double>(pts.size());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Eigen::Matrix3d pca;
  for (int k = 0; k < 3; ++k) pca.col(k) = eig.eigenvectors().col(2 - k);  // largest first
  if (pca.determinant() < 0) pca.col(2) = -pca.col(2);
  axes_ = options_.shape == VolumeShape::kEllipsoid ? Eigen::Matrix3d::Identity() : pca;
  // Trimming: the share `trim` of points farthest from the mean in the PCA's whitened metric.
  const Eigen::Vector3d sd = eig.eigenvalues().reverse().cwiseMax(1e-6).cwiseSqrt();
  std::vector<std::pair<double, std::size_t>> order;
  for (std::size_t i = 0; i < pts.size(); ++i)
    order.emplace_back((pca.transpose() * (pts[i] - mean)).cwiseQuotient(sd).squaredNorm(), i);
  std::sort(order.begin(), order.end());
  const std::size_t keep = std::max<std::size_t>(10, static_cast<std::size_t>(std::floor((1.0 - options_.trim) * pts.size())));
  std::vector<Eigen::Vector3d> q;  // kept points in the volume's axes
  for (std::size_t i = 0; i < std::min(keep, order.size()); ++i) q.push_back(axes_.transpose() * (pts[order[i].second] - mean));
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (const auto& p : q) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const Eigen::Vector3d c = 0.5 * (lo + hi);
  const Eigen::Vector3d h = (0.5 * (hi - lo)).cwiseMax(options_.min_radius_mm);
  double s = 0.0;
  for (const auto& p : q) s = std::max(s, (p - c).cwiseQuotient(h).norm());
  radii_ = std::max(s, 1e-6) * h;
  centre_ = mean + axes_ * c;
  if (surface_.mesh.F.rows() > 0) query_ = std::make_unique<geometry::SurfaceQuery>(surface_.mesh);
}

SafetyVolume::~SafetyVolume() = default;
SafetyVolume::SafetyVolume(SafetyVolume&&) noexcept = default;
SafetyVolume& SafetyVolume::operator=(SafetyVolume&&) noexcept = default;

double SafetyVolume::DistanceToSurface(const Eigen::Vector3d& p) const {
  if (query_) return query_->Distance(p);
  double best = std::numeric_limits<double>::infinity();
  for (const auto& q : surface_.points) best = std::min(best, (q - p).squaredNorm());
  return std::sqrt(best);
}

double SafetyVolume::DistanceToVolume(const Eigen::Vector3d& p) const {
  if (options_.shape == VolumeShape::kOffset) return std::max(0.0, DistanceToSurface(p) - options_.offset_mm);
  return DistanceToEllipsoid(radii_, axes_.transpose() * (p - centre_));
}

namespace {

std::vector<Eigen::Vector3d> EllipsoidSamples(const Eigen::Vector3d& centre, const Eigen::Matrix3d& axes,
                                              const Eigen::Vector3d& radii) {
  std::vector<Eigen::Vector3d> out;
  constexpr int kLat = 12, kLon = 24;
  for (int i = 0; i <= kLat; ++i) {
    const double th = kPi * i / kLat;
    for (int j = 0; j < (i == 0 || i == kLat ? 1 : kLon); ++j) {
      const double ph = 2 * kPi * j / kLon;
      const Eigen::Vector3d u(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
      out.push_back(centre + axes * radii.cwiseProduct(u));
    }
  }
  return out;
}

cv::Mat HullMask(const std::vector<Eigen::Vector3d>& pts, const cv::Mat& K, const cv::Mat& distortion, cv::Size size) {
  cv::Mat mask = cv::Mat::zeros(size, CV_8U);
  std::vector<cv::Point3f> in_front;
  for (const Eigen::Vector3d& q : pts)
    if (q.z() > 1.0) in_front.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
  if (in_front.size() < 3) return mask;
  std::vector<cv::Point2f> px;
  cv::projectPoints(in_front, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, distortion, px);
  std::vector<cv::Point> ipx, hull;
  for (const auto& p : px) {
    if (std::abs(p.x) > 1e5 || std::abs(p.y) > 1e5) continue;
    ipx.emplace_back(static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
  }
  if (ipx.size() < 3) return mask;
  cv::convexHull(ipx, hull);
  cv::fillConvexPoly(mask, hull, cv::Scalar(255));
  return mask;
}

}  // namespace

cv::Mat ProjectEllipsoid(const Eigen::Vector3d& centre, const Eigen::Matrix3d& axes, const Eigen::Vector3d& radii,
                         const cv::Mat& K, const cv::Mat& distortion, cv::Size size) {
  return HullMask(EllipsoidSamples(centre, axes, radii), K, distortion, size);
}

double DistanceToEllipsoid(const Eigen::Vector3d& radii, const Eigen::Vector3d& p) {
  const Eigen::Vector3d y = p.cwiseAbs();
  if (y.cwiseQuotient(radii).squaredNorm() <= 1.0) return 0.0;
  // Outside: the closest point x_i = a_i² y_i / (t + a_i²) for the root t > 0 of
  // F(t) = Σ (a_i y_i / (t + a_i²))² − 1, which decreases from F(0) > 0 and is ≤ 0 at
  // t = ‖a∘y‖ (Eberly, "Distance from a point to an ellipse, an ellipsoid, or a
  // hyperellipsoid"); bisection, as robust as the root is simple.
  const Eigen::Vector3d a2 = radii.cwiseAbs2();
  auto F = [&](double t) {
    double s = 0.0;
    for (int i = 0; i < 3; ++i) {
      const double r = radii(i) * y(i) / (t + a2(i));
      s += r * r;
    }
    return s - 1.0;
  };
  double lo = 0.0, hi = radii.cwiseProduct(y).norm();
  for (int it = 0; it < 200 && hi - lo > 1e-12 * (1.0 + hi); ++it) {
    const double mid = 0.5 * (lo + hi);
    (F(mid) > 0 ? lo : hi) = mid;
  }
  const double t = 0.5 * (lo + hi);
  Eigen::Vector3d x;
  for (int i = 0; i < 3; ++i) x(i) = a2(i) * y(i) / (t + a2(i));
  return (x - y).norm();
}

cv::Mat ProjectVolume(const SafetyVolume& volume, const Eigen::Isometry3d& eye_from_volume, const cv::Mat& K,
                      const cv::Mat& distortion, cv::Size size) {
  if (volume.shape() != VolumeShape::kOffset)
    return ProjectEllipsoid(eye_from_volume * volume.centre(), eye_from_volume.linear() * volume.axes(), volume.radii(), K,
                            distortion, size);
  return ProjectOffsetSurface(volume.surface(), volume.offset_mm(), eye_from_volume, K, distortion, size);
}

cv::Mat ProjectOffsetSurface(const AreaSurface& surface, double offset_mm, const Eigen::Isometry3d& eye_from_volume,
                             const cv::Mat& K, const cv::Mat& distortion, cv::Size size) {
  cv::Mat mask = cv::Mat::zeros(size, CV_8U);
  std::vector<cv::Point3f> in_front;
  std::vector<float> depth;
  for (const Eigen::Vector3d& p : surface.points) {
    const Eigen::Vector3d q = eye_from_volume * p;
    if (q.z() <= 1.0) continue;
    in_front.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    depth.push_back(static_cast<float>(q.z()));
  }
  if (in_front.size() < 3) return mask;
  std::vector<cv::Point2f> px;
  cv::projectPoints(in_front, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, distortion, px);
  // The offset surface: the reconstructed surface's triangles filled, grown by the margin's
  // image size at the surface's median depth.
  const geometry::TriMesh& m = surface.mesh;
  std::vector<int> slot(surface.points.size(), -1);
  {
    int k = 0;
    for (std::size_t i = 0; i < surface.points.size(); ++i) {
      if ((eye_from_volume * surface.points[i]).z() > 1.0) slot[i] = k++;
    }
  }
  for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
    std::vector<cv::Point> tri;
    for (int c = 0; c < 3; ++c) {
      const int s = slot[m.F(f, c)];
      if (s < 0) break;
      tri.emplace_back(static_cast<int>(std::lround(px[s].x)), static_cast<int>(std::lround(px[s].y)));
    }
    if (tri.size() == 3) cv::fillConvexPoly(mask, tri, cv::Scalar(255));
  }
  for (const auto& p : px) {
    if (p.x >= 0 && p.y >= 0 && p.x < size.width && p.y < size.height)
      mask.at<unsigned char>(static_cast<int>(p.y), static_cast<int>(p.x)) = 255;
  }
  std::nth_element(depth.begin(), depth.begin() + depth.size() / 2, depth.end());
  const double r = K.at<double>(0, 0) * offset_mm / std::max(1.0f, depth[depth.size() / 2]);
  const int k = std::max(1, static_cast<int>(std::lround(r)));
  cv::dilate(mask, mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * k + 1, 2 * k + 1)));
  return mask;
}

const char* GaugeLevel(double d, double near_mm, double far_mm) {
  if (!std::isfinite(d)) return "";
  if (d < near_mm) return "danger";
  if (d <= far_mm) return "warning";
  return "safe";
}

}  // namespace resectar::track
