#include "core/track/tracker.h"

#include <algorithm>
#include <memory>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <thread>
#include <unordered_map>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/thread_pool.h"
#include "core/base/error.h"
#include "core/base/options.h"
#include "core/geometry/rasterizer.h"
#include "core/track/hamming.h"

namespace resectar::track {

bool DatabaseOptions::Check() const {
  RESECTAR_CHECK_OPTION(features_per_keyframe >= 50 && background_radius_px > 0 && detect_max_width >= 160);
  return true;
}

bool TrackerOptions::Check() const {
  RESECTAR_CHECK_OPTION(global_queries >= 50);
  RESECTAR_CHECK_OPTION(features >= 50 && ratio > 0 && ratio < 1 && ransac_px > 0 && ransac_iterations >= 10);
  RESECTAR_CHECK_OPTION(place_radius_mm >= 0 && place_radius_mm <= 20);
  RESECTAR_CHECK_OPTION(min_inliers >= 6 && min_inlier_ratio >= 0 && min_inlier_ratio <= 1);
  RESECTAR_CHECK_OPTION(max_reprojection_px > 0 && min_organ_inliers >= 0 && min_guided_inliers >= 0);
  RESECTAR_CHECK_OPTION(guided_max_hamming > 0 && guided_max_hamming <= 256);
  RESECTAR_CHECK_OPTION(prior_max_hamming > 0 && prior_max_hamming <= 256 && prior_radius_px > 0 && detect_max_width >= 160);
  return true;
}

const char* ToString(TrackStatus s) {
  switch (s) {
    case TrackStatus::kTracking: return "tracking";
    case TrackStatus::kLowConfidence: return "low_confidence";
    case TrackStatus::kLost: return "lost";
  }
  return "lost";
}

namespace {

// Tissue has low contrast: a lower FAST threshold than ORB's default 20.
cv::Ptr<cv::ORB> MakeOrb(int n) { return cv::ORB::create(n, 1.3f, 6, 19, 0, 2, cv::ORB::HARRIS_SCORE, 19, 8); }

cv::Mat Gray(const cv::Mat& bgr) {
  cv::Mat g;
  if (bgr.channels() == 1) return bgr;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  return g;
}

cv::Mat ToCv(const Eigen::Matrix3d& K) {
  return (cv::Mat_<double>(3, 3) << K(0, 0), K(0, 1), K(0, 2), K(1, 0), K(1, 1), K(1, 2), K(2, 0), K(2, 1), K(2, 2));
}

// ORB on the image (downscaled to at most `max_width` when it is wider), in horizontal stripes
// detected in parallel — detection is the largest fixed cost of a frame, and one ORB call uses
// one core. Each stripe is detected with a margin wide enough for ORB's border at its coarsest
// pyramid level and keeps the keypoints inside its own rows, so the stripes' keypoints do not
// repeat. Keypoints come back in full-resolution pixels.
void DetectOrb(const std::vector<cv::Ptr<cv::ORB>>& orbs, const cv::Mat& image, int max_width,
               std::vector<cv::KeyPoint>* kps, cv::Mat* desc) {
  const cv::Mat gray = Gray(image);
  double f = 1.0;
  cv::Mat small = gray;
  if (gray.cols > max_width) {
    f = static_cast<double>(gray.cols) / max_width;
    // Bilinear: INTER_AREA at a non-integer ratio costs more than the detection it saves.
    cv::resize(gray, small, cv::Size(max_width, static_cast<int>(std::lround(gray.rows / f))), 0, 0, cv::INTER_LINEAR);
  }
  const int stripes = small.rows >= 400 ? static_cast<int>(orbs.size()) : 1;
  std::vector<std::vector<cv::KeyPoint>> k(stripes);
  std::vector<cv::Mat> d(stripes);
  const int margin = 96;  // > ORB's edge threshold (19 px) × the coarsest level's scale (1.2⁷ ≈ 3.6)
  auto stripe = [&](int s) {
    const int y0 = small.rows * s / stripes, y1 = small.rows * (s + 1) / stripes;
    const int a = std::max(0, y0 - margin), b = std::min(small.rows, y1 + margin);
    std::vector<cv::KeyPoint> kk;
    cv::Mat dd;
    orbs[s]->detectAndCompute(small.rowRange(a, b), cv::noArray(), kk, dd);
    std::vector<int> keep;
    for (std::size_t i = 0; i < kk.size(); ++i) {
      kk[i].pt.y += static_cast<float>(a);
      if (kk[i].pt.y >= y0 && kk[i].pt.y < y1) keep.push_back(static_cast<int>(i));
    }
    d[s] = cv::Mat(static_cast<int>(keep.size()), 32, CV_8U);
    for (std::size_t i = 0; i < keep.size(); ++i) {
      k[s].push_back(kk[keep[i]]);
      dd.row(keep[i]).copyTo(d[s].row(static_cast<int>(i)));
    }
  };
  // Our pool rather than cv::parallel_for_: OpenCV's pool serves one parallel region at a time,
  // and the live loop calls this from the detection thread while the matching thread matches,
  // so the stripes ran one after the other.
  base::SharedThreadPool().ParallelFor(0, stripes, [&](std::ptrdiff_t s) { stripe(static_cast<int>(s)); });
  kps->clear();
  std::vector<cv::Mat> rows;
  for (int s = 0; s < stripes; ++s) {
    kps->insert(kps->end(), k[s].begin(), k[s].end());
    if (!d[s].empty()) rows.push_back(d[s]);
  }
  if (rows.empty()) {
    desc->release();
  } else {
    cv::vconcat(rows, *desc);
  }
  if (f != 1.0) {
    // Pixel centres: x_full = (x_small + 0.5)·f − 0.5.
    for (cv::KeyPoint& kp : *kps) {
      kp.pt.x = static_cast<float>((kp.pt.x + 0.5) * f - 0.5);
      kp.pt.y = static_cast<float>((kp.pt.y + 0.5) * f - 0.5);
      kp.size = static_cast<float>(kp.size * f);
    }
  }
}

// One ORB per stripe, `n` features in all.
std::vector<cv::Ptr<cv::ORB>> MakeOrbs(int n, int stripes) {
  std::vector<cv::Ptr<cv::ORB>> orbs;
  for (int s = 0; s < stripes; ++s) orbs.push_back(MakeOrb((n + stripes - 1) / stripes));
  return orbs;
}

}  // namespace

double PoseSigmaPx(const Eigen::Isometry3d& T, const std::vector<Eigen::Vector3d>& inliers, const Eigen::Matrix3d& K,
                   double rms_px, const Eigen::Vector3d& point) {
  const double fx = K(0, 0), fy = K(1, 1);
  const auto jacobian = [&](const Eigen::Vector3d& Xc, Eigen::Matrix<double, 2, 6>* J) {
    const double iz = 1.0 / Xc.z(), iz2 = iz * iz;
    Eigen::Matrix<double, 2, 3> dp;
    dp << fx * iz, 0, -fx * Xc.x() * iz2, 0, fy * iz, -fy * Xc.y() * iz2;
    Eigen::Matrix<double, 3, 6> dX;
    dX.leftCols<3>().setIdentity();
    dX.rightCols<3>() << 0, Xc.z(), -Xc.y(), -Xc.z(), 0, Xc.x(), Xc.y(), -Xc.x(), 0;  // -[Xc]×
    *J = dp * dX;
  };
  const double inf = std::numeric_limits<double>::infinity();
  const Eigen::Vector3d c = T * point;
  if (inliers.size() < 3 || c.z() <= 1e-6) return inf;
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  for (const Eigen::Vector3d& X : inliers) {
    const Eigen::Vector3d Xc = T * X;
    if (Xc.z() <= 1e-6) continue;
    Eigen::Matrix<double, 2, 6> J;
    jacobian(Xc, &J);
    H += J.transpose() * J;
  }
  const double sigma = std::max(rms_px, 0.5);
  const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(H);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || ldlt.vectorD().minCoeff() <= 1e-9 * ldlt.vectorD().maxCoeff()) {
    return inf;
  }
  Eigen::Matrix<double, 2, 6> Jc;
  jacobian(c, &Jc);
  const Eigen::Matrix<double, 6, 2> X = ldlt.solve(Jc.transpose());
  const Eigen::Matrix2d S = sigma * sigma * (Jc * X);
  const double worst = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(S).eigenvalues().maxCoeff();
  return worst > 0 && std::isfinite(worst) ? std::sqrt(worst) : inf;
}

