#include "core/recon/keyframe_ba.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <set>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/hal/hal.hpp>
#include <opencv2/features2d.hpp>

#include "core/base/log.h"
#include "core/base/thread_pool.h"
#include "core/io/calibration.h"

namespace resectar::recon {
namespace {

// A keyframe's 3D feature (its own camera) seen at a pixel of another keyframe. Poses are
// camera_from_world as angle-axis + translation.
struct ReprojectionCost {
  ReprojectionCost(const cv::Point3f& X, const cv::Point2f& u, double fx, double fy, double cx, double cy)
      : X_{X.x, X.y, X.z}, u_{u.x, u.y}, fx_(fx), fy_(fy), cx_(cx), cy_(cy) {}
  template <typename T>
  bool operator()(const T* source, const T* target, T* r) const {
    const T p[3] = {T(X_[0]) - source[3], T(X_[1]) - source[4], T(X_[2]) - source[5]};
    const T minus[3] = {-source[0], -source[1], -source[2]};
    T w[3], q[3];
    ceres::AngleAxisRotatePoint(minus, p, w);
    ceres::AngleAxisRotatePoint(target, w, q);
    q[0] += target[3];
    q[1] += target[4];
    q[2] += target[5];
    if (q[2] <= T(1e-6)) return false;
    r[0] = T(fx_) * q[0] / q[2] + T(cx_) - T(u_[0]);
    r[1] = T(fy_) * q[1] / q[2] + T(cy_) - T(u_[1]);
    return true;
  }
  double X_[3], u_[2], fx_, fy_, cx_, cy_;
};

// The chain's relative pose between consecutive keyframes, as the displacement [mm] of three
// points at the keyframe's median depth (so that rotation and translation weigh in one unit),
// over `sigma_mm`: it keeps keyframes that matched no other connected, and weighs little where
// features do.
struct ChainCost {
  ChainCost(const Eigen::Isometry3d& target_from_source, double depth, double sigma_mm) : inv_sigma_(1.0 / sigma_mm) {
    const Eigen::Vector3d P[3] = {{0, 0, depth}, {0.5 * depth, 0, depth}, {0, 0.5 * depth, depth}};
    for (int k = 0; k < 3; ++k) {
      for (int c = 0; c < 3; ++c) p_[k][c] = P[k][c];
      const Eigen::Vector3d m = target_from_source * P[k];
      for (int c = 0; c < 3; ++c) m_[k][c] = m[c];
    }
  }
  template <typename T>
  bool operator()(const T* source, const T* target, T* r) const {
    const T minus[3] = {-source[0], -source[1], -source[2]};
    for (int k = 0; k < 3; ++k) {
      const T p[3] = {T(p_[k][0]) - source[3], T(p_[k][1]) - source[4], T(p_[k][2]) - source[5]};
      T w[3], q[3];
      ceres::AngleAxisRotatePoint(minus, p, w);
      ceres::AngleAxisRotatePoint(target, w, q);
      for (int c = 0; c < 3; ++c) r[3 * k + c] = (q[c] + target[3 + c] - T(m_[k][c])) * T(inv_sigma_);
    }
    return true;
  }
  double p_[3][3], m_[3][3], inv_sigma_;
};

void ToParams(const Eigen::Isometry3d& T, double* x) {
  const Eigen::AngleAxisd aa(Eigen::Matrix3d(T.linear()));
  const Eigen::Vector3d v = aa.angle() * aa.axis();
  for (int k = 0; k < 3; ++k) x[k] = v[k], x[3 + k] = T.translation()[k];
}

Eigen::Isometry3d FromParams(const double* x) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d v(x[0], x[1], x[2]);
  const double angle = v.norm();
  T.linear() = angle > 0 ? Eigen::AngleAxisd(angle, v / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
  T.translation() = Eigen::Vector3d(x[3], x[4], x[5]);
  return T;
}

double AngleDeg(const Eigen::Matrix3d& R) { return Eigen::AngleAxisd(R).angle() * 180.0 / M_PI; }

struct Observation {
  int source, target;  // keyframes
  cv::Point3f X;       // in the source keyframe
  cv::Point2f u;       // in the target keyframe
};

}  // namespace

bool KeyframeBaOptions::Check() const {
  return min_overlap >= 0 && min_overlap <= 1 && min_inliers >= 6 && ransac_px > 0 && guided_px >= 0 && check_translation > 0 &&
         check_rotation_deg > 0 && huber_px > 0 && max_iterations > 0 && max_pairs_per_keyframe > 0 && max_matches_per_pair >= 6 &&
         chain_sigma_mm > 0 && relocate_margin_px >= 0;
}

KeyframeBaResult AdjustKeyframes(const std::vector<BaKeyframe>& kfs, double fx, double fy, double cx, double cy,
                                 cv::Size size, const KeyframeBaOptions& o) {
  KeyframeBaResult result;
  for (const auto& k : kfs) result.camera_from_world.push_back(k.camera_from_world);
  const int n = static_cast<int>(kfs.size());
  if (n < 2) {
    result.message = "fewer than two keyframes";
    return result;
  }
  const cv::Mat K = (cv::Mat_<double>(3, 3) << fx, 0, cx, 0, fy, cy, 0, 0, 1);
  auto project = [&](const Eigen::Isometry3d& T, const cv::Point3f& X, cv::Point2f* u) {
    const Eigen::Vector3d q = T * Eigen::Vector3d(X.x, X.y, X.z);
    if (q.z() <= 1e-6) return false;
    *u = cv::Point2f(static_cast<float>(fx * q.x() / q.z() + cx), static_cast<float>(fy * q.y() / q.z() + cy));
    return true;
  };
  const auto t0 = std::chrono::steady_clock::now();
  // Each keyframe's features on a grid of guided_px cells (guided matching).
  const double cell = std::max(1.0, o.guided_px);
  const int grid_w = static_cast<int>(std::ceil(size.width / cell)) + 1, grid_h = static_cast<int>(std::ceil(size.height / cell)) + 1;
  std::vector<std::vector<std::vector<int>>> grids(n, std::vector<std::vector<int>>(grid_w * grid_h));
  for (int k = 0; k < n; ++k)
    for (int b = 0; b < static_cast<int>(kfs[k].pixels.size()); ++b) {
      const int x = std::clamp(static_cast<int>(kfs[k].pixels[b].x / cell), 0, grid_w - 1);
      const int y = std::clamp(static_cast<int>(kfs[k].pixels[b].y / cell), 0, grid_h - 1);
      grids[k][y * grid_w + x].push_back(b);
    }
  // Candidate pairs: the share of the source's features the chain puts in the target's view.
  std::vector<std::pair<int, int>> tasks;  // (i, j), i < j
  for (int j = 1; j < n; ++j) {
    std::vector<std::pair<double, int>> candidates;  // (priority, i): neighbours first, then overlap
    for (int i = 0; i < j; ++i) {
      if (kfs[i].points.size() < static_cast<std::size_t>(o.min_inliers) || kfs[j].points.size() < static_cast<std::size_t>(o.min_inliers)) continue;
      const Eigen::Isometry3d j_from_i = kfs[j].camera_from_world * kfs[i].camera_from_world.inverse();
      int inside = 0;
      for (const auto& X : kfs[i].points) {
        cv::Point2f u;
        inside += project(j_from_i, X, &u) && u.x >= 0 && u.y >= 0 && u.x < size.width && u.y < size.height;
      }
      const double overlap = static_cast<double>(inside) / kfs[i].points.size();
      if (overlap < o.min_overlap) continue;
      candidates.emplace_back(j - i <= 2 ? 2.0 + (j - i == 1) : overlap, i);
    }
    std::sort(candidates.begin(), candidates.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
    if (candidates.size() > static_cast<std::size_t>(o.max_pairs_per_keyframe)) candidates.resize(o.max_pairs_per_keyframe);
    for (const auto& c : candidates) tasks.emplace_back(c.second, j);
  }
  // Each pair matched and verified on its own (in parallel); the observations of the verified
  // ones, in task order.
  std::vector<std::vector<Observation>> pair_obs(tasks.size());
  std::vector<char> verified(tasks.size(), 0);
  base::SharedThreadPool().ParallelFor(0, static_cast<std::ptrdiff_t>(tasks.size()), [&](std::ptrdiff_t t) {
    const auto [i, j] = tasks[t];
    cv::BFMatcher matcher(cv::NORM_HAMMING);
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(kfs[j].descriptors, kfs[i].descriptors, knn, 2);
    std::vector<cv::Point3f> obj;
    std::vector<cv::Point2f> img;
    std::vector<std::pair<int, int>> pair;  // (feature in i, feature in j)
    std::set<std::pair<int, int>> seen;
    auto add = [&](int a, int b) {
      if (!seen.insert({a, b}).second) return;
      obj.push_back(kfs[i].points[a]);
      img.push_back(kfs[j].pixels[b]);
      pair.emplace_back(a, b);
    };
    for (const auto& m : knn) {
      if (m.size() < 2 || m[0].distance > 0.8f * m[1].distance || m[0].distance > 64) continue;
      add(m[0].trainIdx, m[0].queryIdx);
    }
    const Eigen::Isometry3d chain = kfs[j].camera_from_world * kfs[i].camera_from_world.inverse();
    if (o.guided_px > 0) {  // and near where the chain puts them: fewer look-alikes compete
      for (int a = 0; a < static_cast<int>(kfs[i].points.size()); ++a) {
        cv::Point2f u;
        if (!project(chain, kfs[i].points[a], &u) || !(std::abs(u.x) < 1e6f && std::abs(u.y) < 1e6f)) continue;
        const int gx = static_cast<int>(std::floor(u.x / cell)), gy = static_cast<int>(std::floor(u.y / cell));
        int best = -1, d1 = 257, d2 = 257;
        for (int y = gy - 1; y <= gy + 1; ++y)
          for (int x = gx - 1; x <= gx + 1; ++x) {
            if (x < 0 || y < 0 || x >= grid_w || y >= grid_h) continue;
            for (int b : grids[j][y * grid_w + x]) {
              const cv::Point2f dp = kfs[j].pixels[b] - u;
              if (dp.dot(dp) > o.guided_px * o.guided_px) continue;
              const int dist = cv::hal::normHamming(kfs[i].descriptors.ptr(a), kfs[j].descriptors.ptr(b), kfs[i].descriptors.cols);
              if (dist < d1) {
                d2 = d1, d1 = dist, best = b;
              } else if (dist < d2) {
                d2 = dist;
              }
            }
          }
        if (best >= 0 && d1 <= 64 && d1 < 0.9 * d2) add(a, best);
      }
    }
    if (static_cast<int>(obj.size()) < o.min_inliers) return;
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    try {
      if (!cv::solvePnPRansac(obj, img, K, cv::noArray(), rvec, tvec, false, 200, static_cast<float>(o.ransac_px), 0.999, inliers,
                              cv::SOLVEPNP_AP3P)) {
        return;
      }
    } catch (const cv::Exception&) {
      return;
    }
    const Eigen::Isometry3d d = io::PoseFromRodrigues(rvec, tvec) * chain.inverse();
    const bool ok = static_cast<int>(inliers.size()) >= o.min_inliers &&
                    d.translation().norm() <= o.check_translation * kfs[j].median_depth && AngleDeg(d.linear()) <= o.check_rotation_deg;
    base::LogDebug() << "keyframe adjustment: pair " << i << "-" << j << (ok ? "" : " refused") << ", " << inliers.size() << " of "
                     << obj.size() << " matches agree, the chain off by " << d.translation().norm() << " mm, "
                     << AngleDeg(d.linear()) << " deg";
    if (!ok) return;
    verified[t] = 1;
    const std::size_t keep = std::min(inliers.size(), static_cast<std::size_t>(o.max_matches_per_pair));
    for (std::size_t s = 0; s < keep; ++s) {
      const auto [a, b] = pair[inliers[s * inliers.size() / keep]];
      pair_obs[t].push_back({i, j, kfs[i].points[a], kfs[j].pixels[b]});
      pair_obs[t].push_back({j, i, kfs[j].points[b], kfs[i].pixels[a]});
    }
  });
  std::vector<Observation> obs;
  for (std::size_t t = 0; t < tasks.size(); ++t) {
    if (!verified[t]) continue;
    ++result.pairs;
    result.loop_pairs += tasks[t].second - tasks[t].first > 2;
    obs.insert(obs.end(), pair_obs[t].begin(), pair_obs[t].end());
  }
  result.seconds_matching = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  result.observations = static_cast<int>(obs.size());
  if (result.pairs == 0) {
    result.message = "no keyframe pair verified";
    return result;
  }
  std::vector<double> x(6 * n);
  for (int k = 0; k < n; ++k) ToParams(kfs[k].camera_from_world, &x[6 * k]);
  ceres::Problem problem;
  for (const auto& ob : obs) {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<ReprojectionCost, 2, 6, 6>(
                                 new ReprojectionCost(ob.X, ob.u, fx, fy, cx, cy)),
                             new ceres::HuberLoss(o.huber_px), &x[6 * ob.source], &x[6 * ob.target]);
  }
  for (int k = 1; k < n; ++k) {
    const Eigen::Isometry3d rel = kfs[k].camera_from_world * kfs[k - 1].camera_from_world.inverse();
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<ChainCost, 9, 6, 6>(
                                 new ChainCost(rel, std::max(1.0, kfs[k - 1].median_depth), o.chain_sigma_mm)),
                             nullptr, &x[6 * (k - 1)], &x[6 * k]);
  }
  problem.SetParameterBlockConstant(&x[0]);
  auto rms = [&](const std::vector<double>& p) {
    double sum = 0;
    int m = 0;
    for (const auto& ob : obs) {
      double r[2];
      if (!ReprojectionCost(ob.X, ob.u, fx, fy, cx, cy)(&p[6 * ob.source], &p[6 * ob.target], r)) continue;
      const double e2 = r[0] * r[0] + r[1] * r[1];
      if (e2 > 25.0 * o.ransac_px * o.ransac_px) continue;  // a gross outlier would dominate the figure
      sum += e2;
      ++m;
    }
    return m ? std::sqrt(sum / m) : 0.0;
  };
  result.rms_before_px = rms(x);
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;  // a dense Jacobian (2 rows per observation) was 60 % of the time
  so.max_num_iterations = o.max_iterations;
  so.num_threads = 2;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  if (!summary.IsSolutionUsable()) {
    result.message = "the adjustment failed: " + summary.message;
    return result;
  }
  result.rms_after_px = rms(x);
  result.solver_iterations = static_cast<int>(summary.iterations.size());
  for (int k = 0; k < n; ++k) {
    result.camera_from_world[k] = FromParams(&x[6 * k]);
    const double moved = (result.camera_from_world[k].inverse().translation() - kfs[k].camera_from_world.inverse().translation()).norm();
    result.max_correction_mm = std::max(result.max_correction_mm, moved);
  }
  result.adjusted = true;
  result.seconds_solve = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() - result.seconds_matching;
  result.message = std::to_string(result.pairs) + " keyframe pairs (" + std::to_string(result.loop_pairs) + " loops), " +
                   std::to_string(result.observations) + " observations";
  return result;
}

