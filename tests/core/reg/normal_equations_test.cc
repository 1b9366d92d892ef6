// The fixed-pattern normal equations (normal_equations.h) against a dense solve of the same
// bordered system: random positive definite contributions on node cliques, the scale as the
// bordering unknown, its Schur curvature, a fixed scale, and a pair outside the pattern.
#include "core/reg/normal_equations.h"

#include <random>
#include <stdexcept>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

namespace resectar::reg {
namespace {

struct Dense {
  Eigen::MatrixXd M;  // (3n + 1) square: A, b, c
  Eigen::VectorXd g;  // 3n + 1: g_x, g_s
};

// Cliques along a chain of overlapping 4-node sets plus a few 6-node "surface" sets.
std::vector<std::vector<int>> Cliques(int n) {
  std::vector<std::vector<int>> c;
  for (int k = 0; k + 3 < n; k += 2) c.push_back({k, k + 1, k + 2, k + 3});
  for (int k = 0; k + 10 < n; k += 7) c.push_back({k + 10, k, k + 5, k + 1, k + 9, k + 3});
  return c;
}

Dense Fill(NodeNormalEquations* ne, const std::vector<std::vector<int>>& cliques, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> N(0.0, 1.0);
  Dense d;
  d.M = Eigen::MatrixXd::Zero(3 * n + 1, 3 * n + 1);
  d.g = Eigen::VectorXd::Zero(3 * n + 1);
  ne->SetZero();
  for (const auto& cl : cliques) {
    // A residual group on the clique's nodes and s with more rows than unknowns (so that the
    // sum is positive definite): J (3m+3 × 3m+1).
    const int m = static_cast<int>(cl.size());
    const int rows = 3 * m + 3;
    Eigen::MatrixXd J(rows, 3 * m + 1);
    for (Eigen::Index i = 0; i < J.size(); ++i) J.data()[i] = N(rng);
    Eigen::VectorXd f(rows);
    for (int i = 0; i < rows; ++i) f[i] = N(rng);
    const Eigen::MatrixXd H = J.transpose() * J;
    const Eigen::VectorXd h = J.transpose() * f;
    for (int a = 0; a < m; ++a) {
      for (int b = a; b < m; ++b) ne->AddBlock(cl[a], cl[b], H.block<3, 3>(3 * a, 3 * b));
      ne->gradient().segment<3>(3 * cl[a]) += h.segment<3>(3 * a);
      ne->coupling().segment<3>(3 * cl[a]) += H.block<3, 1>(3 * a, 3 * m);
    }
    ne->scale_diagonal() += H(3 * m, 3 * m);
    ne->scale_gradient() += h[3 * m];
    // The same into the dense matrix (full indices; s last).
    std::vector<int> idx;
    for (int a : cl)
      for (int r = 0; r < 3; ++r) idx.push_back(3 * a + r);
    idx.push_back(3 * n);
    for (std::size_t i = 0; i < idx.size(); ++i) {
      d.g[idx[i]] += h[static_cast<Eigen::Index>(i)];
      for (std::size_t j = 0; j < idx.size(); ++j) d.M(idx[i], idx[j]) += H(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j));
    }
  }
  return d;
}

TEST(NodeNormalEquations, MatchesADenseSolveWithTheScaleBordered) {
  const int n = 40;
  const auto cliques = Cliques(n);
  NodeNormalEquations ne(n, cliques);
  for (unsigned seed : {1u, 2u}) {  // the second solve reuses the analysis
    const Dense d = Fill(&ne, cliques, n, seed);
    const NodeNormalEquations::Solution sol = ne.Solve(1e-14);
    ASSERT_TRUE(sol.ok);
    const Eigen::VectorXd ref = d.M.ldlt().solve(-d.g);
    EXPECT_LT((sol.dx - ref.head(3 * n)).norm(), 1e-8 * ref.norm()) << "seed " << seed;
    EXPECT_NEAR(sol.ds, ref[3 * n], 1e-8 * ref.norm());
    // The Schur complement c − bᵀA⁻¹b: the curvature along s with x re-optimised.
    const Eigen::MatrixXd A = d.M.topLeftCorner(3 * n, 3 * n);
    const Eigen::VectorXd b = d.M.col(3 * n).head(3 * n);
    const double schur = d.M(3 * n, 3 * n) - b.dot(A.ldlt().solve(b));
    EXPECT_NEAR(sol.scale_curvature, schur, 1e-8 * std::abs(schur));
  }
}

TEST(NodeNormalEquations, AFixedScaleSolvesTheNodeBlockAlone) {
  const int n = 30;
  const auto cliques = Cliques(n);
  NodeNormalEquations ne(n, cliques);
  const Dense d = Fill(&ne, cliques, n, 7u);
  ne.set_scale_free(false);
  const NodeNormalEquations::Solution sol = ne.Solve(1e-14);
  ASSERT_TRUE(sol.ok);
  const Eigen::VectorXd ref = d.M.topLeftCorner(3 * n, 3 * n).ldlt().solve(-d.g.head(3 * n));
  EXPECT_LT((sol.dx - ref).norm(), 1e-8 * ref.norm());
  EXPECT_EQ(sol.ds, 0.0);
  // The curvature along s is still reported (the scale confidence of a held scale).
  const Eigen::MatrixXd A = d.M.topLeftCorner(3 * n, 3 * n);
  const Eigen::VectorXd b = d.M.col(3 * n).head(3 * n);
  EXPECT_NEAR(sol.scale_curvature, d.M(3 * n, 3 * n) - b.dot(A.ldlt().solve(b)), 1e-6);
}

TEST(NodeNormalEquations, ASingularSystemIsDampedAndAPairOutsideThePatternThrows) {
  // Nodes 0-3 coupled, node 4 in no clique with data: A's rows for node 4 are zero, so only the
  // damping makes it factorise; the step for node 4 is then zero.
  NodeNormalEquations ne(5, {{0, 1, 2, 3}, {4}});
  ne.SetZero();
  for (int a = 0; a < 4; ++a) {
    ne.AddBlock(a, a, 2.0 * Eigen::Matrix3d::Identity());
    ne.gradient().segment<3>(3 * a) = Eigen::Vector3d(1, 2, 3);
  }
  ne.set_scale_free(false);
  const NodeNormalEquations::Solution sol = ne.Solve();
  ASSERT_TRUE(sol.ok);
  EXPECT_GT(sol.damping, 0.0);
  EXPECT_NEAR(sol.dx[0], -0.5, 1e-6);
  EXPECT_NEAR(sol.dx[2], -1.5, 1e-6);
  EXPECT_NEAR(sol.dx.segment<3>(12).norm(), 0.0, 1e-12);
  EXPECT_THROW(ne.AddBlock(0, 4, Eigen::Matrix3d::Identity()), std::out_of_range);
}

}  // namespace
}  // namespace resectar::reg
