#include "fem/quality.h"

#include <Eigen/Geometry>
#include <cmath>

namespace resectar::fem {

Eigen::VectorXd TetSignedVolumes(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T) {
  Eigen::VectorXd vol(T.rows());
  for (Eigen::Index t = 0; t < T.rows(); ++t) {
    const Eigen::Vector3d a = V.row(T(t, 0)), b = V.row(T(t, 1)), c = V.row(T(t, 2)), d = V.row(T(t, 3));
    vol[t] = (b - a).dot((c - a).cross(d - a)) / 6.0;
  }
  return vol;
}

Eigen::VectorXd TetQuality(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T) {
  const Eigen::VectorXd vol = TetSignedVolumes(V, T);
  Eigen::VectorXd q(T.rows());
  static const int kEdges[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};
  for (Eigen::Index t = 0; t < T.rows(); ++t) {
    double sum = 0.0;
    for (const auto& e : kEdges) sum += (V.row(T(t, e[0])) - V.row(T(t, e[1]))).squaredNorm();
    q[t] = sum > 0.0 ? 12.0 * std::pow(3.0 * std::abs(vol[t]), 2.0 / 3.0) / sum : 0.0;
  }
  return q;
}

}  // namespace resectar::fem