FeatureDatabase BuildFeatureDatabase(const std::vector<DatabaseView>& views, const Eigen::Matrix3d& K,
                                     const geometry::TriMesh& organ, const std::vector<Eigen::Vector3d>& background,
                                     const DatabaseOptions& options) {
  base::CheckOptions(options, "feature database");
  FeatureDatabase db;
  const std::vector<cv::Ptr<cv::ORB>> orb = MakeOrbs(options.features_per_keyframe, 2);
  std::vector<cv::Mat> rows;
  for (std::size_t v = 0; v < views.size(); ++v) {
    const cv::Mat& img = views[v].image;
    if (img.empty()) continue;
    const geometry::PinholeCamera cam = geometry::PinholeCamera::FromK(K, img.cols, img.rows);
    geometry::RenderBuffers b;
    geometry::RasterOptions ro;
    ro.cull_back_faces = true;
    geometry::Rasterize(organ, views[v].camera_from_reference, cam, &b, ro);
    // The surroundings: SfM points projected into this keyframe, nearest first, outside the organ.
    std::unordered_map<long long, std::pair<double, int>> projected;
    if (options.background) {
      for (std::size_t i = 0; i < background.size(); ++i) {
        const Eigen::Vector3d p = views[v].camera_from_reference * background[i];
        if (p.z() <= 0) continue;
        const Eigen::Vector2d px = cam.Project(p);
        const int x = static_cast<int>(std::lround(px.x())), y = static_cast<int>(std::lround(px.y()));
        if (x < 0 || y < 0 || x >= cam.width || y >= cam.height || b.covered(x, y)) continue;
        const long long key = static_cast<long long>(y) * cam.width + x;
        auto it = projected.find(key);
        if (it == projected.end() || p.z() < it->second.first) projected[key] = {p.z(), static_cast<int>(i)};
      }
    }
    std::vector<cv::KeyPoint> kps;
    cv::Mat desc;
    DetectOrb(orb, img, options.detect_max_width, &kps, &desc);
    const int r = static_cast<int>(std::ceil(options.background_radius_px));
    for (std::size_t k = 0; k < kps.size(); ++k) {
      const int x = static_cast<int>(std::lround(kps[k].pt.x)), y = static_cast<int>(std::lround(kps[k].pt.y));
      if (x < 1 || y < 1 || x >= cam.width - 1 || y >= cam.height - 1) continue;
      bool all = true, any = false;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const bool c = b.covered(x + dx, y + dy);
          all = all && c;
          any = any || c;
        }
      Eigen::Vector3d X;
      unsigned char organ_feature = 0;
      if (all) {
        X = geometry::SurfacePoint(organ, b, x, y);
        organ_feature = 1;
      } else if (!any && !projected.empty()) {
        // The nearest projected SfM point within the radius.
        double best = options.background_radius_px + 1e-9;
        int found = -1;
        for (int dy = -r; dy <= r; ++dy)
          for (int dx = -r; dx <= r; ++dx) {
            const int xx = x + dx, yy = y + dy;
            if (xx < 0 || yy < 0 || xx >= cam.width || yy >= cam.height) continue;
            const auto it = projected.find(static_cast<long long>(yy) * cam.width + xx);
            if (it == projected.end()) continue;
            const double d = std::hypot(xx - kps[k].pt.x, yy - kps[k].pt.y);
            if (d < best) {
              best = d;
              found = it->second.second;
            }
          }
        if (found < 0) continue;
        X = background[found];
      } else {
        continue;  // on the silhouette: depth is ambiguous
      }
      rows.push_back(desc.row(static_cast<int>(k)));
      db.points.push_back(X);
      db.on_organ.push_back(organ_feature);
      db.keyframe.push_back(static_cast<int>(v));
    }
  }
  if (db.points.empty()) {
    throw base::InputError("no keyframe feature has a 3D position (the registered organ is not in the keyframes' views, "
                           "and no SfM point is near a feature)");
  }
  cv::vconcat(rows, db.descriptors);
  return db;
}

