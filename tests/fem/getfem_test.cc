// StVK energy and gradient against GetFEM, an independent implementation (DESIGN.md §6).
// Skips when /usr/bin/python3 cannot import getfem (Debian package python3-getfem).
#include <fstream>
#include <random>
#include <sstream>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/process.h"
#include "fem/grid_model.h"
#include "fem/stvk.h"
#include "tests/test_util.h"

namespace resectar::fem {
namespace {

bool HaveGetfem() {
  base::ProcessOptions o;
  o.argv = {"/usr/bin/python3", "-c", "import getfem"};
  o.timeout_s = 60;
  try {
    return base::RunProcess(o).ok();
  } catch (const base::Error&) {
    return false;
  }
}

TEST(GetFem, EnergyAndGradientAgree) {
  if (!HaveGetfem()) GTEST_SKIP() << "GetFEM (python3-getfem) is not installed";
  test::TempDir dir;
  std::mt19937 rng(17);
  for (int trial = 0; trial < 3; ++trial) {
    // A random tet mesh: a grid model of a random ellipsoid with jittered nodes.
    std::uniform_real_distribution<double> axis(8.0, 20.0);
    const Eigen::Vector3d semi(axis(rng), axis(rng), axis(rng));
    GridModel g = BuildGridModel(-semi, semi, 4.0, [&](const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
      return (0.5 * (lo + hi)).cwiseQuotient(semi).norm() < 1.0;
    });
    std::uniform_real_distribution<double> jitter(-0.8, 0.8), disp(-1.5, 1.5);
    for (Eigen::Index i = 0; i < g.V.size(); ++i) g.V.data()[i] += jitter(rng);
    Eigen::MatrixX3d X = g.V;
    for (Eigen::Index i = 0; i < X.size(); ++i) X.data()[i] += disp(rng);
    const double E = 7.0, nu = 0.43;
    const StvkModel model(g.V, g.T, Eigen::VectorXd::Constant(1, E), Eigen::VectorXd::Constant(1, nu));
    StvkStats stats;
    Eigen::VectorXd grad;
    const double energy = model.EnergyAndGradient(X, &grad, &stats);

    const auto input = dir / ("mesh" + std::to_string(trial) + ".txt");
    {
      std::ofstream out(input);
      out.precision(17);
      out << g.V.rows() << ' ' << g.T.rows() << ' ' << LameLambda(E, nu) << ' ' << LameMu(E, nu) << '\n';
      for (Eigen::Index i = 0; i < g.V.rows(); ++i) {
        out << g.V(i, 0) << ' ' << g.V(i, 1) << ' ' << g.V(i, 2) << ' ' << X(i, 0) << ' ' << X(i, 1)
            << ' ' << X(i, 2) << '\n';
      }
      for (Eigen::Index t = 0; t < g.T.rows(); ++t) {
        out << g.T(t, 0) << ' ' << g.T(t, 1) << ' ' << g.T(t, 2) << ' ' << g.T(t, 3) << '\n';
      }
    }
    base::ProcessOptions o;
    o.argv = {"/usr/bin/python3", std::string(RESECTAR_TEST_SOURCE_DIR) + "/fem/getfem_oracle.py",
              input.string()};
    o.timeout_s = 300;
    const base::ProcessResult r = base::RunProcess(o);
    ASSERT_TRUE(r.ok()) << r.output;
    std::istringstream in(r.output);
    double gf_energy;
    in >> gf_energy;
    Eigen::VectorXd gf_grad(model.num_dofs());
    for (Eigen::Index i = 0; i < gf_grad.size(); ++i) in >> gf_grad[i];
    ASSERT_TRUE(in) << r.output.substr(0, 500);
    EXPECT_NEAR(energy / gf_energy, 1.0, 1e-9) << "trial " << trial;
    EXPECT_LT((grad - gf_grad).norm() / gf_grad.norm(), 1e-9) << "trial " << trial;
    RecordProperty("inverted_tets_" + std::to_string(trial), stats.num_inverted);
  }
}

}  // namespace
}  // namespace resectar::fem
