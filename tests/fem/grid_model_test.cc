#include <algorithm>
#include <array>
#include <map>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "fem/grid_model.h"

namespace resectar::fem {
namespace {

GridModel Ball(double radius, double spacing) {
  return BuildGridModel(Eigen::Vector3d::Constant(-radius), Eigen::Vector3d::Constant(radius),
                        spacing, [&](const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
                          return (0.5 * (lo + hi)).norm() < radius;
                        });
}

Eigen::MatrixX3d RandomPointsInBall(int n, double radius, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-radius, radius);
  Eigen::MatrixX3d P(n, 3);
  for (int i = 0; i < n;) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    if (p.norm() < radius) P.row(i++) = p.transpose();
  }
  return P;
}

TEST(GridModel, CellsSplitConformingly) {
  const GridModel g = Ball(20.0, 6.0);
  ASSERT_GT(g.num_kept_cells(), 20);
  EXPECT_EQ(g.T.rows(), 6 * g.num_kept_cells());
  // Every tet positive, and the cells' volume exactly covered.
  double volume = 0;
  for (Eigen::Index t = 0; t < g.T.rows(); ++t) {
    Eigen::Matrix3d D;
    for (int m = 0; m < 3; ++m) D.col(m) = (g.V.row(g.T(t, m + 1)) - g.V.row(g.T(t, 0))).transpose();
    EXPECT_GT(D.determinant(), 0.0);
    volume += D.determinant() / 6.0;
  }
  EXPECT_NEAR(volume, g.num_kept_cells() * 216.0, 1e-9);
  // Conforming: each triangular face belongs to one tet (boundary) or two with opposite
  // orientation (interior); a non-conforming split would leave faces matched by no neighbour
  // inside the body.
  std::map<std::array<int, 3>, int> faces;
  for (Eigen::Index t = 0; t < g.T.rows(); ++t) {
    for (int skip = 0; skip < 4; ++skip) {
      std::array<int, 3> f;
      int n = 0;
      for (int a = 0; a < 4; ++a)
        if (a != skip) f[n++] = g.T(t, a);
      std::sort(f.begin(), f.end());
      ++faces[f];
    }
  }
  int boundary = 0;
  for (const auto& [f, count] : faces) {
    EXPECT_LE(count, 2);
    boundary += count == 1;
  }
  // The boundary is the cells' outer squares, 2 triangles each.
  int outer_squares = 0;
  for (int k = 0; k < g.num_kept_cells(); ++k) {
    for (int a = 0; a < 3; ++a)
      for (int s : {-1, 1}) {
        Eigen::Vector3i n = g.cell_coords.row(k).transpose();
        n[a] += s;
        outer_squares += g.KeptCell(n) < 0;
      }
  }
  EXPECT_EQ(boundary, 2 * outer_squares);
}

TEST(GridModel, TrilinearEmbeddingIsExactForLinearFields) {
  const GridModel g = Ball(20.0, 6.0);
  // Kept cells have centres within 20 mm, so they cover the ball of 20 − 6·√3/2 ≈ 14.8 mm.
  const Eigen::MatrixX3d P0 = RandomPointsInBall(200, 14.0, 3);
  Eigen::MatrixX3d P = P0;
  P.row(0) << 40, 0, 0;  // outside every kept cell
  const Embedding e = EmbedTrilinear(g, P);
  ASSERT_EQ(e.extrapolated.size(), 1u);
  EXPECT_EQ(e.extrapolated[0], 0);
  const Eigen::VectorXd sums = e.W * Eigen::VectorXd::Ones(g.V.rows());
  EXPECT_LT((sums.array() - 1.0).abs().maxCoeff(), 1e-12);
  Eigen::Matrix3d A;
  A << 1.2, 0.1, 0, -0.2, 0.9, 0.3, 0.05, 0, 1.1;
  const Eigen::MatrixX3d X = (g.V * A.transpose()).rowwise() + Eigen::RowVector3d(3, -2, 1);
  const Eigen::MatrixX3d expected = (P * A.transpose()).rowwise() + Eigen::RowVector3d(3, -2, 1);
  EXPECT_LT((e.W * X - expected).cwiseAbs().maxCoeff(), 1e-9);  // extrapolation too
  EXPECT_LT((e.W * g.V - P).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Embedding, BarycentricFindsTheContainingTet) {
  const GridModel g = Ball(15.0, 5.0);
  Eigen::MatrixX3d P = RandomPointsInBall(300, 10.0, 5);  // covered: 15 − 5·√3/2 ≈ 10.7 mm
  P.row(7) << 0, 0, 60;
  const Embedding e = EmbedBarycentric(g.V, g.T, P);
  ASSERT_EQ(e.extrapolated, std::vector<int>{7});
  EXPECT_LT((e.W * g.V - P).cwiseAbs().maxCoeff(), 1e-9);
  // Inside points have 4 non-negative weights.
  for (int i = 0; i < P.rows(); ++i) {
    if (i == 7) continue;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(e.W, i); it; ++it) {
      EXPECT_GE(it.value(), -1e-9);
    }
  }
}

TEST(GridModel, RejectsBadArguments) {
  auto all = [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return true; };
  auto none = [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return false; };
  EXPECT_THROW(BuildGridModel(Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones(), 0.0, all), std::invalid_argument);
  EXPECT_THROW(BuildGridModel(Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones(), 0.1, none), std::invalid_argument);
  EXPECT_THROW(BuildGridModel(Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(1e6), 0.01, all), std::invalid_argument);
}

}  // namespace
}  // namespace resectar::fem
