#include "core/track/tracker.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/options.h"
#include "core/geometry/rasterizer.h"

namespace resectar::track {

bool DatabaseOptions::Check() const {
  RESECTAR_CHECK_OPTION(features_per_keyframe >= 50 && background_radius_px > 0);
  return true;
}

bool TrackerOptions::Check() const {
  RESECTAR_CHECK_OPTION(features >= 50 && ratio > 0 && ratio < 1 && ransac_px > 0 && ransac_iterations >= 10);
  RESECTAR_CHECK_OPTION(min_inliers >= 6 && min_inlier_ratio >= 0 && min_inlier_ratio <= 1);
  RESECTAR_CHECK_OPTION(max_reprojection_px > 0 && min_organ_inliers >= 0 && min_guided_inliers >= 0);
  RESECTAR_CHECK_OPTION(guided_max_hamming > 0 && guided_max_hamming <= 256);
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
cv::Ptr<cv::ORB> MakeOrb(int n) { return cv::ORB::create(n, 1.2f, 8, 19, 0, 2, cv::ORB::HARRIS_SCORE, 19, 8); }

cv::Mat Gray(const cv::Mat& bgr) {
  cv::Mat g;
  if (bgr.channels() == 1) return bgr;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  return g;
}

cv::Mat ToCv(const Eigen::Matrix3d& K) {
  return (cv::Mat_<double>(3, 3) << K(0, 0), K(0, 1), K(0, 2), K(1, 0), K(1, 1), K(1, 2), K(2, 0), K(2, 1), K(2, 2));
}

}  // namespace

FeatureDatabase BuildFeatureDatabase(const std::vector<DatabaseView>& views, const Eigen::Matrix3d& K,
                                     const geometry::TriMesh& organ, const std::vector<Eigen::Vector3d>& background,
                                     const DatabaseOptions& options) {
  base::CheckOptions(options, "feature database");
  FeatureDatabase db;
  const cv::Ptr<cv::ORB> orb = MakeOrb(options.features_per_keyframe);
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
    orb->detectAndCompute(Gray(img), cv::noArray(), kps, desc);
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
  cv::Ptr<cv::ORB> orb;
  cv::Ptr<cv::DescriptorMatcher> matcher;
  cv::Mat K, D;
};

Tracker::Tracker(FeatureDatabase database, const io::CameraIntrinsics& camera, const TrackerOptions& options)
    : db_(std::move(database)), camera_(camera), options_(options), impl_(new Impl) {
  base::CheckOptions(options_, "tracker");
  if (db_.size() == 0) throw base::InputError("the tracker's feature database is empty");
  impl_->orb = MakeOrb(options_.features);
  // Locality-sensitive hashing for binary descriptors: brute force over a 10–20k database
  // costs ~60 ms per frame, this a few ms.
  impl_->matcher = cv::makePtr<cv::FlannBasedMatcher>(cv::makePtr<cv::flann::LshIndexParams>(10, 16, 1),
                                                      cv::makePtr<cv::flann::SearchParams>(64));
  impl_->matcher->add(std::vector<cv::Mat>{db_.descriptors});
  impl_->matcher->train();
  impl_->K = ToCv(camera_.K);
  impl_->D = cv::Mat(static_cast<int>(camera_.distortion.size()), 1, CV_64F);
  for (Eigen::Index i = 0; i < camera_.distortion.size(); ++i) impl_->D.at<double>(static_cast<int>(i)) = camera_.distortion[i];
}

Tracker::~Tracker() { delete impl_; }

TrackResult Tracker::Track(const cv::Mat& bgr) {
  TrackResult r;
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc;
  impl_->orb->detectAndCompute(Gray(bgr), cv::noArray(), kps, desc);
  r.keypoints = static_cast<int>(kps.size());
  if (kps.size() < 6 || desc.empty()) return r;
  std::vector<std::vector<cv::DMatch>> knn;
  impl_->matcher->knnMatch(desc, knn, 2);
  // Ratio test, then one-to-one: a database feature keeps only its closest frame feature.
  std::unordered_map<int, cv::DMatch> best;
  for (const auto& m : knn) {
    if (m.empty()) continue;
    if (m.size() >= 2 && m[0].distance > options_.ratio * m[1].distance) continue;
    auto it = best.find(m[0].trainIdx);
    if (it == best.end() || m[0].distance < it->second.distance) best[m[0].trainIdx] = m[0];
  }
  r.matches = static_cast<int>(best.size());
  if (r.matches < 6) return r;
  std::vector<cv::Point2f> raw;
  std::vector<cv::Point3f> object;
  std::vector<int> train;
  for (const auto& [t, m] : best) {
    raw.push_back(kps[m.queryIdx].pt);
    const Eigen::Vector3d& X = db_.points[t];
    object.emplace_back(static_cast<float>(X.x()), static_cast<float>(X.y()), static_cast<float>(X.z()));
    train.push_back(t);
  }
  std::vector<cv::Point2f> image;
  cv::undistortPoints(raw, image, impl_->K, impl_->D, cv::noArray(), impl_->K);
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  bool found = false;
  try {
    found = cv::solvePnPRansac(object, image, impl_->K, cv::noArray(), rvec, tvec, false, options_.ransac_iterations,
                               static_cast<float>(options_.ransac_px), 0.999, inliers, cv::SOLVEPNP_AP3P);
  } catch (const cv::Exception&) {
    found = false;
  }
  if (!found || inliers.size() < 6) return r;
  // The share of the global matches RANSAC kept: the confidence in the matching itself.
  r.inlier_ratio = static_cast<double>(inliers.size()) / r.matches;
  r.ransac_inliers = static_cast<int>(inliers.size());
  std::vector<cv::Point3f> in_obj;
  std::vector<cv::Point2f> in_img;
  for (int i : inliers) {
    in_obj.push_back(object[i]);
    in_img.push_back(image[i]);
  }
  cv::solvePnPRefineLM(in_obj, in_img, impl_->K, cv::noArray(), rvec, tvec);
  // Guided matching: with the pose, every database point projecting near a frame keypoint
  // with a similar descriptor is a candidate (no ratio test needed), which finds the organ's
  // features the global matching missed; two rounds of matching and refinement.
  std::vector<cv::Point2f> undistorted_all;
  {
    std::vector<cv::Point2f> all_raw;
    for (const auto& kp : kps) all_raw.push_back(kp.pt);
    cv::undistortPoints(all_raw, undistorted_all, impl_->K, impl_->D, cv::noArray(), impl_->K);
  }
  const int cell = 8;
  const int gw = bgr.cols / cell + 1, gh = bgr.rows / cell + 1;
  std::vector<std::vector<int>> grid(static_cast<std::size_t>(gw) * gh);
  for (std::size_t k = 0; k < undistorted_all.size(); ++k) {
    const int gx = static_cast<int>(undistorted_all[k].x) / cell, gy = static_cast<int>(undistorted_all[k].y) / cell;
    if (gx >= 0 && gy >= 0 && gx < gw && gy < gh) grid[gy * gw + gx].push_back(static_cast<int>(k));
  }
  std::vector<int> guided_train;
  for (int round = 0; round < 2; ++round) {
    cv::Mat R;
    cv::Rodrigues(rvec, R);
    Eigen::Matrix3d Re;
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c) Re(a, c) = R.at<double>(a, c);
    const Eigen::Vector3d te(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
    std::unordered_map<int, std::pair<int, int>> by_keypoint;  // keypoint -> (distance, db index)
    const double radius = round == 0 ? 6.0 : 3.0;
    for (int t = 0; t < db_.size(); ++t) {
      const Eigen::Vector3d p = Re * db_.points[t] + te;
      if (p.z() <= 1e-6) continue;
      const double u = camera_.K(0, 0) * p.x() / p.z() + camera_.K(0, 2), v = camera_.K(1, 1) * p.y() / p.z() + camera_.K(1, 2);
      const int gx0 = static_cast<int>((u - radius) / cell), gx1 = static_cast<int>((u + radius) / cell);
      const int gy0 = static_cast<int>((v - radius) / cell), gy1 = static_cast<int>((v + radius) / cell);
      if (gx1 < 0 || gy1 < 0 || gx0 >= gw || gy0 >= gh) continue;
      for (int gy = std::max(0, gy0); gy <= std::min(gh - 1, gy1); ++gy)
        for (int gx = std::max(0, gx0); gx <= std::min(gw - 1, gx1); ++gx)
          for (int k : grid[gy * gw + gx]) {
            if (std::hypot(undistorted_all[k].x - u, undistorted_all[k].y - v) > radius) continue;
            const int d = static_cast<int>(cv::norm(desc.row(k), db_.descriptors.row(t), cv::NORM_HAMMING));
            if (d > options_.guided_max_hamming) continue;
            auto it = by_keypoint.find(k);
            if (it == by_keypoint.end() || d < it->second.first) by_keypoint[k] = {d, t};
          }
    }
    // One-to-one on the database side too.
    std::unordered_map<int, std::pair<int, int>> by_db;  // db -> (distance, keypoint)
    for (const auto& [k, dt] : by_keypoint) {
      auto it = by_db.find(dt.second);
      if (it == by_db.end() || dt.first < it->second.first) by_db[dt.second] = {dt.first, k};
    }
    if (by_db.size() < inliers.size()) break;  // no better than the global matches
    in_obj.clear();
    in_img.clear();
    guided_train.clear();
    for (const auto& [t, dk] : by_db) {
      const Eigen::Vector3d& X = db_.points[t];
      in_obj.emplace_back(static_cast<float>(X.x()), static_cast<float>(X.y()), static_cast<float>(X.z()));
      in_img.push_back(undistorted_all[dk.second]);
      guided_train.push_back(t);
    }
    cv::solvePnPRefineLM(in_obj, in_img, impl_->K, cv::noArray(), rvec, tvec);
  }
  if (!guided_train.empty()) {
    // Keep the guided matches within the RANSAC threshold of the refined pose.
    std::vector<cv::Point2f> proj;
    cv::projectPoints(in_obj, rvec, tvec, impl_->K, cv::noArray(), proj);
    std::vector<cv::Point3f> o2;
    std::vector<cv::Point2f> i2;
    std::vector<int> t2;
    for (std::size_t i = 0; i < proj.size(); ++i) {
      if (cv::norm(proj[i] - in_img[i]) > options_.ransac_px) continue;
      o2.push_back(in_obj[i]);
      i2.push_back(in_img[i]);
      t2.push_back(guided_train[i]);
    }
    if (o2.size() >= inliers.size()) {
      in_obj = o2;
      in_img = i2;
      cv::solvePnPRefineLM(in_obj, in_img, impl_->K, cv::noArray(), rvec, tvec);
      train = t2;
      inliers.resize(t2.size());
      for (std::size_t i = 0; i < t2.size(); ++i) inliers[i] = static_cast<int>(i);
    }
  }
  for (int i : inliers) r.organ_inliers += db_.on_organ[train[i]];
  std::vector<cv::Point2f> proj;
  cv::projectPoints(in_obj, rvec, tvec, impl_->K, cv::noArray(), proj);
  double sum = 0.0;
  for (std::size_t i = 0; i < proj.size(); ++i) sum += std::pow(cv::norm(proj[i] - in_img[i]), 2);
  r.inliers = static_cast<int>(in_obj.size());
  r.reprojection_px = std::sqrt(sum / proj.size());
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  for (int a = 0; a < 3; ++a) {
    for (int c = 0; c < 3; ++c) r.camera_from_reference.linear()(a, c) = R.at<double>(a, c);
    r.camera_from_reference.translation()[a] = tvec.at<double>(a);
  }
  const bool organ_ok = r.organ_inliers >= options_.min_organ_inliers;
  const bool confident = r.ransac_inliers >= options_.min_inliers && r.inlier_ratio >= options_.min_inlier_ratio &&
                         r.inliers >= options_.min_guided_inliers &&
                         r.reprojection_px <= options_.max_reprojection_px && organ_ok;
  r.status = confident ? TrackStatus::kTracking : TrackStatus::kLowConfidence;
  return r;
}

}  // namespace resectar::track
