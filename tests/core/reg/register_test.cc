// The registration on a synthetic scene with exact ground truth (DESIGN.md §6): a kidney-like
// organ with a tumour, a grid FEM, four keyframes around it, the cloud sampled from the
// visible truth surface in SfM units, contours from the truth silhouettes. The truth
// deformation is a smooth field on the FEM nodes, so the model can represent it exactly.
// Errors are measured as a surgeon would see them: tumour centroids in keyframe 0's camera
// frame under the estimated (R_0, s·t_0) against the truth.
#include "core/reg/register.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/geometry/rasterizer.h"
#include "core/geometry/shapes.h"
#include "core/geometry/surface_repair.h"
#include "fem/grid_model.h"
#include "fem/stvk.h"

namespace resectar::reg {
namespace {

constexpr double kScale = 14.0;  // true mm per SfM unit

Eigen::Matrix3d Laparoscope() {
  Eigen::Matrix3d K;
  K << 914, 0, 640, 0, 914, 360, 0, 0, 1;
  return K;
}

geometry::PinholeCamera Camera() { return geometry::PinholeCamera::FromK(Laparoscope(), 1280, 720); }

EmbeddedSurface Embed(const fem::GridModel& grid, const geometry::TriMesh& mesh) {
  EmbeddedSurface s;
  s.rest = mesh;
  s.W = fem::EmbedTrilinear(grid, mesh.V).W;
  return s;
}

struct Scene {
  RegistrationModel model;
  Eigen::MatrixX3d truth_nodes;  // reference frame [mm]
  std::vector<Eigen::Isometry3d> camera_from_reference;  // true [mm]
  RegistrationInput input;
  Eigen::Isometry3d reference_from_model = Eigen::Isometry3d::Identity();  // true rigid part