struct Tracker::Impl {
  std::vector<cv::Ptr<cv::ORB>> orb;
  cv::Mat K, D;
  bool have_prior = false, have_motion = false;
  Eigen::Isometry3d prior = Eigen::Isometry3d::Identity();   // the last confident pose
  Eigen::Isometry3d motion = Eigen::Isometry3d::Identity();  // its change from the frame before
  void Update(const TrackResult& r) {
    if (r.status != TrackStatus::kTracking) {
      have_prior = have_motion = false;
      return;
    }
    if (have_prior) {
      motion = r.camera_from_reference * prior.inverse();
      have_motion = true;
    }
    prior = r.camera_from_reference;
    have_prior = true;
  }
};

namespace {

Eigen::Isometry3d FromCv(const cv::Mat& rvec, const cv::Mat& tvec) { return io::PoseFromRodrigues(rvec, tvec); }

void ToCvPose(const Eigen::Isometry3d& T, cv::Mat* rvec, cv::Mat* tvec) {
  cv::Mat R(3, 3, CV_64F);
  for (int a = 0; a < 3; ++a)
    for (int c = 0; c < 3; ++c) R.at<double>(a, c) = T.linear()(a, c);
  cv::Rodrigues(R, *rvec);
  *tvec = (cv::Mat_<double>(3, 1) << T.translation().x(), T.translation().y(), T.translation().z());
}

// Refinements start close to the optimum: a few LM iterations suffice.
const cv::TermCriteria kLm(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 8, 1e-7);

cv::Point3f P3(const Eigen::Vector3d& X) {
  return {static_cast<float>(X.x()), static_cast<float>(X.y()), static_cast<float>(X.z())};
}

}  // namespace

