// Ports from tool shafts (issue 15): shafts of radius 2.5 mm pivoting about a known port,
// seen from laparoscope poses like the phantom's (60–140 mm from the organ, the ports 160 mm
// above it), their edges projected exactly and then clicked with 1 px of noise.
#include <cstdio>
#include <random>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/recon/port_estimate.h"

namespace resectar::recon {
namespace {

const Eigen::Matrix3d kK = (Eigen::Matrix3d() << 900, 0, 640, 0, 900, 360, 0, 0, 1).finished();

Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized(), y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = -R * eye;
  return T;  // camera_from_reference
}

Eigen::Vector2d Project(const Eigen::Isometry3d& T, const Eigen::Vector3d& X) {
  const Eigen::Vector3d p = kK * (T * X);
  return p.head<2>() / p.z();
}

// The two edges of a cylinder (axis through `port` toward `tip`, radius r) as the camera sees
// them: the generators where the planes through the camera centre touch it.
ShaftMark Edges(const Eigen::Isometry3d& T, const Eigen::Vector3d& port, const Eigen::Vector3d& tip, double r, int frame,
                std::mt19937& rng, double noise_px) {
  const Eigen::Vector3d P = T * port, u = ((T * tip) - P).normalized();
  const Eigen::Vector3d Pp = P - P.dot(u) * u, e = Pp.normalized();
  const double phi = std::acos(r / Pp.norm());
  std::normal_distribution<double> n(0.0, noise_px);
  ShaftMark m;
  m.frame = frame;
  for (int side = 0; side < 2; ++side) {
    const double a = side == 0 ? phi : -phi;
    const Eigen::Vector3d normal = std::cos(a) * e + std::sin(a) * u.cross(e);
    auto& edge = side == 0 ? m.edge_a : m.edge_b;
    const double length = ((T * tip) - P).norm();
    for (int k = 0; k < 2; ++k) {
      // Points on the visible part near the tip (the last 20 and 60 mm of the shaft).
      const Eigen::Vector3d Xc = P + (length - (k == 0 ? 20.0 : 60.0)) * u - r * normal;
      const Eigen::Vector3d p = kK * Xc;
      edge[k] = p.head<2>() / p.z() + Eigen::Vector2d(n(rng), n(rng));
    }
  }
  return m;
}

struct Scene {
  Eigen::Vector3d port{-70, 60, 190};
  std::vector<Eigen::Isometry3d> cameras;
  std::vector<Eigen::Vector3d> tips;
};

Scene MakeScene(std::mt19937& rng) {
  Scene s;
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < 6; ++i) {  // the exploration's arc over the organ (centre at z = 25)
    const double a = 0.5 * u(rng), d = 90 + 40 * u(rng);
    s.cameras.push_back(LookAt(Eigen::Vector3d(d * std::sin(a) + 10 * u(rng), -d * 0.5, 25 + d * std::cos(a) * 0.85),
                               Eigen::Vector3d(5 * u(rng), 5 * u(rng), 25)));
  }
  for (int t = 0; t < 3; ++t) s.tips.push_back(Eigen::Vector3d(25 * u(rng), 15 * u(rng), 30 + 10 * u(rng)));
  return s;
}

// Three tool positions, each seen in two keyframes.
std::vector<ShaftPlane> Planes(const Scene& s, std::mt19937& rng, double noise_px) {
  std::vector<ShaftPlane> planes;
  for (int t = 0; t < 3; ++t)
    for (int v = 0; v < 2; ++v) {
      const Eigen::Isometry3d& T = s.cameras[2 * t + v];
      planes.push_back(PlaneOfShaft(Edges(T, s.port, s.tips[t], 2.5, 2 * t + v, rng, noise_px), kK, T));
    }
  return planes;
}

TEST(PortEstimate, ExactShaftsGiveThePort) {
  std::mt19937 rng(3);
  const Scene s = MakeScene(rng);
  const PortEstimate e = EstimatePort(Planes(s, rng, 0.0));
  EXPECT_LT((e.position - s.port).norm(), 1e-6);
  for (double r : e.residual_mm) EXPECT_LT(r, 1e-6);
}

// With 1 px click noise over 50 random scenes: the error, and whether the stated 1-σ covers it.
TEST(PortEstimate, ClickNoiseErrorAndItsStatedUncertainty) {
  std::mt19937 rng(17);
  std::vector<double> errors;
  int within_3_sigma = 0;
  double sigma_sum = 0;
  for (int trial = 0; trial < 50; ++trial) {
    const Scene s = MakeScene(rng);
    const PortEstimate e = EstimatePort(Planes(s, rng, 1.0), 1.0);
    const Eigen::Vector3d d = e.position - s.port;
    errors.push_back(d.norm());
    // The error's Mahalanobis length under the stated covariance (3 dof: 3σ ≈ 3.7 at 99 %).
    within_3_sigma += std::sqrt(d.dot(e.covariance.inverse() * d)) < 3.7;
    sigma_sum += e.sigma_mm[0];
  }
  std::sort(errors.begin(), errors.end());
  std::printf("port from 6 shaft views, 1 px clicks: error median %.2f mm, p90 %.2f mm; stated largest 1-sigma mean "
              "%.2f mm; %d of 50 within the 99 %% ellipsoid\n",
              errors[25], errors[45], sigma_sum / 50, within_3_sigma);
  EXPECT_LT(errors[25], 5.0);  // tolerance: the ports sit 160 mm from the cameras
  EXPECT_GE(within_3_sigma, 44);  // the stated uncertainty is honest (≥ 88 % of 99 %)
}

TEST(PortEstimate, RefusesViewsThatDoNotFixAPoint) {
  std::mt19937 rng(5);
  const Scene s = MakeScene(rng);
  // One tool position seen three times: the planes share its axis.
  std::vector<ShaftPlane> one;
  for (int v = 0; v < 3; ++v) one.push_back(PlaneOfShaft(Edges(s.cameras[v], s.port, s.tips[0], 2.5, v, rng, 0.0), kK, s.cameras[v]));
  try {
    EstimatePort(one);
    ADD_FAILURE() << "one shaft position gave a port";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("do not fix a point"), std::string::npos) << e.what();
  }
  one.pop_back();
  EXPECT_THROW(EstimatePort(one), base::InputError);
}

}  // namespace
}  // namespace resectar::recon