  // dent_mm: depth of a Gaussian indentation over the tumour (0: rigid scene).
  explicit Scene(double dent_mm) {
    const geometry::TriMesh organ = geometry::MakeKidneyBean({55.0, 30.0, 22.5}, 3);
    const geometry::TriMesh tumour = geometry::MakeIcosphere(2, 5.0, Eigen::Vector3d(10.0, 5.0, 13.0));
    const geometry::SurfaceQuery q(organ);
    const fem::GridModel grid = fem::BuildGridModel(
        organ.V.colwise().minCoeff().transpose(), organ.V.colwise().maxCoeff().transpose(), 8.0,
        [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) { return q.BoxTouchesSurface(a, b) || q.Inside(0.5 * (a + b)); });
    model.organ_type = "kidney";
    model.rest_nodes = grid.V;
    model.tets = grid.T;
    model.stvk = std::make_unique<fem::StvkModel>(grid.V, grid.T, Eigen::VectorXd::Constant(grid.T.rows(), 7.0),
                                                  Eigen::VectorXd::Constant(grid.T.rows(), 0.43));
    model.organ = Embed(grid, organ);
    model.tumours.push_back(Embed(grid, tumour));
    // The truth: the dent pushes the top (+z) surface over the tumour down, decaying with depth.
    reference_from_model.linear() = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1.0, 0.3).normalized()).toRotationMatrix();
    reference_from_model.translation() = Eigen::Vector3d(20.0, -10.0, 40.0);
    truth_nodes.resize(grid.V.rows(), 3);
    const Eigen::Vector3d dent_centre(10.0, 5.0, 22.5);
    for (Eigen::Index k = 0; k < grid.V.rows(); ++k) {
      Eigen::Vector3d p = grid.V.row(k).transpose();
      const double across = (p - dent_centre).head<2>().squaredNorm();
      const double depth = std::max(0.0, dent_centre.z() - p.z());
      p.z() -= dent_mm * std::exp(-across / (2 * 15.0 * 15.0)) * std::exp(-depth / 30.0);
      truth_nodes.row(k) = (reference_from_model * p).transpose();
    }
    // Keyframes around the top of the organ, 130 mm away.
    const Eigen::Vector3d target = reference_from_model * Eigen::Vector3d(0, 0, 0);
    const Eigen::Vector3d up = reference_from_model.linear() * Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d side = reference_from_model.linear() * Eigen::Vector3d::UnitX();
    const Eigen::Vector3d across = reference_from_model.linear() * Eigen::Vector3d::UnitY();
    for (const auto& [a, b] : std::vector<std::pair<double, double>>{{0.0, 0.0}, {0.35, 0.0}, {-0.35, 0.1}, {0.1, 0.4}}) {
      const Eigen::Vector3d eye = target + 130.0 * (std::cos(a) * std::cos(b) * up + std::sin(a) * side + std::sin(b) * across);
      camera_from_reference.push_back(geometry::CameraLookingAt(eye, target, 0.0, side));
    }
    // Cloud (every 8th pixel of each keyframe's truth render), SfM units, with normals.
    geometry::TriMesh truth_organ = model.organ.rest;
    truth_organ.V = model.organ.Deformed(truth_nodes);
    const Eigen::MatrixX3d vn = geometry::VertexNormals(truth_organ);
    std::vector<Eigen::Vector3d> pts, nrm;
    std::mt19937 rng(3);
    std::normal_distribution<double> noise(0.0, 0.15);
    for (std::size_t i = 0; i < camera_from_reference.size(); ++i) {
      geometry::RenderBuffers b;
      geometry::RasterOptions ro;
      ro.cull_back_faces = true;
      geometry::Rasterize(truth_organ, camera_from_reference[i], Camera(), &b, ro);
      for (int y = 0; y < b.height; y += 8)
        for (int x = 0; x < b.width; x += 8) {
          if (!b.covered(x, y)) continue;
          const std::size_t k = b.index(x, y);
          const int f = b.face[k];
          const Eigen::Vector3d bary(1.0 - b.bary[2 * k] - b.bary[2 * k + 1], b.bary[2 * k], b.bary[2 * k + 1]);
          Eigen::Vector3d p = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
          for (int j = 0; j < 3; ++j) {
            p += bary[j] * truth_organ.V.row(truth_organ.F(f, j)).transpose();
            n += bary[j] * vn.row(truth_organ.F(f, j)).transpose();
          }
          p += noise(rng) * n.normalized();
          pts.push_back(p / kScale);
          nrm.push_back(n.normalized());
        }
      ContourView v;
      v.frame = static_cast<int>(i);
      v.camera_from_world = camera_from_reference[i];
      v.camera_from_world.translation() /= kScale;
      io::Polyline2d fragment;
      for (const Eigen::Vector2i& p : geometry::SilhouetteBoundary(b)) {
        if (p.x() > 2 && p.y() > 2 && p.x() < b.width - 3 && p.y() < b.height - 3) fragment.emplace_back(p.x(), p.y());
      }
      v.fragments.push_back(fragment);
      input.views.push_back(v);
    }
    input.cloud.points.resize(static_cast<Eigen::Index>(pts.size()), 3);
    input.cloud.normals.resize(static_cast<Eigen::Index>(pts.size()), 3);
    for (std::size_t i = 0; i < pts.size(); ++i) {
      input.cloud.points.row(i) = pts[i].transpose();
      input.cloud.normals.row(i) = nrm[i].transpose();
    }
    input.K = Laparoscope();
    input.width = 1280;
    input.height = 720;
    // The initialisation: a few degrees and millimetres off, s 5 % off.
    Eigen::Isometry3d off = Eigen::Isometry3d::Identity();
    off.linear() = Eigen::AngleAxisd(0.05, Eigen::Vector3d(1, 0.5, 0).normalized()).toRotationMatrix();
    off.translation() = Eigen::Vector3d(2.0, -2.5, 1.5);
    input.reference_from_model = off * reference_from_model;
    input.initial_scale = kScale * 1.05;
  }

  // Tumour centroid error in keyframe 0's camera [mm].
  double TumourError(const RegistrationState& st) const {
    const Eigen::Vector3d est = model.tumours[0].Deformed(st.nodes).colwise().mean().transpose();
    const Eigen::Vector3d truth = model.tumours[0].Deformed(truth_nodes).colwise().mean().transpose();
    Eigen::Isometry3d est_pose = input.views[0].camera_from_world;
    est_pose.translation() *= st.scale;
    return (est_pose * est - camera_from_reference[0] * truth).norm();
  }
};

RegisterOptions Fast() {
  RegisterOptions o;
  o.max_points = 3000;
  return o;
}

RegistrationPreset Preset() {
  RegistrationPreset p;
  p.lambda_internal = 1e-4;
  return p;
}

TEST(Register, RigidBaselineRecoversPoseAndScaleOfAnUndeformedOrgan) {
  const Scene scene(0.0);
  RegisterOptions o = Fast();
  o.deformable = false;
  const RegisterResult r = Register(scene.model, scene.input, Preset(), o);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_NEAR(r.rigid.scale / kScale, 1.0, 0.005);          // 0.5 %
  EXPECT_LT(scene.TumourError(r.rigid), 0.6);                // mm, from 4–7 mm at the start
  EXPECT_LT(r.rigid.residuals.point_median_mm, 0.3);         // the cloud's noise is 0.15 mm
  EXPECT_LT(r.rigid.residuals.contour_median_px, 1.5);
}

