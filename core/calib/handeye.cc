#include "core/calib/handeye.h"

#include <algorithm>
#include <cmath>
#include <array>
#include <numeric>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/calib/calibrate.h"
#include "core/calib/import.h"

namespace resectar::calib {
namespace {

constexpr double kDeg = 180.0 / M_PI;

double AngleDeg(const Eigen::Matrix3d& R) { return Eigen::AngleAxisd(R).angle() * kDeg; }

// The mean of rigid transforms: the chordal mean of the rotations (quaternions aligned to the
// first), the mean of the translations.
Eigen::Isometry3d Mean(const std::vector<Eigen::Isometry3d>& T) {
  Eigen::Vector4d q_sum = Eigen::Vector4d::Zero();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  const Eigen::Quaterniond q0(T[0].linear());
  for (const auto& x : T) {
    Eigen::Quaterniond q(x.linear());
    if (q.dot(q0) < 0) q.coeffs() = -q.coeffs();
    q_sum += q.coeffs();
    t += x.translation();
  }
  Eigen::Quaterniond q;
  q.coeffs() = q_sum.normalized();
  Eigen::Isometry3d m = Eigen::Isometry3d::Identity();
  m.linear() = q.toRotationMatrix();
  m.translation() = t / static_cast<double>(T.size());
  return m;
}

struct Prepared {
  std::vector<int> index;                 // capture index
  std::vector<Eigen::Isometry3d> H;       // board_reference_from_hand
  std::vector<Eigen::Isometry3d> CL;      // camera_from_board, left
  std::vector<std::optional<Eigen::Isometry3d>> CR;
  std::vector<std::vector<Eigen::Vector3d>> obj_l, obj_r;
  std::vector<std::vector<Eigen::Vector2d>> nrm_l, nrm_r;  // undistorted normalised coordinates
};

// Reprojection error of capture k through X, Y [px], both eyes; returns sum of squares and
// counts through the pointers.
void Reprojection(const Prepared& p, int k, const Eigen::Isometry3d& X, const Eigen::Isometry3d& Y, const io::Calibration& c,
                  double* sum2, int* n) {
  const Eigen::Isometry3d left_from_board = X.inverse() * p.H[k].inverse() * Y;
  auto add = [&](const std::vector<Eigen::Vector3d>& obj, const std::vector<Eigen::Vector2d>& nrm, const Eigen::Isometry3d& cam_from_board,
                 const io::CameraIntrinsics& cam) {
    for (std::size_t i = 0; i < obj.size(); ++i) {
      const Eigen::Vector3d q = cam_from_board * obj[i];
      const Eigen::Vector2d e(cam.fx() * (q.x() / q.z() - nrm[i].x()), cam.fy() * (q.y() / q.z() - nrm[i].y()));
      *sum2 += e.squaredNorm();
      ++*n;
    }
  };
  add(p.obj_l[k], p.nrm_l[k], left_from_board, c.left);
  if (c.is_stereo() && !p.obj_r[k].empty()) {
    Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
    right_from_left.linear() = c.stereo->right_from_left_R;
    right_from_left.translation() = c.stereo->right_from_left_t;
    add(p.obj_r[k], p.nrm_r[k], right_from_left * left_from_board, *c.right);
  }
}

// Y_i = H_i X C_i of every capture (one Y when X is right).
std::vector<Eigen::Isometry3d> BoardReferences(const Prepared& p, const Eigen::Isometry3d& X) {
  std::vector<Eigen::Isometry3d> Ys;
  for (std::size_t k = 0; k < p.H.size(); ++k) Ys.push_back(p.H[k] * X * p.CL[k]);
  return Ys;
}

HandEyeSolution Evaluate(const std::string& method, const Prepared& p, const Eigen::Isometry3d& X, const io::Calibration& c,
                         const std::optional<Eigen::Isometry3d>& Y_given = std::nullopt) {
  HandEyeSolution s;
  s.method = method;
  s.hand_from_camera = X;
  const std::vector<Eigen::Isometry3d> Ys = BoardReferences(p, X);
  const Eigen::Isometry3d Y = Y_given ? *Y_given : Mean(Ys);
  s.board_reference_from_board = Y;
  double r2 = 0.0, t2 = 0.0;
  for (const auto& y : Ys) {
    r2 += std::pow(AngleDeg(Y.linear().transpose() * y.linear()), 2);
    t2 += (y.translation() - Y.translation()).squaredNorm();
  }
  s.rotation_spread_deg = std::sqrt(r2 / Ys.size());
  s.translation_spread_mm = std::sqrt(t2 / Ys.size());
  double sum2 = 0.0;
  int n = 0;
  for (std::size_t k = 0; k < p.H.size(); ++k) Reprojection(p, static_cast<int>(k), X, Y, c, &sum2, &n);
  s.rms_px = n ? std::sqrt(sum2 / n) : 0.0;
  return s;
}

// The reprojection of one board point through X⁻¹ Δ⁻¹ H⁻¹ Y (and the stereo transform), in
// units of the image noise: Δ is capture's correction of the tracker's pose (H · Δ is the true
// one), held near the identity by TrackerPrior.
struct BoardPointCost {
  BoardPointCost(const Eigen::Isometry3d& hand_from_reference, const Eigen::Vector3d& point, const Eigen::Vector2d& nrm, double fx,
                 double fy, const Eigen::Isometry3d& eye_from_left, double sigma_px)
      : hand_from_reference_(hand_from_reference), point_(point), nrm_(nrm), fx_(fx / sigma_px), fy_(fy / sigma_px), eye_from_left_(eye_from_left) {}
  template <typename T>
  bool operator()(const T* x, const T* y, const T* delta, T* residual) const {
    // x, y, delta: angle-axis (3) + translation (3) of X = hand_from_camera, Y and Δ.
    T p[3] = {T(point_.x()), T(point_.y()), T(point_.z())}, q[3];
    ceres::AngleAxisRotatePoint(y, p, q);
    for (int i = 0; i < 3; ++i) q[i] += y[3 + i];
    T h[3];  // reference → the tracker's hand
    for (int r = 0; r < 3; ++r) {
      h[r] = T(hand_from_reference_.translation()[r]);
      for (int c = 0; c < 3; ++c) h[r] += T(hand_from_reference_.linear()(r, c)) * q[c];
    }
    // → the true hand: Δ⁻¹ (v = R_Δᵀ (h − t_Δ))
    T dh[3] = {h[0] - delta[3], h[1] - delta[4], h[2] - delta[5]};
    const T minus_delta[3] = {-delta[0], -delta[1], -delta[2]};
    T hand[3];
    ceres::AngleAxisRotatePoint(minus_delta, dh, hand);
    // → the left camera: X⁻¹
    T d[3] = {hand[0] - x[3], hand[1] - x[4], hand[2] - x[5]};
    const T minus[3] = {-x[0], -x[1], -x[2]};
    T l[3];
    ceres::AngleAxisRotatePoint(minus, d, l);
    T e[3];
    for (int r = 0; r < 3; ++r) {
      e[r] = T(eye_from_left_.translation()[r]);
      for (int c = 0; c < 3; ++c) e[r] += T(eye_from_left_.linear()(r, c)) * l[c];
    }
    residual[0] = T(fx_) * (e[0] / e[2] - T(nrm_.x()));
    residual[1] = T(fy_) * (e[1] / e[2] - T(nrm_.y()));
    return true;
  }
  Eigen::Isometry3d hand_from_reference_;
  Eigen::Vector3d point_;
  Eigen::Vector2d nrm_;
  double fx_, fy_;
  Eigen::Isometry3d eye_from_left_;
};

// The tracker's stated noise as a prior on each capture's correction.
struct TrackerPrior {
  double sigma_rad, sigma_mm;
  template <typename T>
  bool operator()(const T* delta, T* residual) const {
    for (int i = 0; i < 3; ++i) {
      residual[i] = delta[i] / T(sigma_rad);
      residual[3 + i] = delta[3 + i] / T(sigma_mm);
    }
    return true;
  }
};

void ToParams(const Eigen::Isometry3d& T, double* p) {
  Eigen::AngleAxisd aa(T.linear());
  const Eigen::Vector3d v = aa.angle() * aa.axis();
  for (int i = 0; i < 3; ++i) {
    p[i] = v[i];
    p[3 + i] = T.translation()[i];
  }
}

Eigen::Isometry3d FromParams(const double* p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d v(p[0], p[1], p[2]);
  if (v.norm() > 0) T.linear() = Eigen::AngleAxisd(v.norm(), v.normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(p[3], p[4], p[5]);
  return T;
}

// Joint refinement of X and Y on the reprojection error in both eyes, with each capture's
// tracker pose free within the tracker's noise (a bundle adjustment of the hand poses: fitting
// pixels with the tracker's poses taken as exact made X worse than Tsai's, 1.1° against 0.17°
// on rendered views with 0.25 mm / 0.1° tracker noise). Image residuals in units of
// sigma_px, robust (Huber at 3σ).
void Refine(const Prepared& p, const std::vector<int>& use, const io::Calibration& c, const HandEyeNoise& noise, Eigen::Isometry3d* X,
            Eigen::Isometry3d* Y) {
  double x[6], y[6];
  ToParams(*X, x);
  ToParams(*Y, y);
  std::vector<std::array<double, 6>> deltas(p.H.size(), std::array<double, 6>{0, 0, 0, 0, 0, 0});
  ceres::Problem problem;
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  if (c.is_stereo()) {
    right_from_left.linear() = c.stereo->right_from_left_R;
    right_from_left.translation() = c.stereo->right_from_left_t;
  }
  for (int k : use) {
    const Eigen::Isometry3d hand_from_reference = p.H[k].inverse();
    double* delta = deltas[k].data();
    auto add = [&](const std::vector<Eigen::Vector3d>& obj, const std::vector<Eigen::Vector2d>& nrm, const io::CameraIntrinsics& cam,
                   const Eigen::Isometry3d& eye_from_left) {
      for (std::size_t i = 0; i < obj.size(); ++i) {
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<BoardPointCost, 2, 6, 6, 6>(
                                     new BoardPointCost(hand_from_reference, obj[i], nrm[i], cam.fx(), cam.fy(), eye_from_left, noise.image_px)),
                                 new ceres::HuberLoss(3.0), x, y, delta);
      }
    };
    add(p.obj_l[k], p.nrm_l[k], c.left, Eigen::Isometry3d::Identity());
    if (c.is_stereo()) add(p.obj_r[k], p.nrm_r[k], *c.right, right_from_left);
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<TrackerPrior, 6, 6>(
                                 new TrackerPrior{noise.tracker_deg * M_PI / 180.0, noise.tracker_mm}),
                             nullptr, delta);
  }
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::SPARSE_SCHUR;
  o.max_num_iterations = 100;
  o.function_tolerance = 1e-12;
  o.parameter_tolerance = 1e-12;
  o.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  *X = FromParams(x);
  *Y = FromParams(y);
}

}  // namespace

