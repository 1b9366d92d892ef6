#include <cmath>
#include <random>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "fem/grid_model.h"
#include "fem/statics.h"
#include "fem/stvk.h"

namespace resectar::fem {
namespace {

// A grid model of a ball of radius r: an irregular boundary, ~hundreds of tets.
GridModel Ball(double radius, double spacing) {
  return BuildGridModel(Eigen::Vector3d::Constant(-radius), Eigen::Vector3d::Constant(radius),
                        spacing, [&](const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
                          const Eigen::Vector3d c = 0.5 * (lo + hi);
                          return c.norm() < radius + 0.5 * spacing;
                        });
}

Eigen::MatrixX3d Perturbed(const Eigen::MatrixX3d& V, double amplitude, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-amplitude, amplitude);
  Eigen::MatrixX3d X = V;
  for (Eigen::Index i = 0; i < X.size(); ++i) X.data()[i] += u(rng);
  return X;
}

Eigen::MatrixX3d Step(const Eigen::MatrixX3d& X, const Eigen::VectorXd& dir, double h) {
  Eigen::MatrixX3d Y = X;
  for (Eigen::Index i = 0; i < X.rows(); ++i) Y.row(i) += h * dir.segment<3>(3 * i).transpose();
  return Y;
}

StvkModel MakeModel(const GridModel& g, unsigned seed) {
  // Heterogeneous materials: kidney-like and tumour-like tets mixed.
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> e(5.0, 500.0), nu(0.3, 0.48);
  Eigen::VectorXd young(g.T.rows()), poisson(g.T.rows());
  for (Eigen::Index t = 0; t < g.T.rows(); ++t) {
    young[t] = e(rng);
    poisson[t] = nu(rng);
  }
  return StvkModel(g.V, g.T, young, poisson);
}

TEST(Stvk, GradientMatchesFiniteDifferences) {
  const GridModel g = Ball(10.0, 4.0);
  for (unsigned seed : {1u, 2u, 3u}) {
    const StvkModel model = MakeModel(g, seed);
    const Eigen::MatrixX3d X = Perturbed(g.V, 1.5, seed);  // large: some tets near inversion
    Eigen::VectorXd grad;
    model.EnergyAndGradient(X, &grad);
    std::mt19937 rng(seed + 10);
    std::normal_distribution<double> n01;
    Eigen::VectorXd dir(model.num_dofs());
    for (Eigen::Index i = 0; i < dir.size(); ++i) dir[i] = n01(rng);
    const double h = 1e-5;
    const double fd = (model.Energy(Step(X, dir, h)) - model.Energy(Step(X, dir, -h))) / (2 * h);
    EXPECT_NEAR(fd, grad.dot(dir), 1e-6 * std::abs(fd) + 1e-8) << "seed " << seed;
  }
}

TEST(Stvk, HessianMatchesFiniteDifferencesOfTheGradient) {
  const GridModel g = Ball(8.0, 4.0);
  const StvkModel model = MakeModel(g, 4);
  const Eigen::MatrixX3d X = Perturbed(g.V, 1.0, 4);
  Eigen::SparseMatrix<double> H;
  model.Hessian(X, &H);
  EXPECT_LT((Eigen::MatrixXd(H) - Eigen::MatrixXd(H).transpose()).norm(), 1e-9 * H.norm());
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  Eigen::VectorXd dir(model.num_dofs());
  for (Eigen::Index i = 0; i < dir.size(); ++i) dir[i] = n01(rng);
  const double h = 1e-5;
  Eigen::VectorXd gp, gm;
  model.EnergyAndGradient(Step(X, dir, h), &gp);
  model.EnergyAndGradient(Step(X, dir, -h), &gm);
  const Eigen::VectorXd fd = (gp - gm) / (2 * h);
  const Eigen::VectorXd Hd = H * dir;
  EXPECT_LT((fd - Hd).norm(), 1e-6 * Hd.norm());
}

TEST(Stvk, ResidualsSquareToTheEnergyAndTheirJacobianIsExact) {
  const GridModel g = Ball(8.0, 4.0);
  const StvkModel model = MakeModel(g, 6);
  const Eigen::MatrixX3d X = Perturbed(g.V, 1.0, 6);
  Eigen::VectorXd r;
  Eigen::SparseMatrix<double, Eigen::RowMajor> J;
  model.Residuals(X, &r, &J);
  EXPECT_EQ(r.size(), 6 * model.num_tets());
  EXPECT_NEAR(r.squaredNorm(), model.Energy(X), 1e-10 * model.Energy(X));
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  Eigen::VectorXd dir(model.num_dofs());
  for (Eigen::Index i = 0; i < dir.size(); ++i) dir[i] = n01(rng);
  const double h = 1e-6;
  Eigen::VectorXd rp, rm;
  model.Residuals(Step(X, dir, h), &rp, nullptr);
  model.Residuals(Step(X, dir, -h), &rm, nullptr);
  const Eigen::VectorXd fd = (rp - rm) / (2 * h);
  const Eigen::VectorXd Jd = J * dir;
  EXPECT_LT((fd - Jd).norm(), 1e-6 * Jd.norm());
  // Gauss-Newton's gradient 2 Jᵀ r is the energy gradient.
  Eigen::VectorXd grad;
  model.EnergyAndGradient(X, &grad);
  EXPECT_LT((2.0 * J.transpose() * r - grad).norm(), 1e-9 * grad.norm());
}

TEST(Stvk, PerTetResidualsMatchTheAssembledOnes) {
  const GridModel g = Ball(8.0, 4.0);
  const StvkModel model = MakeModel(g, 6);
  const Eigen::MatrixX3d X = Perturbed(g.V, 1.0, 6);
  Eigen::VectorXd r;
  Eigen::SparseMatrix<double, Eigen::RowMajor> J;
  model.Residuals(X, &r, &J);
  const Eigen::MatrixXd Jd = Eigen::MatrixXd(J);
  for (int t = 0; t < model.num_tets(); t += 7) {
    Eigen::Matrix<double, 4, 3> x;
    for (int m = 0; m < 4; ++m) x.row(m) = X.row(model.tets()(t, m));
    Eigen::Matrix<double, 6, 1> rt;
    Eigen::Matrix<double, 6, 12> Jt;
    model.TetResiduals(t, x, &rt, &Jt);
    EXPECT_LT((rt - r.segment<6>(6 * t)).norm(), 1e-12 * (1 + rt.norm()));
    for (int m = 0; m < 4; ++m)
      for (int i = 0; i < 3; ++i) {
        const Eigen::VectorXd col = Jd.block(6 * t, 3 * model.tets()(t, m) + i, 6, 1);
        EXPECT_LT((Jt.col(3 * m + i) - col).norm(), 1e-12 * (1 + col.norm()));
      }
  }
  EXPECT_THROW(model.TetResiduals(model.num_tets(), Eigen::Matrix<double, 4, 3>::Zero(), nullptr, nullptr),
               std::invalid_argument);
}

TEST(Stvk, RigidMotionsHaveNoEnergyAndNoForce) {
  const GridModel g = Ball(10.0, 3.0);
  const StvkModel model = MakeModel(g, 8);
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(2.1, Eigen::Vector3d(0.3, -1.0, 0.5).normalized()).toRotationMatrix();
  const Eigen::MatrixX3d X = (g.V * R.transpose()).rowwise() + Eigen::RowVector3d(40, -7, 3);
  Eigen::VectorXd grad;
  const double e = model.EnergyAndGradient(X, &grad);
  EXPECT_LT(e, 1e-18 * model.rest_volumes().sum() * 500);
  EXPECT_LT(grad.cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Stvk, PatchTestReproducesAHomogeneousDeformation) {
  const GridModel g = Ball(10.0, 3.0);
  const double E = 96.0, nu = 0.45;
  const StvkModel model(g.V, g.T, Eigen::VectorXd::Constant(1, E), Eigen::VectorXd::Constant(1, nu));
  Eigen::Matrix3d A;
  A << 1.1, 0.05, -0.02, 0.03, 0.92, 0.04, -0.01, 0.02, 1.05;
  const Eigen::MatrixX3d X = (g.V * A.transpose()).rowwise() + Eigen::RowVector3d(1, 2, 3);
  const Eigen::Matrix3d Eg = 0.5 * (A.transpose() * A - Eigen::Matrix3d::Identity());
  const double W = LameMu(E, nu) * Eg.squaredNorm() + 0.5 * LameLambda(E, nu) * Eg.trace() * Eg.trace();
  const double volume = model.rest_volumes().sum();
  EXPECT_NEAR(volume, g.num_kept_cells() * 27.0, 1e-9);
  Eigen::VectorXd grad;
  EXPECT_NEAR(model.EnergyAndGradient(X, &grad), volume * W, 1e-9 * volume * W);
  // Constant stress: the forces on interior nodes cancel.
  std::vector<int> uses(g.V.rows(), 0);
  for (Eigen::Index t = 0; t < g.T.rows(); ++t)
    for (int a = 0; a < 4; ++a) ++uses[g.T(t, a)];
  int interior = 0;
  for (Eigen::Index i = 0; i < g.V.rows(); ++i) {
    if (uses[i] == 24) {  // all 8 cells around the node are kept (24 tets touch an interior node)
      ++interior;
      EXPECT_LT(grad.segment<3>(3 * i).norm(), 1e-9 * grad.norm()) << "node " << i;
    }
  }
  EXPECT_GT(interior, 10);
  // The sum of all nodal forces is zero (no net force from internal stress).
  Eigen::Vector3d total = Eigen::Vector3d::Zero();
  for (Eigen::Index i = 0; i < g.V.rows(); ++i) total += grad.segment<3>(3 * i);
  EXPECT_LT(total.norm(), 1e-9 * grad.norm());
}

TEST(Stvk, InvertedTetsAreCountedAndFinite) {
  const GridModel g = Ball(6.0, 3.0);
  const StvkModel model = MakeModel(g, 9);
  Eigen::MatrixX3d X = g.V;
  X.col(2) *= -1.0;  // a mirror inverts every tet
  StvkStats stats;
  Eigen::VectorXd grad;
  const double e = model.EnergyAndGradient(X, &grad, &stats);
  EXPECT_EQ(stats.num_inverted, model.num_tets());
  EXPECT_TRUE(std::isfinite(e));
  EXPECT_TRUE(grad.allFinite());
  EXPECT_LT(e, 1e-9);  // a reflection is an isometry: StVK cannot tell (its known weakness)
  X = g.V;
  X.row(g.T(0, 0)) = X.row(g.T(0, 1));  // collapse one tet
  model.Energy(X, &stats);
  EXPECT_GE(stats.num_inverted, 1);
}

TEST(Stvk, RejectsInvalidInput) {
  const GridModel g = Ball(6.0, 3.0);
  const Eigen::VectorXd E = Eigen::VectorXd::Constant(1, 7.0), nu = Eigen::VectorXd::Constant(1, 0.43);
  Eigen::MatrixX4i bad = g.T;
  bad(0, 0) = 99999;
  EXPECT_THROW(StvkModel(g.V, bad, E, nu), std::invalid_argument);
  EXPECT_THROW(StvkModel(g.V, g.T, E, Eigen::VectorXd::Constant(1, 0.5)), std::invalid_argument);
  EXPECT_THROW(StvkModel(g.V, g.T, Eigen::VectorXd::Constant(1, -1.0), nu), std::invalid_argument);
  Eigen::MatrixX3d flat = g.V;
  flat.col(2).setZero();
  EXPECT_THROW(StvkModel(flat, g.T, E, nu), std::invalid_argument);
}

// Uniaxial dead traction on a unit cube, E = 3000, ν = 0.45, rollers on x=0, y=0, z=0. The
// exact homogeneous solution (the reference values) is reproduced by linear tets.
void Uniaxial(double t0, double stretch, double lateral, double energy) {
  // 2×2×2 cells of 0.5: the cube [0, 1]³.
  const GridModel g = BuildGridModel(Eigen::Vector3d::Constant(0.25), Eigen::Vector3d::Constant(0.75),
                                     0.5, [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return true; });
  ASSERT_NEAR(g.V.colwise().minCoeff().norm(), 0.0, 1e-12);
  ASSERT_NEAR((g.V.colwise().maxCoeff().array() - 1.0).abs().maxCoeff(), 0.0, 1e-12);
  const StvkModel model(g.V, g.T, Eigen::VectorXd::Constant(1, 3000.0), Eigen::VectorXd::Constant(1, 0.45));
  std::vector<bool> fixed(model.num_dofs(), false);
  for (Eigen::Index i = 0; i < g.V.rows(); ++i)
    for (int a = 0; a < 3; ++a)
      if (std::abs(g.V(i, a)) < 1e-12) fixed[3 * i + a] = true;
  // Consistent loads of a uniform traction: a third of each face triangle's area per vertex.
  Eigen::VectorXd f = Eigen::VectorXd::Zero(model.num_dofs());
  for (Eigen::Index t = 0; t < g.T.rows(); ++t) {
    for (int skip = 0; skip < 4; ++skip) {
      int ids[3], n = 0;
      for (int a = 0; a < 4; ++a)
        if (a != skip) ids[n++] = g.T(t, a);
      if (std::abs(g.V(ids[0], 0) - 1) + std::abs(g.V(ids[1], 0) - 1) + std::abs(g.V(ids[2], 0) - 1) > 1e-12) continue;
      const double area = 0.5 * (g.V.row(ids[1]) - g.V.row(ids[0])).cross(g.V.row(ids[2]) - g.V.row(ids[0])).norm();
      for (int id : ids) f[3 * id] += t0 * area / 3.0;
    }
  }
  EXPECT_NEAR(f.sum(), t0, 1e-12);
  const StaticResult r = SolveStatic(model, g.V, fixed, f);
  ASSERT_TRUE(r.converged) << r.iterations << " iterations, |g| " << r.gradient_norm;
  for (Eigen::Index i = 0; i < g.V.rows(); ++i) {
    EXPECT_NEAR(r.X(i, 0), stretch * g.V(i, 0), 1e-9);
    EXPECT_NEAR(r.X(i, 1), lateral * g.V(i, 1), 1e-9);
    EXPECT_NEAR(r.X(i, 2), lateral * g.V(i, 2), 1e-9);
  }
  EXPECT_NEAR(r.energy, energy, 1e-7);
  EXPECT_EQ(r.num_inverted, 0);
}

TEST(Statics, UniaxialTension) { Uniaxial(1500.0, 1.3247179572, 0.8125915642, 213.69010912); }

TEST(Statics, UniaxialCompression) {
  // Lateral stretch from the stress-free lateral condition S22 = 0: not given by the issue,
  // so only checked through the x stretch and energy, with the lateral value solved here.
  const double E = 3000.0, nu = 0.45, lambda = LameLambda(E, nu), mu = LameMu(E, nu);
  const double a = 0.8788850662;
  // S22 = 0: lambda (Exx + 2 Eyy) + 2 mu Eyy = 0 -> Eyy = -lambda Exx / (2 (lambda + mu)).
  const double exx = 0.5 * (a * a - 1), eyy = -lambda * exx / (2 * (lambda + mu));
  Uniaxial(-300.0, a, std::sqrt(1 + 2 * eyy), 19.41901015);
}

TEST(Statics, GravityLoadsSumToTheWeight) {
  const GridModel g = Ball(10.0, 3.0);
  const StvkModel model = MakeModel(g, 11);
  const Eigen::VectorXd f = GravityLoads(model, 1e-6, Eigen::Vector3d(0, 0, -9810.0));
  double fz = 0;
  for (int i = 0; i < model.num_nodes(); ++i) fz += f[3 * i + 2];
  EXPECT_NEAR(fz, -1e-6 * 9810.0 * model.rest_volumes().sum(), 1e-9);
}

}  // namespace
}  // namespace resectar::fem
