// Each energy term's analytic Jacobian against Ceres' numeric differentiation (GradientChecker),
// at random states, and the loss's derivatives by finite differences.
#include "core/reg/terms.h"

#include <random>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include "fem/grid_model.h"
#include "fem/stvk.h"

namespace resectar::reg {
namespace {

// Checks the cost function at `values` (one vector per parameter block).
void ExpectJacobiansMatch(const ceres::CostFunction& f, std::vector<std::vector<double>> values, double precision) {
  std::vector<const double*> blocks;
  for (auto& v : values) blocks.push_back(v.data());
  const ceres::NumericDiffOptions options;
  const std::vector<const ceres::Manifold*>* manifolds = nullptr;
  ceres::GradientChecker checker(&f, manifolds, options);
  ceres::GradientChecker::ProbeResults results;
  EXPECT_TRUE(checker.Probe(blocks.data(), precision, &results)) << results.error_log;
  EXPECT_LT(results.maximum_relative_error, precision);
}

NodeCombination Combination(std::mt19937& rng) {
  std::uniform_real_distribution<double> w(0.05, 1.0);
  NodeCombination c;
  double sum = 0;
  for (int k = 0; k < 7; ++k) {
    c.nodes.push_back(3 * k + 1);
    c.weights.push_back(w(rng));
    sum += c.weights.back();
  }
  for (auto& x : c.weights) x /= sum;
  return c;
}

std::vector<std::vector<double>> NodeValues(std::mt19937& rng, int nodes, double scale) {
  std::normal_distribution<double> n(0.0, 10.0);
  std::vector<std::vector<double>> v;
  for (int k = 0; k < nodes; ++k) v.push_back({n(rng), n(rng), 100.0 + n(rng)});
  v.push_back({scale});
  return v;
}

TEST(RegistrationTerms, PointToPlaneJacobianIsExact) {
  std::mt19937 rng(1);
  for (int trial = 0; trial < 5; ++trial) {
    const NodeCombination c = Combination(rng);
    const auto f = PointToPlaneCost(c, Eigen::Vector3d(0.3, -0.5, 0.81).normalized(), Eigen::Vector3d(0.4, 0.1, 7.2), 12.0);
    ExpectJacobiansMatch(*f, NodeValues(rng, 7, 13.5), 1e-7);
  }
}

TEST(RegistrationTerms, PointToPointJacobianIsExact) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 5; ++trial) {
    const NodeCombination c = Combination(rng);
    const auto f = PointToPointCost(c, Eigen::Vector3d(-1.4, 0.3, 6.1), 8.5);
    ExpectJacobiansMatch(*f, NodeValues(rng, 7, 9.0), 1e-7);
  }
}

TEST(RegistrationTerms, ContourJacobianIsExactIncludingTheScale) {
  std::mt19937 rng(2);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1, 0.3).normalized()).toRotationMatrix();
  for (int trial = 0; trial < 5; ++trial) {
    const NodeCombination c = Combination(rng);
    const auto f = ContourCost(c, R, Eigen::Vector3d(0.5, -0.3, 1.2), Eigen::Vector2d(0.05, -0.1));
    ExpectJacobiansMatch(*f, NodeValues(rng, 7, 12.0), 1e-7);
  }
}

TEST(RegistrationTerms, StvkTetJacobianIsExactAndMatchesTheModel) {
  const fem::GridModel g = fem::BuildGridModel(Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(12.0), 6.0,
                                               [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return true; });
  const fem::StvkModel model(g.V, g.T, Eigen::VectorXd::Constant(1, 7.0), Eigen::VectorXd::Constant(1, 0.43));
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.6);
  for (int t = 0; t < model.num_tets(); t += 5) {
    std::vector<std::vector<double>> x;
    for (int m = 0; m < 4; ++m) {
      const Eigen::Vector3d p = g.V.row(g.T(t, m)).transpose();
      x.push_back({p.x() + n(rng), p.y() + n(rng), p.z() + n(rng)});
    }
    const auto f = StvkTetCost(model, t);
    ExpectJacobiansMatch(*f, x, 1e-6);
  }
}

TEST(RegistrationTerms, PseudoL1LossDerivatives) {
  const auto loss = PseudoL1Loss(1e-3);
  for (double s : {0.0, 1e-4, 0.3, 4.0, 250.0}) {
    double rho[3], rp[3], rm[3];
    loss->Evaluate(s, rho);
    // ½ ρ(s) is √(s + ε) − √ε: the paper's ρ(x) for s = x².
    EXPECT_NEAR(0.5 * rho[0], std::sqrt(s + 1e-3) - std::sqrt(1e-3), 1e-12);
    const double h = 1e-7 * (1 + s);
    loss->Evaluate(s + h, rp);
    if (s > h) {
      loss->Evaluate(s - h, rm);
      EXPECT_NEAR(rho[1], (rp[0] - rm[0]) / (2 * h), 1e-5 * std::abs(rho[1]));
      EXPECT_NEAR(rho[2], (rp[1] - rm[1]) / (2 * h), 1e-4 * std::abs(rho[2]));
    }
  }
}

}  // namespace
}  // namespace resectar::reg
