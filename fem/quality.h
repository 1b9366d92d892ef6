// Tetrahedron shape quality: the mean-ratio measure q = 12 (3|V|)^(2/3) / Σ l_e² over the six
// edges — 1 for a regular tet, → 0 for slivers and needles; scale invariant.
#pragma once

#include <Eigen/Core>

namespace resectar::fem {

// #T qualities in [0, 1] (0 for zero-volume tets). Orientation is ignored.
Eigen::VectorXd TetQuality(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T);

// #T signed volumes [mm³]; negative when (b−a)·((c−a)×(d−a)) < 0.
Eigen::VectorXd TetSignedVolumes(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T);

}  // namespace resectar::fem
