// Stereo region tracking and the point of interest in 3D (seed 001 §2.3.4); see stereo_roi.h.
#include "core/track/stereo_roi.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <future>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/recon/stereo_depth.h"

namespace resectar::track {

namespace {

using Clock = std::chrono::steady_clock;

Eigen::Vector2d Pt(const Eigen::MatrixX2d& h, const ThinPlateSpline& s, const Eigen::Vector2d& x) { return s.Warp(x, h); }

}  // namespace

bool StereoRoiOptions::Check(std::string* why) const {
  if (!eye.Check(why)) return false;
  auto fail = [&](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (!(alarm_non_affine > 0.0)) return fail("the deformation alarm threshold must be > 0");
  if (!(max_epipolar_px > 0.0)) return fail("the triangulation's reprojection limit must be > 0 px");
  if (!(max_patch_strain > 0.0)) return fail("the patch strain limit must be > 0");
  if (!(z_min_mm > 0.0 && z_max_mm > z_min_mm)) return fail("the depth range must satisfy 0 < min < max");
  return true;
}

struct StereoRoiTracker::Impl {
  io::Calibration calibration;
  StereoRoiOptions options;
  Eigen::Vector2d poi;
  cv::Mat K[2], D[2], R, T;
  std::unique_ptr<RoiTracker> eye[2];
  StereoRoiFrame reference;
  std::vector<Eigen::Vector3d> reference_patch;  // the control points in 3D at the reference

  // The control points of both eyes triangulated; false when a pair's rays miss.
  bool Patch(const StereoRoiFrame& f, std::vector<Eigen::Vector3d>* out) const {
    out->clear();
    for (int i = 0; i < f.left.h.rows(); ++i) {
      double gap = 0;
      const Eigen::Vector3d X = Triangulate(f.left.h.row(i).transpose(), f.right.h.row(i).transpose(), &gap);
      if (!(gap <= options.max_epipolar_px)) return false;
      out->push_back(X);
    }
    return true;
  }

  double Strain(const std::vector<Eigen::Vector3d>& p) const {
    double s = 0;
    int n = 0;
    for (size_t i = 0; i < p.size(); ++i)
      for (size_t j = i + 1; j < p.size(); ++j) {
        const double d0 = (reference_patch[i] - reference_patch[j]).norm();
        if (d0 <= 0) continue;
        const double e = (p[i] - p[j]).norm() / d0 - 1.0;
        s += e * e, ++n;
      }
    return n ? std::sqrt(s / n) : 0.0;
  }

  // Raw pixel → normalised image coordinates of one eye.
  Eigen::Vector2d Normalise(const Eigen::Vector2d& px, int e) const {
    std::vector<cv::Point2d> in{{px.x(), px.y()}}, out;
    cv::undistortPoints(in, out, K[e], D[e]);
    return Eigen::Vector2d(out[0].x, out[0].y);
  }

  Eigen::Vector2d Project(const Eigen::Vector3d& X, int e) const {
    std::vector<cv::Point3d> in{{X.x(), X.y(), X.z()}};
    std::vector<cv::Point2d> out;
    cv::Mat rvec = cv::Mat::zeros(3, 1, CV_64F), tvec = cv::Mat::zeros(3, 1, CV_64F);
    if (e == 1) {
      cv::Rodrigues(R, rvec);
      tvec = T.clone();
    }
    cv::projectPoints(in, rvec, tvec, K[e], D[e], out);
    return Eigen::Vector2d(out[0].x, out[0].y);
  }

  Eigen::Vector3d Triangulate(const Eigen::Vector2d& l, const Eigen::Vector2d& r, double* gap) const {
    const Eigen::Vector2d a = Normalise(l, 0), b = Normalise(r, 1);
    const io::StereoExtrinsics& s = *calibration.stereo;
    Eigen::Matrix<double, 3, 4> P0 = Eigen::Matrix<double, 3, 4>::Zero(), P1;
    P0.leftCols<3>().setIdentity();
    P1.leftCols<3>() = s.right_from_left_R;
    P1.col(3) = s.right_from_left_t;
    Eigen::Matrix4d A;
    A.row(0) = a.x() * P0.row(2) - P0.row(0);
    A.row(1) = a.y() * P0.row(2) - P0.row(1);
    A.row(2) = b.x() * P1.row(2) - P1.row(0);
    A.row(3) = b.y() * P1.row(2) - P1.row(1);
    const Eigen::Vector4d X = Eigen::JacobiSVD<Eigen::Matrix4d>(A, Eigen::ComputeFullV).matrixV().col(3);
    const Eigen::Vector3d p = X.head<3>() / X(3);
    if (gap) {
      if (!p.allFinite() || p.z() <= 0.0) {
        *gap = std::numeric_limits<double>::infinity();
      } else {
        *gap = std::sqrt(0.5 * ((Project(p, 0) - l).squaredNorm() + (Project(p, 1) - r).squaredNorm()));
      }
    }
    return p;
  }

  void Finish(StereoRoiFrame* f) const {
    const ThinPlateSpline& s = eye[0]->spline();
    f->poi_left_px = Pt(f->left.h, s, poi);
    f->poi_right_px = Pt(f->right.h, s, poi);
    const double side = options.eye.size;
    f->non_affine = std::max(f->left.non_affine_px, f->right.non_affine_px) / side;
    f->poi_valid = false;
    if (f->left.status != RoiStatus::kLost && f->right.status != RoiStatus::kLost) {
      f->poi_mm = Triangulate(f->poi_left_px, f->poi_right_px, &f->ray_gap_px);
      f->poi_valid = f->ray_gap_px <= options.max_epipolar_px && f->poi_mm.z() > 0.0;
      std::vector<Eigen::Vector3d> patch;
      if (!reference_patch.empty()) {
        if (Patch(*f, &patch)) {
          f->patch_strain = Strain(patch);
          if (f->patch_strain > options.max_patch_strain) f->poi_valid = false;
        } else {
          f->poi_valid = false;
        }
      }
      f->deformation_alarm = f->poi_valid && f->non_affine > options.alarm_non_affine;
    }
    if (!f->poi_valid) f->poi_mm.setConstant(std::numeric_limits<double>::quiet_NaN());
  }
};

StereoRoiTracker::StereoRoiTracker(const io::Calibration& calibration, const cv::Mat& left, const cv::Mat& right,
                                   const Eigen::Vector2d& poi, const StereoRoiOptions& options)
    : impl_(std::make_unique<Impl>()) {
  std::string why;
  if (!options.Check(&why)) throw base::InputError("roi-track: " + why);
  if (!calibration.is_stereo()) throw base::InputError("roi-track needs a stereo calibration (this one has one eye)");
  if (left.empty() || right.empty() || left.size() != right.size())
    throw base::InputError("roi-track: the two eyes' images are missing or differ in size");
  Impl& m = *impl_;
  m.calibration = calibration;
  m.options = options;
  m.poi = poi;
  m.K[0] = io::CameraMatrix(calibration.left);
  m.D[0] = io::DistortionRow(calibration.left);
  m.K[1] = io::CameraMatrix(*calibration.right);
  m.D[1] = io::DistortionRow(*calibration.right);
  cv::Mat R(3, 3, CV_64F), T(3, 1, CV_64F);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) R.at<double>(i, j) = calibration.stereo->right_from_left_R(i, j);
    T.at<double>(i) = calibration.stereo->right_from_left_t(i);
  }
  m.R = R, m.T = T;
  // Scale the cameras to the images when they are a common scale of the calibration's.
  const double sx = static_cast<double>(left.cols) / calibration.left.width;
  const double sy = static_cast<double>(left.rows) / calibration.left.height;
  if (std::abs(sx - sy) > 1e-3)
    throw base::InputError("roi-track: the " + std::to_string(left.cols) + "×" + std::to_string(left.rows) +
                           " images are not a scale of the calibration's " + std::to_string(calibration.left.width) +
                           "×" + std::to_string(calibration.left.height));
  for (int e = 0; e < 2; ++e) {
    m.K[e].row(0) *= sx;
    m.K[e].row(1) *= sy;
    m.K[e].at<double>(2, 2) = 1.0;
  }
  try {
    m.eye[0] = std::make_unique<RoiTracker>(left, poi, options.eye);
  } catch (const std::invalid_argument& e) {
    throw base::InputError(std::string("roi-track: ") + e.what());
  }