Eigen::Isometry3d ReadPose4x4(const std::filesystem::path& path) {
  // Tracker exports: a 4×4 with few digits.
  TransformChecks checks;
  checks.allow_rotation_then_translation = false;
  checks.orthonormal_tolerance = 1e-3;
  checks.last_row_tolerance = 1e-6;
  return ReadTransformFile(path, checks);
}

bool BoardPose(const Pattern& pattern, const Detection& d, const io::CameraIntrinsics& camera, Eigen::Isometry3d* camera_from_board) {
  if (!d.found || d.size() < 4) return false;
  const std::vector<cv::Point3f> obj = ObjectPoints(pattern, d);
  cv::Mat rvec, tvec;
  if (!cv::solvePnP(obj, d.pixels, CameraMatrix(camera), DistortionRow(camera), rvec, tvec, false, cv::SOLVEPNP_IPPE)) return false;
  cv::solvePnPRefineLM(obj, d.pixels, CameraMatrix(camera), DistortionRow(camera), rvec, tvec);
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d Re;
  cv::cv2eigen(R, Re);
  *camera_from_board = Eigen::Isometry3d::Identity();
  camera_from_board->linear() = Re;
  camera_from_board->translation() = Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
  return camera_from_board->translation().z() > 0;
}

Eigen::Isometry3d HandEyeFromPoses(const std::vector<Eigen::Isometry3d>& H, const std::vector<Eigen::Isometry3d>& C, int method) {
  std::vector<cv::Mat> Rg, tg, Rc, tc;
  // Fresh matrices for each (eigen2cv writes into an existing buffer, which the vector shares).
  auto rot = [](const Eigen::Isometry3d& T) {
    cv::Mat m;
    cv::eigen2cv(Eigen::Matrix3d(T.linear()), m);
    return m;
  };
  auto trans = [](const Eigen::Isometry3d& T) {
    cv::Mat m;
    cv::eigen2cv(Eigen::Vector3d(T.translation()), m);
    return m;
  };
  for (std::size_t i = 0; i < H.size(); ++i) {
    Rg.push_back(rot(H[i]));
    tg.push_back(trans(H[i]));
    Rc.push_back(rot(C[i]));
    tc.push_back(trans(C[i]));
  }
  cv::Mat R, t;
  cv::calibrateHandEye(Rg, tg, Rc, tc, R, t, static_cast<cv::HandEyeCalibrationMethod>(method));
  Eigen::Matrix3d Re;
  cv::cv2eigen(R, Re);
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(Re, Eigen::ComputeFullU | Eigen::ComputeFullV);
  X.linear() = svd.matrixU() * svd.matrixV().transpose();
  X.translation() = Eigen::Vector3d(t.at<double>(0), t.at<double>(1), t.at<double>(2));
  return X;
}

