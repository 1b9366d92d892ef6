#include <cmath>
#include <set>

#include <Eigen/Geometry>

#include <gtest/gtest.h>

#include "core/geometry/rasterizer.h"
#include "core/geometry/shapes.h"

namespace resectar::geometry {
namespace {

PinholeCamera Camera() {
  PinholeCamera c;
  c.width = 320;
  c.height = 240;
  c.fx = c.fy = 300.0;
  c.cx = 159.5;
  c.cy = 119.5;
  return c;
}

TriMesh Square(double half, double z) {  // two triangles sharing the diagonal (−h,−h)-(h,h)
  TriMesh m;
  m.V.resize(4, 3);
  m.V << -half, -half, z, half, -half, z, half, half, z, -half, half, z;
  m.F.resize(2, 3);
  m.F << 0, 1, 2, 0, 2, 3;
  return m;
}

TEST(Rasterizer, PlanarDepthIsExactAndSharedEdgesAreFilledOnce) {
  const PinholeCamera cam = Camera();
  // The square projects to ±30 px around the principal point; its diagonal runs through pixel
  // centres (cx + k, cy + k).
  const TriMesh sq = Square(10.0, 100.0);
  RenderBuffers both, first, second;
  Rasterize(sq, Eigen::Isometry3d::Identity(), cam, &both);
  TriMesh a = sq, b = sq;
  a.F = sq.F.topRows(1);
  b.F = sq.F.bottomRows(1);
  Rasterize(a, Eigen::Isometry3d::Identity(), cam, &first);
  Rasterize(b, Eigen::Isometry3d::Identity(), cam, &second);
  int covered = 0;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      EXPECT_FALSE(first.covered(x, y) && second.covered(x, y)) << x << "," << y;
      EXPECT_EQ(both.covered(x, y), first.covered(x, y) || second.covered(x, y));
      if (both.covered(x, y)) {
        ++covered;
        EXPECT_NEAR(both.depth[both.index(x, y)], 100.0, 1e-4);
      }
    }
  // Pixel centres in [cx − 30, cx + 30]: 60 per row and column (x = 129.5 .. 189.5 never hit a
  // centre, so the count is exact whatever the rule on the outer edges).
  EXPECT_EQ(covered, 60 * 60);
}

TEST(Rasterizer, PerspectiveCorrectSurfacePointsOnATiltedPlane) {
  const PinholeCamera cam = Camera();
  TriMesh tri;
  tri.V.resize(3, 3);
  tri.V << -40, -30, 80, 50, -20, 160, -10, 40, 120;
  tri.F.resize(1, 3);
  tri.F << 0, 1, 2;
  RenderBuffers b;
  Rasterize(tri, Eigen::Isometry3d::Identity(), cam, &b);
  const Eigen::Vector3d n = (tri.V.row(1) - tri.V.row(0)).cross(tri.V.row(2) - tri.V.row(0)).transpose();
  const Eigen::Vector3d p0 = tri.V.row(0).transpose();
  int checked = 0;
  for (int y = 0; y < cam.height; y += 3)
    for (int x = 0; x < cam.width; x += 3) {
      if (!b.covered(x, y)) continue;
      // The ray through the pixel centre meets the plane at t·d.
      const Eigen::Vector3d d((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
      const double t = n.dot(p0) / n.dot(d);
      const Eigen::Vector3d exact = t * d;
      const Eigen::Vector3d p = SurfacePoint(tri, b, x, y);
      EXPECT_LT((p - exact).norm(), 1e-4 * exact.norm()) << x << "," << y;
      EXPECT_NEAR(b.depth[b.index(x, y)], exact.z(), 1e-4 * exact.z());
      ++checked;
    }
  EXPECT_GT(checked, 100);
}

TEST(Rasterizer, SphereDepthSilhouetteAndIds) {
  const PinholeCamera cam = Camera();
  const double r = 20.0, dist = 120.0;
  const TriMesh sphere = MakeIcosphere(5, r);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(5.0, -3.0, dist);
  RenderBuffers b;
  Rasterize(sphere, pose, cam, &b);
  // Surface points under pixels lie on the sphere, at the rendered depth, facing the camera.
  int covered = 0;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      if (!b.covered(x, y)) continue;
      ++covered;
      const Eigen::Vector3d p = SurfacePoint(sphere, b, x, y);
      EXPECT_NEAR(p.norm(), r, 0.01);  // icosphere level 5: chord error < 0.006 mm at r = 20
      const Eigen::Vector3d pc = pose * p;
      EXPECT_NEAR(pc.z(), b.depth[b.index(x, y)], 1e-3);
      EXPECT_LT((pc - pose.translation()).dot(pc), 1e-6);  // the near half: normal faces the camera
    }
  // The silhouette is the circle of angular radius asin(r / |c|) around the centre's direction.
  const Eigen::Vector3d c = pose.translation();
  const double alpha = std::asin(r / c.norm());
  const auto boundary = SilhouetteBoundary(b);
  ASSERT_GT(boundary.size(), 100u);
  for (const auto& px : boundary) {
    const Eigen::Vector3d ray = Eigen::Vector3d((px.x() - cam.cx) / cam.fx, (px.y() - cam.cy) / cam.fy, 1).normalized();
    const double angle = std::acos(ray.dot(c.normalized()));
    // Within a pixel of the exact cone (a pixel spans ~1/300 rad).
    EXPECT_NEAR(angle, alpha, 1.5 / cam.fx) << px.transpose();
  }
  // The covered area: the projected ellipse-like disc, ≈ π (f tan α)² at the centre.
  const double expected_area = M_PI * std::pow(cam.fx * std::tan(alpha), 2);
  EXPECT_NEAR(covered / expected_area, 1.0, 0.03);
}

// A rotated cube: every covered pixel's depth is the exact ray-box entry (slab method), and
// every pixel whose ray meets the box is covered.
TEST(Rasterizer, RotatedCubeMatchesRayBoxIntersection) {
  const PinholeCamera cam = Camera();
  TriMesh cube;
  cube.V.resize(8, 3);
  for (int c = 0; c < 8; ++c) cube.V.row(c) << ((c & 1) ? 15 : -15), ((c & 2) ? 15 : -15), ((c & 4) ? 15 : -15);
  cube.F.resize(12, 3);
  cube.F << 0, 2, 1, 1, 2, 3, 4, 5, 6, 5, 7, 6, 0, 1, 4, 1, 5, 4, 2, 6, 3, 3, 6, 7, 0, 4, 2, 2, 4, 6,
      1, 3, 5, 3, 7, 5;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = (Eigen::AngleAxisd(0.6, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(0.8, Eigen::Vector3d::UnitY())).toRotationMatrix();
  pose.translation() = Eigen::Vector3d(0, 0, 110);
  RenderBuffers b;
  Rasterize(cube, pose, cam, &b);
  const Eigen::Isometry3d model_from_camera = pose.inverse();
  int hits = 0, mismatches = 0;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const Eigen::Vector3d d((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
      const Eigen::Vector3d o = model_from_camera.translation(), dm = model_from_camera.linear() * d;
      double t0 = -1e300, t1 = 1e300;
      for (int a = 0; a < 3; ++a) {
        const double ta = (-15 - o[a]) / dm[a], tb = (15 - o[a]) / dm[a];
        t0 = std::max(t0, std::min(ta, tb));
        t1 = std::min(t1, std::max(ta, tb));
      }
      const bool hit = t0 < t1;
      // Rays grazing an edge within 1e-9 can go either way; count only clear cases.
      if (hit && t1 - t0 > 1e-6) {
        ++hits;
        if (!b.covered(x, y)) { ++mismatches; continue; }
        EXPECT_NEAR(b.depth[b.index(x, y)], t0 * d.z(), 1e-4) << x << "," << y;
      } else if (!hit && b.covered(x, y)) {
        ++mismatches;
      }
    }
  EXPECT_GT(hits, 1000);
  EXPECT_EQ(mismatches, 0);
}

TEST(Rasterizer, NearPlaneAndOffscreen) {
  const PinholeCamera cam = Camera();
  RenderBuffers b;
  Rasterize(Square(10.0, 0.5), Eigen::Isometry3d::Identity(), cam, &b);  // closer than 1 mm
  EXPECT_EQ(b.skipped_near, 2);
  Rasterize(Square(10.0, -50.0), Eigen::Isometry3d::Identity(), cam, &b);  // behind: silently
  EXPECT_EQ(b.skipped_near, 0);
  EXPECT_TRUE(SilhouetteBoundary(b).empty());
}

TEST(FirstHit, TheNearSideOfASphere) {
  const TriMesh sphere = MakeIcosphere(5, 20.0);
  Eigen::Vector3d hit;
  ASSERT_TRUE(FirstHit(sphere, {0, 0, -100}, {0, 0, 0}, &hit));
  // The near pole, within the tessellation's sagitta (< 0.02 mm at this subdivision).
  EXPECT_NEAR(hit.z(), -20.0, 0.05);
  EXPECT_NEAR(hit.head<2>().norm(), 0.0, 1e-6);
  // An oblique ray meets the sphere where the line-sphere intersection says.
  const Eigen::Vector3d eye(60, 0, -80), target(0, 5, 0);
  ASSERT_TRUE(FirstHit(sphere, eye, target, &hit));
  const Eigen::Vector3d d = (target - eye).normalized();
  const double b = eye.dot(d), c = eye.squaredNorm() - 400.0;
  const Eigen::Vector3d expected = eye + (-b - std::sqrt(b * b - c)) * d;
  EXPECT_LT((hit - expected).norm(), 0.1);
  // A ray beside it misses.
  EXPECT_FALSE(FirstHit(sphere, {50, 0, -100}, {50, 0, 0}, &hit));
}

}  // namespace
}  // namespace resectar::geometry