bool RelocateFrame(const BaFrame& frame, const std::vector<BaKeyframe>& kfs, const std::vector<Eigen::Isometry3d>& adjusted,
                   double fx, double fy, double cx, double cy, const KeyframeBaOptions& o, Eigen::Isometry3d* pose) {
  if (frame.descriptors.empty() || frame.pixels.size() < static_cast<std::size_t>(o.min_inliers)) return false;
  std::vector<cv::Point3f> obj;
  std::vector<cv::Point2f> img;
  cv::BFMatcher matcher(cv::NORM_HAMMING);
  for (int k : frame.keyframes) {
    if (k < 0 || k >= static_cast<int>(kfs.size()) || kfs[k].points.empty()) continue;
    const Eigen::Isometry3d world_from_kf = adjusted[k].inverse();
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(frame.descriptors, kfs[k].descriptors, knn, 2);
    for (const auto& m : knn) {
      if (m.size() < 2 || m[0].distance > 0.8f * m[1].distance || m[0].distance > 64) continue;
      const cv::Point3f& X = kfs[k].points[m[0].trainIdx];
      const Eigen::Vector3d w = world_from_kf * Eigen::Vector3d(X.x, X.y, X.z);
      obj.emplace_back(static_cast<float>(w.x()), static_cast<float>(w.y()), static_cast<float>(w.z()));
      img.push_back(frame.pixels[m[0].queryIdx]);
    }
  }
  if (static_cast<int>(obj.size()) < o.min_inliers) return false;
  const cv::Mat K = (cv::Mat_<double>(3, 3) << fx, 0, cx, 0, fy, cy, 0, 0, 1);
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  try {
    if (!cv::solvePnPRansac(obj, img, K, cv::noArray(), rvec, tvec, false, 200, static_cast<float>(o.ransac_px), 0.999, inliers,
                            cv::SOLVEPNP_AP3P)) {
      return false;
    }
  } catch (const cv::Exception&) {
    return false;
  }
  if (static_cast<int>(inliers.size()) < o.min_inliers) return false;
  std::vector<cv::Point3f> o2;
  std::vector<cv::Point2f> i2;
  for (int i : inliers) o2.push_back(obj[i]), i2.push_back(img[i]);
  cv::solvePnPRefineLM(o2, i2, K, cv::noArray(), rvec, tvec);
  const Eigen::Isometry3d pnp = io::PoseFromRodrigues(rvec, tvec);
  auto rms = [&](const Eigen::Isometry3d& T) {
    double sum = 0;
    for (std::size_t i = 0; i < o2.size(); ++i) {
      const Eigen::Vector3d q = T * Eigen::Vector3d(o2[i].x, o2[i].y, o2[i].z);
      if (q.z() <= 1e-6) return std::numeric_limits<double>::infinity();
      const double du = fx * q.x() / q.z() + cx - i2[i].x, dv = fy * q.y() / q.z() + cy - i2[i].y;
      sum += du * du + dv * dv;
    }
    return std::sqrt(sum / o2.size());
  };
  const Eigen::Isometry3d d = pnp * pose->inverse();
  double depth = 0;
  for (int k : frame.keyframes) depth = std::max(depth, k >= 0 && k < static_cast<int>(kfs.size()) ? kfs[k].median_depth : 0.0);
  if (d.translation().norm() > o.check_translation * depth || AngleDeg(d.linear()) > o.check_rotation_deg) return false;
  if (rms(*pose) <= rms(pnp) + o.relocate_margin_px) return false;
  *pose = pnp;
  return true;
}

}  // namespace resectar::recon