  // The region's depth → the right-eye control points.
  recon::StereoDepthOptions so;
  so.z_min_mm = options.z_min_mm;
  so.z_max_mm = options.z_max_mm;
  const recon::StereoRectifier rig(calibration, left.size(), std::min(left.rows, 288));
  const double half = options.eye.size / 2.0;
  cv::Mat mask = cv::Mat::zeros(left.size(), CV_8U);
  cv::rectangle(mask, cv::Point(static_cast<int>(poi.x() - half), static_cast<int>(poi.y() - half)),
                cv::Point(static_cast<int>(poi.x() + half), static_cast<int>(poi.y() + half)), cv::Scalar(255), cv::FILLED);
  const recon::StereoDepthResult depth = recon::ComputeStereoDepth(left, right, rig, mask, so);
  std::vector<float> all;
  for (int y = 0; y < depth.depth.rows; ++y)
    for (int x = 0; x < depth.depth.cols; ++x)
      if (mask.at<unsigned char>(y, x) && depth.depth.at<float>(y, x) > 0) all.push_back(depth.depth.at<float>(y, x));
  if (all.size() < 0.2 * options.eye.size * options.eye.size) {
    std::ostringstream s;
    s << "roi-track: the region around (" << poi.x() << ", " << poi.y() << ") has a stereo depth at only "
      << (100.0 * all.size() / (options.eye.size * options.eye.size)) << " % of its pixels (too little texture, or "
      << "outside the depth range " << options.z_min_mm << "–" << options.z_max_mm << " mm)";
    throw base::InputError(s.str());
  }
  std::nth_element(all.begin(), all.begin() + all.size() / 2, all.end());
  const double z_region = all[all.size() / 2];
  const Eigen::MatrixX2d& hl = m.eye[0]->h_ref();
  Eigen::MatrixX2d h0(hl.rows(), 2);
  for (int i = 0; i < hl.rows(); ++i) {
    std::vector<float> local;
    const int cx = static_cast<int>(std::lround(hl(i, 0))), cy = static_cast<int>(std::lround(hl(i, 1)));
    for (int y = std::max(0, cy - 5); y <= std::min(depth.depth.rows - 1, cy + 5); ++y)
      for (int x = std::max(0, cx - 5); x <= std::min(depth.depth.cols - 1, cx + 5); ++x)
        if (depth.depth.at<float>(y, x) > 0) local.push_back(depth.depth.at<float>(y, x));
    double z = z_region;
    if (local.size() >= 10) {
      std::nth_element(local.begin(), local.begin() + local.size() / 2, local.end());
      z = local[local.size() / 2];
    }
    const Eigen::Vector2d n = m.Normalise(hl.row(i).transpose(), 0);
    h0.row(i) = m.Project(Eigen::Vector3d(n.x() * z, n.y() * z, z), 1).transpose();
  }
  RoiFrame rf = m.eye[0]->Align(right, h0);
  if (rf.status == RoiStatus::kLost) {
    std::ostringstream s;
    s << "roi-track: the region was not found in the right image (normalised residual " << rf.residual
      << ", " << (100.0 * rf.valid) << " % seen): a region near the image edge, or a calibration that does not fit";
    throw base::InputError(s.str());
  }
  try {
    m.eye[1] = std::make_unique<RoiTracker>(right, poi, options.eye, &rf.h);
  } catch (const std::invalid_argument& e) {
    throw base::InputError(std::string("roi-track (right eye): ") + e.what());
  }
  m.reference.left.status = RoiStatus::kTracked;
  m.reference.left.h = hl;
  m.reference.left.converged = true;
  m.reference.right = rf;
  m.Finish(&m.reference);
  if (m.reference.poi_valid && !m.Patch(m.reference, &m.reference_patch)) {
    std::ostringstream limit;
    limit << options.max_epipolar_px;
    throw base::InputError("roi-track: the region's control points do not triangulate (a pair's rays miss by more than " +
                           limit.str() + " px): the region straddles an occluding edge, or its right-eye match failed; choose a point "
                           "inside the tissue");
  }
  if (!m.reference.poi_valid) {
    std::ostringstream s;
    s << "roi-track: the point of interest's rays do not meet (reprojection " << m.reference.ray_gap_px
      << " px): is the calibration that of these images?";
    throw base::InputError(s.str());
  }
}