namespace {

// Place ids by leader clustering: a point joins the nearest earlier leader within `radius`, or
// leads a new place. Not connected components: chains of near points would merge a whole
// densely featured surface into one place, and the ratio test would then compare nothing.
std::vector<int> GroupPlaces(const std::vector<Eigen::Vector3d>& points, double radius) {
  const int n = static_cast<int>(points.size());
  std::vector<int> place(n);
  for (int i = 0; i < n; ++i) place[i] = i;
  if (radius <= 0) return place;
  auto key = [](const Eigen::Vector3i& c) {
    return (c.x() * 73856093LL) ^ (c.y() * 19349663LL) ^ (c.z() * 83492791LL);
  };
  std::unordered_map<long long, std::vector<int>> leaders;  // cell -> leaders in it
  const double r2 = radius * radius;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3i c = (points[i] / radius).array().floor().cast<int>();
    int best = -1;
    double best_d2 = r2;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const auto it = leaders.find(key(c + Eigen::Vector3i(dx, dy, dz)));
          if (it == leaders.end()) continue;
          for (int j : it->second) {
            const double d2 = (points[i] - points[j]).squaredNorm();
            if (d2 <= best_d2) {
              best_d2 = d2;
              best = j;
            }
          }
        }
    if (best >= 0) {
      place[i] = best;
    } else {
      leaders[key(c)].push_back(i);
    }
  }
  return place;
}

}  // namespace

