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
  RESECTAR_CHECK_OPTION(max_reprojection_px > 0 && min_organ_inliers >= 0);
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
    geometry::PinholeCamera cam;
    cam.width = img.cols;
    cam.height = img.rows;
    cam.fx = K(0, 0);
    cam.fy = K(1, 1);
    cam.cx = K(0, 2);
    cam.cy = K(1, 2);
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
  std::vector<cv::Point3f> in_obj;
  std::vector<cv::Point2f> in_img;
  for (int i : inliers) {
    in_obj.push_back(object[i]);
    in_img.push_back(image[i]);
    r.organ_inliers += db_.on_organ[train[i]];
  }
  cv::solvePnPRefineLM(in_obj, in_img, impl_->K, cv::noArray(), rvec, tvec);
  std::vector<cv::Point2f> proj;
  cv::projectPoints(in_obj, rvec, tvec, impl_->K, cv::noArray(), proj);
  double sum = 0.0;
  for (std::size_t i = 0; i < proj.size(); ++i) sum += std::pow(cv::norm(proj[i] - in_img[i]), 2);
  r.inliers = static_cast<int>(inliers.size());
  r.inlier_ratio = static_cast<double>(r.inliers) / r.matches;
  r.reprojection_px = std::sqrt(sum / proj.size());
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  for (int a = 0; a < 3; ++a) {
    for (int c = 0; c < 3; ++c) r.camera_from_reference.linear()(a, c) = R.at<double>(a, c);
    r.camera_from_reference.translation()[a] = tvec.at<double>(a);
  }
  const bool organ_ok = r.organ_inliers >= options_.min_organ_inliers;
  const bool confident = r.inliers >= options_.min_inliers && r.inlier_ratio >= options_.min_inlier_ratio &&
                         r.reprojection_px <= options_.max_reprojection_px && organ_ok;
  r.status = confident ? TrackStatus::kTracking : TrackStatus::kLowConfidence;
  return r;
}

}  // namespace resectar::track