HandEyeResult SolveHandEye(const Pattern& pattern, const std::vector<HandEyeCapture>& captures, const io::Calibration& c,
                           const HandEyeNoise& noise) {
  HandEyeResult result;
  result.stereo = c.is_stereo();
  Prepared p;
  auto normalise = [&](const Detection& d, const io::CameraIntrinsics& cam, std::vector<Eigen::Vector3d>* obj,
                       std::vector<Eigen::Vector2d>* nrm) {
    std::vector<cv::Point2f> u;
    cv::undistortPoints(d.pixels, u, CameraMatrix(cam), DistortionRow(cam), cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 30, 1e-12));
    for (std::size_t i = 0; i < d.size(); ++i) {
      const cv::Point3f o = pattern.ObjectPoint(d.ids[i]);
      obj->push_back(Eigen::Vector3d(o.x, o.y, o.z));
      nrm->push_back(Eigen::Vector2d(u[i].x, u[i].y));
    }
  };
  for (int i = 0; i < static_cast<int>(captures.size()); ++i) {
    const HandEyeCapture& cap = captures[i];
    Eigen::Isometry3d CL;
    if (!BoardPose(pattern, cap.left, c.left, &CL)) continue;
    p.index.push_back(i);
    p.H.push_back(cap.tracker_from_board_marker ? cap.tracker_from_board_marker->inverse() * cap.tracker_from_hand : cap.tracker_from_hand);
    p.CL.push_back(CL);
    p.obj_l.emplace_back();
    p.nrm_l.emplace_back();
    normalise(cap.left, c.left, &p.obj_l.back(), &p.nrm_l.back());
    p.obj_r.emplace_back();
    p.nrm_r.emplace_back();
    Eigen::Isometry3d CR;
    if (c.is_stereo() && BoardPose(pattern, cap.right, *c.right, &CR)) {
      p.CR.push_back(CR);
      normalise(cap.right, *c.right, &p.obj_r.back(), &p.nrm_r.back());
    } else {
      p.CR.push_back(std::nullopt);
    }
  }
  result.used = p.index;
  if (p.H.size() < 3) {
    throw base::InputError("hand-eye: " + std::to_string(p.H.size()) + " capture(s) with a board pose (need 3, with the hand turned between them)");
  }
  double max_turn = 0.0;
  for (std::size_t a = 0; a < p.H.size(); ++a)
    for (std::size_t b = a + 1; b < p.H.size(); ++b) max_turn = std::max(max_turn, AngleDeg(p.H[a].linear().transpose() * p.H[b].linear()));
  if (max_turn < 2.0) {
    throw base::InputError("hand-eye: the laparoscope turned at most " + std::to_string(max_turn) +
                           "° between captures; AX = XB needs rotations about two different axes");
  }
  // OpenCV's methods on the left eye.
  const std::pair<int, const char*> methods[] = {{cv::CALIB_HAND_EYE_TSAI, "tsai"},
                                                 {cv::CALIB_HAND_EYE_PARK, "park"},
                                                 {cv::CALIB_HAND_EYE_HORAUD, "horaud"},
                                                 {cv::CALIB_HAND_EYE_ANDREFF, "andreff"},
                                                 {cv::CALIB_HAND_EYE_DANIILIDIS, "daniilidis"}};
  std::optional<Eigen::Isometry3d> tsai_left;
  for (const auto& [m, name] : methods) {
    const Eigen::Isometry3d X = HandEyeFromPoses(p.H, p.CL, m);
    if (m == cv::CALIB_HAND_EYE_TSAI) tsai_left = X;
    if (!X.matrix().allFinite()) {
      result.notes.push_back(std::string(name) + ": no solution");
      continue;
    }
    result.solutions.push_back(Evaluate(name, p, X, c));
  }
  Eigen::Isometry3d start = result.solutions.empty() ? Eigen::Isometry3d::Identity() : result.solutions.front().hand_from_camera;
  if (c.is_stereo()) {
    // Seed 002 §3.2: both eyes' equations stacked, the right eye's board poses brought into
    // the left camera through left_from_right, solved with Tsai.
    Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
    right_from_left.linear() = c.stereo->right_from_left_R;
    right_from_left.translation() = c.stereo->right_from_left_t;
    std::vector<Eigen::Isometry3d> H2 = p.H, C2 = p.CL, HR, CR;
    for (std::size_t k = 0; k < p.H.size(); ++k) {
      if (!p.CR[k]) continue;
      H2.push_back(p.H[k]);
      C2.push_back(right_from_left.inverse() * *p.CR[k]);
      HR.push_back(p.H[k]);
      CR.push_back(*p.CR[k]);
    }
    const Eigen::Isometry3d X = HandEyeFromPoses(H2, C2, cv::CALIB_HAND_EYE_TSAI);
    if (X.matrix().allFinite()) {
      result.solutions.push_back(Evaluate("tsai-stereo-stacked", p, X, c));
      start = X;
    }
    if (HR.size() >= 3 && tsai_left) {
      // Closure: the right eye alone against the left eye's through the stereo calibration.
      const Eigen::Isometry3d XR = HandEyeFromPoses(HR, CR, cv::CALIB_HAND_EYE_TSAI);
      const Eigen::Isometry3d predicted = *tsai_left * right_from_left.inverse();
      result.closure_rotation_deg = AngleDeg(predicted.linear().transpose() * XR.linear());
      result.closure_translation_mm = (predicted.translation() - XR.translation()).norm();
    }
  }
  // Our addition: X and Y refined jointly on the reprojection error in both eyes.
  Eigen::Isometry3d X = start;
  Eigen::Isometry3d Y = Mean(BoardReferences(p, X));
  std::vector<int> all(p.H.size());
  std::iota(all.begin(), all.end(), 0);
  Refine(p, all, c, noise, &X, &Y);
  // Leave-one-out: refine without capture k, predict it.
  for (int k = 0; k < static_cast<int>(p.H.size()); ++k) {
    std::vector<int> rest;
    for (int j : all)
      if (j != k) rest.push_back(j);
    Eigen::Isometry3d Xk = X, Yk = Y;
    Refine(p, rest, c, noise, &Xk, &Yk);
    double sum2 = 0.0;
    int n = 0;
    Reprojection(p, k, Xk, Yk, c, &sum2, &n);
    result.leave_one_out_px.push_back(n ? std::sqrt(sum2 / n) : 0.0);
  }
  result.solutions.push_back(Evaluate(c.is_stereo() ? "refined-stereo" : "refined", p, X, c, Y));
  return result;
}

}  // namespace resectar::calib