Tracker::Tracker(FeatureDatabase database, const io::CameraIntrinsics& camera, const TrackerOptions& options)
    : db_(std::move(database)), camera_(camera), options_(options), impl_(std::make_unique<Impl>()) {
  base::CheckOptions(options_, "tracker");
  if (db_.size() == 0) throw base::InputError("the tracker's feature database is empty");
  db_.points_f.clear();
  for (const Eigen::Vector3d& p : db_.points) db_.points_f.push_back(p.cast<float>());
  db_.place = GroupPlaces(db_.points, options_.place_radius_mm);
  if (db_.descriptors.cols != 32 || db_.descriptors.type() != CV_8U || !db_.descriptors.isContinuous()) {
    throw base::InputError("the tracker's feature database does not hold 256-bit ORB descriptors");
  }
  impl_->orb = MakeOrbs(options_.features, 2);
  impl_->K = ToCv(camera_.K);
  impl_->D = cv::Mat(static_cast<int>(camera_.distortion.size()), 1, CV_64F);
  for (Eigen::Index i = 0; i < camera_.distortion.size(); ++i) impl_->D.at<double>(static_cast<int>(i)) = camera_.distortion[i];
}

Tracker::~Tracker() = default;

void Tracker::Reset() { impl_->have_prior = impl_->have_motion = false; }

