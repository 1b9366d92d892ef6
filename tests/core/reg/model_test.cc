// The model package as the registration reads it: the embedding reproduces the rest surfaces,
// and a surface point's node combination is the barycentric blend of its vertices'.
#include "core/reg/model.h"

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/prep/prepare.h"
#include "tests/test_util.h"

namespace resectar::reg {
namespace {

namespace fs = std::filesystem;

TEST(RegistrationModel, LoadsThePreparedSampleAndItsEmbedding) {
  test::TempDir dir;
  const fs::path sample = fs::path(RESECTAR_TEST_SOURCE_DIR) / ".." / "sample_cases" / "kidney";
  fs::copy(sample, dir / "case", fs::copy_options::recursive);
  EXPECT_THROW(LoadRegistrationModel(dir / "case"), base::InputError);  // not prepared yet
  ASSERT_TRUE(prep::RunPrepare(dir / "case", {}).ok);
  const RegistrationModel m = LoadRegistrationModel(dir / "case");
  ASSERT_GT(m.stvk->num_tets(), 100);
  EXPECT_EQ(m.tumours.size(), 2u);
  EXPECT_EQ(m.margins.size(), 2u);
  // At rest, W · nodes gives back the surfaces (trilinear interpolation reproduces positions).
  EXPECT_LT((m.organ.Deformed(m.rest_nodes) - m.organ.rest.V).cwiseAbs().maxCoeff(), 1e-6);
  for (const auto& t : m.tumours) EXPECT_LT((t.Deformed(m.rest_nodes) - t.rest.V).cwiseAbs().maxCoeff(), 1e-6);
  // A point inside face 10 as a node combination.
  const Eigen::Vector3d bary(0.2, 0.3, 0.5);
  const NodeCombination c = m.organ.Combination(10, bary);
  double sum = 0;
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < c.nodes.size(); ++k) {
    sum += c.weights[k];
    p += c.weights[k] * m.rest_nodes.row(c.nodes[k]).transpose();
  }
  EXPECT_NEAR(sum, 1.0, 1e-9);
  Eigen::Vector3d expected = Eigen::Vector3d::Zero();
  for (int k = 0; k < 3; ++k) expected += bary[k] * m.organ.rest.V.row(m.organ.rest.F(10, k)).transpose();
  EXPECT_LT((p - expected).norm(), 1e-6);
  // StVK of the rest state is zero.
  EXPECT_NEAR(m.stvk->Energy(m.rest_nodes), 0.0, 1e-12);
}

}  // namespace
}  // namespace resectar::reg