TEST(Register, DeformableRegistrationFollowsADentThatTheRigidBaselineCannot) {
  const Scene scene(7.0);
  const RegisterResult r = Register(scene.model, scene.input, Preset(), Fast());
  ASSERT_TRUE(r.ok) << r.message;
  const double rigid = scene.TumourError(r.rigid), deformable = scene.TumourError(r.deformable);
  EXPECT_LT(deformable, 1.5) << "rigid " << rigid;
  EXPECT_LT(deformable, 0.6 * rigid);
  EXPECT_LT(r.deformable.residuals.point_median_mm, 0.35);
  EXPECT_EQ(r.deformable.inverted_tets, 0);
  // The stiff-to-flexible schedule: λ_internal halves level by level to its final value.
  double first = 0.0, last = 0.0;
  for (const auto& it : r.log) {
    if (it.stage == "rigid") continue;
    if (first == 0.0) first = it.lambda_internal;
    last = it.lambda_internal;
  }
  EXPECT_DOUBLE_EQ(first / last, std::ldexp(1.0, RegisterOptions{}.levels - 1));
}

TEST(Register, EachDataTermAloneRegistersTheUndeformedOrgan) {
  const Scene scene(0.0);
  for (const Terms terms : {Terms::kPoints, Terms::kContours}) {
    RegisterOptions o = Fast();
    o.terms = terms;
    const RegisterResult r = Register(scene.model, scene.input, Preset(), o);
    ASSERT_TRUE(r.ok) << ToString(terms) << ": " << r.message;
    EXPECT_LT(scene.TumourError(r.deformable), 2.0) << ToString(terms);
  }
}

TEST(Register, ReportsFailureWithoutOverlapOrAtTenTimesTheScale) {
  {
    // A cloud that is not the organ (a flat sheet beside it, as a lasso around the wrong
    // structure gives) and no contours: nothing the organ can fit.
    Scene scene(0.0);
    const Eigen::Vector3d centre = scene.reference_from_model.translation() / kScale;
    const Eigen::Matrix3d R = scene.reference_from_model.linear();
    for (Eigen::Index i = 0; i < scene.input.cloud.points.rows(); ++i) {
      const double u = (i % 60) - 30.0, v = (i / 60 % 60) - 30.0;
      scene.input.cloud.points.row(i) = (centre + R * Eigen::Vector3d(2.0 * u, 2.0 * v, 80.0) / kScale).transpose();
      scene.input.cloud.normals.row(i) = (R * Eigen::Vector3d::UnitZ()).transpose();
    }
    RegisterOptions o = Fast();
    o.terms = Terms::kPoints;
    const RegisterResult r = Register(scene.model, scene.input, Preset(), o);
    EXPECT_FALSE(r.ok);
    EXPECT_FALSE(r.message.empty());
  }
  {
    Scene scene(0.0);
    scene.input.initial_scale = 10.0 * kScale;
    scene.input.scale_fixed = true;  // e.g. a wrong stereo calibration
    const RegisterResult r = Register(scene.model, scene.input, Preset(), Fast());
    EXPECT_FALSE(r.ok);
    EXPECT_NE(r.message.find("fail"), std::string::npos) << r.message;
  }
}

}  // namespace
}  // namespace resectar::reg

namespace resectar::reg {
namespace {

// The multi-start: from a start turned 150° about the view axis (a wrong minimum for the
// rigid stage) with the near-true pose among the alternatives, the score picks the
// alternative and the registration is as good as from a good start; without the multi-start
// the turned start stays wrong.
TEST(Register, TheMultiStartChoosesTheStartWithTheLowestScore) {
  Scene scene(0.0);
  const Eigen::Isometry3d good = scene.input.reference_from_model;
  const Eigen::Vector3d c = (good * scene.model.rest_nodes.transpose()).transpose().colwise().mean().transpose();
  Eigen::Isometry3d turn = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d axis = scene.input.views[0].camera_from_world.linear().transpose() * Eigen::Vector3d::UnitZ();
  turn.linear() = Eigen::AngleAxisd(150.0 * M_PI / 180.0, axis).toRotationMatrix();
  turn.translation() = c - turn.linear() * c;
  scene.input.reference_from_model = turn * good;
  scene.input.starts = {{"good", good, 1.0}};
  RegisterOptions o = Fast();
  o.deformable = false;
  const RegisterResult r = Register(scene.model, scene.input, Preset(), o);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.chosen_start, "good");
  ASSERT_EQ(r.start_scores.size(), 2u);
  EXPECT_LT(r.start_scores[1].second, r.start_scores[0].second);
  EXPECT_LT(scene.TumourError(r.rigid), 0.6);
  o.multi_start = false;
  const RegisterResult single = Register(scene.model, scene.input, Preset(), o);
  EXPECT_EQ(single.chosen_start, "pnp");
  EXPECT_GT(single.ok ? scene.TumourError(single.rigid) : 1e9, 3.0);
}

}  // namespace
}  // namespace resectar::reg