namespace {

// Guided matching under pose T: each database point projecting within `radius` of a frame
// keypoint with a descriptor within `max_hamming` is a candidate (no ratio test: the position
// already disambiguates); one-to-one on both sides, nearest descriptor wins. (keypoint, db).
std::vector<std::pair<int, int>> Guided(const FeatureDatabase& db, const FrameFeatures& fr, const Eigen::Matrix3d& K,
                                        const Eigen::Isometry3d& T, double radius, int max_hamming) {
  std::vector<std::pair<int, int>> best_kp(fr.keypoints.size(), {max_hamming + 1, -1});  // keypoint -> (distance, db)
  const Eigen::Matrix3f R = T.linear().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  const float fx = static_cast<float>(K(0, 0)), fy = static_cast<float>(K(1, 1)), cx = static_cast<float>(K(0, 2)),
              cy = static_cast<float>(K(1, 2));
  const float rad = static_cast<float>(radius), r2 = rad * rad, inv_cell = 1.0f / fr.cell;
  const unsigned char* dbd = db.descriptors.ptr<unsigned char>(0);
  for (int i = 0; i < db.size(); ++i) {
    const Eigen::Vector3f p = R * db.points_f[i] + t;
    if (p.z() <= 1e-3f) continue;
    const float u = fx * p.x() / p.z() + cx, v = fy * p.y() / p.z() + cy;
    const int gx0 = std::max(0, static_cast<int>(std::floor((u - rad) * inv_cell)));
    const int gx1 = std::min(fr.grid_width - 1, static_cast<int>(std::floor((u + rad) * inv_cell)));
    const int gy0 = std::max(0, static_cast<int>(std::floor((v - rad) * inv_cell)));
    const int gy1 = std::min(fr.grid_height - 1, static_cast<int>(std::floor((v + rad) * inv_cell)));
    if (gx1 < gx0 || gy1 < gy0) continue;
    const unsigned char* d = dbd + 32 * static_cast<std::size_t>(i);
    for (int gy = gy0; gy <= gy1; ++gy) {
      // The cells of a row are contiguous in the compressed layout.
      const int begin = fr.cell_start[gy * fr.grid_width + gx0], end = fr.cell_start[gy * fr.grid_width + gx1 + 1];
      for (int j = begin; j < end; ++j) {
        const float du = fr.cell_xy[2 * j] - u, dv = fr.cell_xy[2 * j + 1] - v;
        if (du * du + dv * dv > r2) continue;
        const int k = fr.cell_keypoints[j];
        const int h = Hamming256(fr.descriptors.ptr<unsigned char>(k), d);
        if (h < best_kp[k].first) best_kp[k] = {h, i};
      }
    }
  }
  std::unordered_map<int, std::pair<int, int>> by_db;  // db -> (distance, keypoint)
  for (std::size_t k = 0; k < best_kp.size(); ++k) {
    if (best_kp[k].second < 0) continue;
    auto it = by_db.find(best_kp[k].second);
    if (it == by_db.end() || best_kp[k].first < it->second.first) by_db[best_kp[k].second] = {best_kp[k].first, static_cast<int>(k)};
  }
  std::vector<std::pair<int, int>> out;
  out.reserve(by_db.size());
  for (const auto& [i, dk] : by_db) out.emplace_back(dk.second, i);
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

FrameFeatures Tracker::Detect(const cv::Mat& bgr) const {
  FrameFeatures fr;
  DetectOrb(impl_->orb, bgr, options_.detect_max_width, &fr.keypoints, &fr.descriptors);
  if (fr.keypoints.empty()) return fr;
  std::vector<cv::Point2f> raw;
  raw.reserve(fr.keypoints.size());
  for (const auto& kp : fr.keypoints) raw.push_back(kp.pt);
  cv::undistortPoints(raw, fr.undistorted, impl_->K, impl_->D, cv::noArray(), impl_->K);
  fr.grid_width = bgr.cols / fr.cell + 1;
  fr.grid_height = bgr.rows / fr.cell + 1;
  const int cells = fr.grid_width * fr.grid_height;
  std::vector<int> cell_of(fr.undistorted.size(), -1);
  fr.cell_start.assign(cells + 1, 0);
  for (std::size_t k = 0; k < fr.undistorted.size(); ++k) {
    const int gx = static_cast<int>(std::floor(fr.undistorted[k].x / fr.cell));
    const int gy = static_cast<int>(std::floor(fr.undistorted[k].y / fr.cell));
    if (gx < 0 || gy < 0 || gx >= fr.grid_width || gy >= fr.grid_height) continue;
    cell_of[k] = gy * fr.grid_width + gx;
    ++fr.cell_start[cell_of[k] + 1];
  }
  for (int c = 0; c < cells; ++c) fr.cell_start[c + 1] += fr.cell_start[c];
  fr.cell_keypoints.assign(fr.cell_start[cells], 0);
  fr.cell_xy.assign(2 * static_cast<std::size_t>(fr.cell_start[cells]), 0.0f);
  std::vector<int> fill(fr.cell_start.begin(), fr.cell_start.end() - 1);
  for (std::size_t k = 0; k < fr.undistorted.size(); ++k) {
    if (cell_of[k] < 0) continue;
    const int j = fill[cell_of[k]]++;
    fr.cell_keypoints[j] = static_cast<int>(k);
    fr.cell_xy[2 * j] = fr.undistorted[k].x;
    fr.cell_xy[2 * j + 1] = fr.undistorted[k].y;
  }
  return fr;
}

TrackResult Tracker::Track(const cv::Mat& bgr) { return Match(Detect(bgr)); }

TrackResult Tracker::Match(const FrameFeatures& fr) {
  TrackResult r;
  r.keypoints = static_cast<int>(fr.keypoints.size());
  if (fr.keypoints.size() < 6 || fr.descriptors.empty()) {
    impl_->Update(r);
    return r;
  }

  // From (keypoint, db) candidates: RANSAC PnP, refinement, two rounds of guided matching
  // around the pose, the final inliers and the confidence.
  // With `start` (the prior path), no RANSAC: the candidates are already near the predicted
  // pose, so refining on those within a shrinking reprojection threshold (12, 6, 3 px) rejects
  // the outliers at a fraction of RANSAC's cost; a wrong start leaves too few for confidence.
  auto solve = [&](const std::vector<std::pair<int, int>>& candidates, const Eigen::Isometry3d* start,
                   TrackResult* out) -> bool {
    *out = TrackResult();
    out->keypoints = r.keypoints;
    out->matches = static_cast<int>(candidates.size());
    if (candidates.size() < 6) return false;
    std::vector<cv::Point3f> object;
    std::vector<cv::Point2f> image;
    for (const auto& [k, i] : candidates) {
      object.push_back(P3(db_.points[i]));
      image.push_back(fr.undistorted[k]);
    }
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    if (start) {
      ToCvPose(*start, &rvec, &tvec);
      std::vector<cv::Point2f> proj;
      for (const double threshold : {12.0, 6.0, options_.ransac_px}) {
        cv::projectPoints(object, rvec, tvec, impl_->K, cv::noArray(), proj);
        std::vector<cv::Point3f> o;
        std::vector<cv::Point2f> im;
        inliers.clear();
        for (std::size_t i = 0; i < proj.size(); ++i) {
          if (cv::norm(proj[i] - image[i]) > threshold) continue;
          inliers.push_back(static_cast<int>(i));
          o.push_back(object[i]);
          im.push_back(image[i]);
        }
        if (inliers.size() < 6) return false;
        cv::solvePnPRefineLM(o, im, impl_->K, cv::noArray(), rvec, tvec, kLm);
      }
    } else {
      bool found = false;
      try {
        found = cv::solvePnPRansac(object, image, impl_->K, cv::noArray(), rvec, tvec, false, options_.ransac_iterations,
                                   static_cast<float>(options_.ransac_px), 0.999, inliers, cv::SOLVEPNP_AP3P);
      } catch (const cv::Exception&) {
        found = false;
      }
      if (!found || inliers.size() < 6) return false;
    }
    out->ransac_inliers = static_cast<int>(inliers.size());
    out->inlier_ratio = static_cast<double>(inliers.size()) / candidates.size();
    std::vector<cv::Point3f> in_obj;
    std::vector<cv::Point2f> in_img;
    std::vector<int> in_db;
    for (int i : inliers) {
      in_obj.push_back(object[i]);
      in_img.push_back(image[i]);
      in_db.push_back(candidates[i].second);
    }
    cv::solvePnPRefineLM(in_obj, in_img, impl_->K, cv::noArray(), rvec, tvec, kLm);
    for (const double radius : {6.0, 3.0}) {
      const auto guided = Guided(db_, fr, camera_.K, FromCv(rvec, tvec), radius, options_.guided_max_hamming);
      if (guided.size() < in_obj.size()) break;  // no better than what we have
      in_obj.clear();
      in_img.clear();
      in_db.clear();
      for (const auto& [k, i] : guided) {
        in_obj.push_back(P3(db_.points[i]));
        in_img.push_back(fr.undistorted[k]);
        in_db.push_back(i);
      }
      cv::solvePnPRefineLM(in_obj, in_img, impl_->K, cv::noArray(), rvec, tvec, kLm);
    }
    // The final inliers: within the RANSAC threshold of the refined pose.
    std::vector<cv::Point2f> proj;
    cv::projectPoints(in_obj, rvec, tvec, impl_->K, cv::noArray(), proj);
    std::vector<cv::Point3f> o2;
    std::vector<cv::Point2f> i2;
    std::vector<int> d2;
    for (std::size_t i = 0; i < proj.size(); ++i) {
      if (cv::norm(proj[i] - in_img[i]) > options_.ransac_px) continue;
      o2.push_back(in_obj[i]);
      i2.push_back(in_img[i]);
      d2.push_back(in_db[i]);
    }
    if (o2.size() < 6) return false;
    cv::solvePnPRefineLM(o2, i2, impl_->K, cv::noArray(), rvec, tvec, kLm);
    cv::projectPoints(o2, rvec, tvec, impl_->K, cv::noArray(), proj);
    double sum = 0.0;
    for (std::size_t i = 0; i < proj.size(); ++i) sum += std::pow(cv::norm(proj[i] - i2[i]), 2);
    out->inliers = static_cast<int>(o2.size());
    for (int i : d2) out->organ_inliers += db_.on_organ[i];
    out->reprojection_px = std::sqrt(sum / proj.size());
    out->camera_from_reference = FromCv(rvec, tvec);
    {
      // At the middle of the organ as this pose shows it: the database's organ points in view.
      std::vector<Eigen::Vector3d> pts;
      for (int i : d2) pts.push_back(db_.points[i]);
      Eigen::Vector3d centre = Eigen::Vector3d::Zero();
      int n = 0;
      const Eigen::Matrix3f R = out->camera_from_reference.linear().cast<float>();
      const Eigen::Vector3f t = out->camera_from_reference.translation().cast<float>();
      for (int i = 0; i < db_.size(); ++i) {
        if (!db_.on_organ[i]) continue;
        const Eigen::Vector3f p = R * db_.points_f[i] + t;
        if (p.z() <= 1e-3f) continue;
        const double u = camera_.K(0, 0) * p.x() / p.z() + camera_.K(0, 2), v = camera_.K(1, 1) * p.y() / p.z() + camera_.K(1, 2);
        if (u < 0 || v < 0 || u >= camera_.width || v >= camera_.height) continue;
        centre += db_.points[i];
        ++n;
      }
      if (n == 0) {
        for (const Eigen::Vector3d& p : pts) centre += p;
        n = static_cast<int>(pts.size());
      }
      out->pose_sigma_px = PoseSigmaPx(out->camera_from_reference, pts, camera_.K, out->reprojection_px, centre / std::max(n, 1));
    }
    const bool confident = out->ransac_inliers >= options_.min_inliers && out->inlier_ratio >= options_.min_inlier_ratio &&
                           out->inliers >= options_.min_guided_inliers &&
                           out->reprojection_px <= options_.max_reprojection_px &&
                           out->organ_inliers >= options_.min_organ_inliers &&
                           out->pose_sigma_px <= options_.max_pose_sigma_px;
    out->status = confident ? TrackStatus::kTracking : TrackStatus::kLowConfidence;
    return true;
  };

  // The prior path: guided matching around the previous confident pose.
  TrackResult prior_result;
  bool prior_tried = false;
  if (options_.use_prior && impl_->have_prior) {
    prior_tried = true;
    const Eigen::Isometry3d predicted = impl_->have_motion ? impl_->motion * impl_->prior : impl_->prior;
    const auto candidates = Guided(db_, fr, camera_.K, predicted, options_.prior_radius_px, options_.prior_max_hamming);
    if (solve(candidates, &predicted, &prior_result) && prior_result.status == TrackStatus::kTracking) {
      prior_result.from_prior = true;
      impl_->Update(prior_result);
      return prior_result;
    }
  }
  // The global path: every frame feature against the whole database.
  // The strongest keypoints only: the search is the global path's largest cost.
  std::vector<int> order(fr.keypoints.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  const int nq = std::min<int>(options_.global_queries, static_cast<int>(order.size()));
  std::partial_sort(order.begin(), order.begin() + nq, order.end(),
                    [&](int a, int b) { return fr.keypoints[a].response > fr.keypoints[b].response; });
  cv::Mat queries(nq, 32, CV_8U);
  for (int q = 0; q < nq; ++q) fr.descriptors.row(order[q]).copyTo(queries.row(q));
  std::vector<Knn2> knn(nq);
  HammingKnn2(queries.ptr<std::uint8_t>(0), nq, db_.descriptors.ptr<std::uint8_t>(0), db_.size(), knn.data(),
              db_.place.data());
  // Ratio test, then one-to-one: a database feature keeps only its closest frame feature.
  std::unordered_map<int, std::pair<int, int>> best;  // db -> (distance, keypoint)
  for (std::size_t k = 0; k < knn.size(); ++k) {
    const Knn2& m = knn[k];
    if (m.best < 0 || m.best_distance > options_.guided_max_hamming) continue;
    if (m.best_distance > options_.ratio * m.second_distance) continue;
    auto it = best.find(m.best);
    if (it == best.end() || m.best_distance < it->second.first) best[m.best] = {m.best_distance, order[k]};
  }
  std::vector<std::pair<int, int>> candidates;
  candidates.reserve(best.size());
  for (const auto& [t, dk] : best) candidates.emplace_back(dk.second, t);
  std::sort(candidates.begin(), candidates.end());
  TrackResult global;
  const bool solved = solve(candidates, nullptr, &global);
  if (!solved) global.matches = static_cast<int>(candidates.size());
  global.keypoints = r.keypoints;
  // A low-confidence prior pose is kept when the global path found nothing better.
  if (prior_tried && global.status == TrackStatus::kLost && prior_result.status == TrackStatus::kLowConfidence) {
    global = prior_result;
  }
  impl_->Update(global);
  return global;
}

}  // namespace resectar::track
