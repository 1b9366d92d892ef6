#include "core/recon/port_estimate.h"

#include <cmath>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/QR>

#include "core/base/error.h"

namespace resectar::recon {

ShaftPlane PlaneOfShaft(const ShaftMark& mark, const Eigen::Matrix3d& K, const Eigen::Isometry3d& camera_from_reference) {
  const Eigen::Matrix3d Kinv = K.inverse();
  auto ray = [&](const Eigen::Vector2d& px) { return (Kinv * Eigen::Vector3d(px.x(), px.y(), 1.0)).normalized(); };
  auto tangent = [&](const std::array<Eigen::Vector2d, 2>& e) {
    const Eigen::Vector3d n = ray(e[0]).cross(ray(e[1]));
    if (n.norm() < 1e-9) throw base::InputError("a shaft edge of frame " + std::to_string(mark.frame) + " has two equal points");
    return n.normalized();
  };
  std::array<Eigen::Vector2d, 2> b = mark.edge_b;  // marked in either direction
  if ((mark.edge_a[0] - b[0]).norm() + (mark.edge_a[1] - b[1]).norm() > (mark.edge_a[0] - b[1]).norm() + (mark.edge_a[1] - b[0]).norm()) {
    std::swap(b[0], b[1]);
  }
  Eigen::Vector3d na = tangent(mark.edge_a), nb = tangent(b);
  // Both normals toward the shaft's inside (the other edge's side): their difference is then the
  // normal of the bisecting plane that holds the axis.
  const Eigen::Vector3d mid_a = ray(0.5 * (mark.edge_a[0] + mark.edge_a[1]));
  const Eigen::Vector3d mid_b = ray(0.5 * (mark.edge_b[0] + mark.edge_b[1]));
  if (na.dot(mid_b) < 0) na = -na;
  if (nb.dot(mid_a) < 0) nb = -nb;
  Eigen::Vector3d n = na - nb;
  if (n.norm() < 1e-9) throw base::InputError("the two shaft edges of frame " + std::to_string(mark.frame) + " coincide");
  n.normalize();
  // Into the reference frame: x_cam = R x + t, so n_cam·x_cam = 0 becomes (Rᵀ n)·x = −n·t.
  ShaftPlane p;
  p.normal = camera_from_reference.linear().transpose() * n;
  p.offset = -n.dot(camera_from_reference.translation());
  p.centre = camera_from_reference.inverse().translation();
  p.focal_px = 0.5 * (K(0, 0) + K(1, 1));
  const Eigen::Matrix3d Rt = camera_from_reference.linear().transpose();
  p.ray1 = Rt * ray(0.5 * (mark.edge_a[0] + b[0]));
  p.ray2 = Rt * ray(0.5 * (mark.edge_a[1] + b[1]));
  p.frame = mark.frame;
  return p;
}

PortEstimate EstimatePort(const std::vector<ShaftPlane>& planes, double click_sigma_px) {
  if (planes.size() < 3) {
    throw base::InputError("a port needs at least three shaft views (" + std::to_string(planes.size()) +
                           " given): two views of one shaft fix only its axis");
  }
  auto solve = [&](const std::vector<double>& w, Eigen::Matrix3d* A) {
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    A->setZero();
    for (std::size_t i = 0; i < planes.size(); ++i) {
      *A += w[i] * planes[i].normal * planes[i].normal.transpose();
      b += w[i] * planes[i].normal * planes[i].offset;
    }
    return Eigen::Vector3d(A->ldlt().solve(b));
  };
  // Conditioning of the plain normal matrix (weights would hide a degenerate geometry).
  Eigen::Matrix3d A;
  Eigen::Vector3d x = solve(std::vector<double>(planes.size(), 1.0), &A);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> plain(A);
  PortEstimate e;
  e.conditioning = plain.eigenvalues()(0) / plain.eigenvalues()(2);
  if (!(e.conditioning > 1e-4)) {
    throw base::InputError("the shaft views do not fix a point (their planes are nearly parallel to one line): mark the "
                           "tool in more positions, or from more different viewpoints");
  }
  // Each plane's error at the port (see the header), from the current estimate; weighted twice.
  std::vector<double> w(planes.size());
  for (int round = 0; round < 2; ++round) {
    for (std::size_t i = 0; i < planes.size(); ++i) {
      const ShaftPlane& p = planes[i];
      Eigen::Matrix<double, 3, 2> B;
      B << p.ray1, p.ray2;
      const Eigen::Vector2d ab = B.colPivHouseholderQr().solve(x - p.centre);
      const double s = std::max(1e-6, std::sqrt(0.5 * ab.squaredNorm()) * click_sigma_px / p.focal_px);
      w[i] = 1.0 / (s * s);
    }
    x = solve(w, &A);
  }
  e.position = x;
  e.covariance = A.inverse();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> cov(e.covariance);
  for (int k = 0; k < 3; ++k) e.sigma_mm[k] = std::sqrt(std::max(0.0, cov.eigenvalues()(2 - k)));
  for (const ShaftPlane& p : planes) e.residual_mm.push_back(std::abs(p.normal.dot(x) - p.offset));
  return e;
}

}  // namespace resectar::recon