StereoRoiTracker::~StereoRoiTracker() = default;
StereoRoiTracker::StereoRoiTracker(StereoRoiTracker&&) noexcept = default;
StereoRoiTracker& StereoRoiTracker::operator=(StereoRoiTracker&&) noexcept = default;

StereoRoiFrame StereoRoiTracker::Track(const cv::Mat& left, const cv::Mat& right) {
  Impl& m = *impl_;
  const auto t0 = Clock::now();
  StereoRoiFrame f;
  // The eyes are independent until the triangulation (§2.3.4: "processed separately but in
  // parallel"): the right one on a second thread.
  auto other = std::async(std::launch::async, [&] { return m.eye[1]->Track(right); });
  f.left = m.eye[0]->Track(left);
  f.right = other.get();
  m.Finish(&f);
  f.ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  return f;
}

const StereoRoiFrame& StereoRoiTracker::reference() const { return impl_->reference; }
const RoiTracker& StereoRoiTracker::left_tracker() const { return *impl_->eye[0]; }
const RoiTracker& StereoRoiTracker::right_tracker() const { return *impl_->eye[1]; }

Eigen::Vector3d StereoRoiTracker::Triangulate(const Eigen::Vector2d& l, const Eigen::Vector2d& r, double* gap) const {
  return impl_->Triangulate(l, r, gap);
}

}  // namespace resectar::track
