#include "core/phantom/stereo_scene.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/geometry/rasterizer.h"
#include "core/geometry/shading.h"
#include "core/phantom/noise.h"

namespace resectar::phantom {
namespace {

// The tissue's colour at p (mm): the organ texture's ingredients evaluated directly — colour
// variation, ~1 mm capsule spots and a vessel network (ridged noise).
Eigen::Vector3f TissueAlbedo(const Eigen::Vector3d& p, std::uint32_t seed) {
  const Eigen::Vector3d q(p.x(), p.y(), 0.0);
  const double variation = FractalNoise(q / 9.0, seed + 1, 3);
  const double speckle = FractalNoise(q / 0.6, seed + 2, 2);
  const double r1 = std::abs(FractalNoise(q / 7.0, seed + 3, 3)) / 0.035;
  const double r2 = std::abs(FractalNoise(q / 3.0, seed + 4, 2)) / 0.03;
  const double vessel = std::max(std::exp(-r1 * r1), 0.6 * std::exp(-r2 * r2));
  Eigen::Vector3f c(0.62f, 0.17f, 0.15f);
  c *= static_cast<float>(0.82 + 0.30 * variation + 0.12 * speckle);
  const Cell spots = CellNoise(q.x() / 1.3, q.y() / 1.3, seed + 5);
  c *= static_cast<float>(1.0 + 0.32 * std::exp(-std::pow(spots.f1 / 0.28, 2)) * spots.value);
  const Eigen::Vector3f vessel_colour(0.28f, 0.04f, 0.16f);
  c = c * static_cast<float>(1 - 0.85 * vessel) + vessel_colour * static_cast<float>(0.85 * vessel);
  return c.cwiseMax(0.0f).cwiseMin(1.0f);
}

}  // namespace

StereoScene RenderStereoScene(const StereoSceneOptions& o) {
  if (o.width < 32 || o.height < 32 || !(o.fx > 0) || !(o.pixel_aspect > 0) || !(o.baseline_mm > 0) ||
      !(o.distance_mm > o.relief_mm + 5)) {
    throw base::InputError("stereo scene: bad options");
  }
  StereoScene s;
  io::CameraIntrinsics left;
  left.width = o.width;
  left.height = o.height;
  left.K << o.fx, 0, (o.width - 1) / 2.0, 0, o.fx * o.pixel_aspect, (o.height - 1) / 2.0, 0, 0, 1;
  left.distortion = Eigen::VectorXd::Zero(5);
  left.distortion[0] = o.k1;
  left.distortion[1] = o.k2;
  if (o.distortion.size() > 0) left.distortion = o.distortion;
  io::CameraIntrinsics right = left;
  right.K(0, 2) += o.right_cx_offset_px;
  io::StereoExtrinsics ext;
  ext.right_from_left_R = Eigen::AngleAxisd(0.01, Eigen::Vector3d::UnitY()).toRotationMatrix();  // slightly convergent
  ext.right_from_left_t = Eigen::Vector3d(-o.baseline_mm, 0.0, 0.0);
  s.calibration.left = left;
  s.calibration.right = right;
  s.calibration.stereo = ext;

  // The sheet: a grid in the left camera frame, wider than the view (distortion widens it).
  const double tilt = o.tilt_deg * M_PI / 180.0;
  const double far = o.distance_mm + o.relief_mm + std::abs(std::tan(tilt)) * o.distance_mm;
  // The same sheet for every pose (a grid that changed with the pose would change the surface):
  // room for moves of up to 30 mm and turns of up to 0.3 rad.
  const double moved = 30.0 + 0.3 * far;
  const double hx = 0.75 * o.width / o.fx * far + o.baseline_mm + moved,
               hy = 0.75 * o.height / (o.fx * o.pixel_aspect) * far + moved;
  const int nx = 241, ny = 181;
  geometry::TriMesh& m = s.surface;
  m.V.resize(nx * ny, 3);
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const double x = -hx + 2 * hx * i / (nx - 1), y = -hy + 2 * hy * j / (ny - 1);
      const double fold = FractalNoise(Eigen::Vector3d(x / 14.0, y / 14.0, 0.5), o.seed + 11, 3);
      const double z = o.distance_mm + y * std::tan(tilt) + 0.5 * o.relief_mm * fold;
      m.V.row(j * nx + i) << x, y, z;
    }
  m.F.resize(2 * (nx - 1) * (ny - 1), 3);
  int f = 0;
  for (int j = 0; j + 1 < ny; ++j)
    for (int i = 0; i + 1 < nx; ++i) {
      const int a = j * nx + i, b = a + 1, c = a + nx, d = c + 1;
      m.F.row(f++) << a, c, b;  // counter-clockwise seen from the camera (−z)
      m.F.row(f++) << b, c, d;
    }
  geometry::ShadingOptions shading;
  shading.specular = o.specular;
  shading.vignetting = o.vignetting;
  shading.ambient = o.ambient;
  shading.reference_distance_mm = o.distance_mm;
  const std::uint32_t seed = o.seed;
  const geometry::AlbedoFn albedo = [seed](int, const Eigen::Vector3d&, const Eigen::Vector3d& p) {
    return TissueAlbedo(p, seed);
  };
  cv::RNG rng(o.seed * 7919u + 3u);
  auto render = [&](const io::CameraIntrinsics& cam, const Eigen::Isometry3d& camera_from_model, cv::Mat* depth) {
    const geometry::PinholeCamera pin = io::ToPinhole(cam);
    geometry::RenderBuffers buffers;
    geometry::Rasterize(m, camera_from_model, pin, &buffers);
    const geometry::LensDistortion lens(cam.K, cam.distortion, cam.width, cam.height);
    cv::Mat image = lens.Apply(geometry::ShadeImage(m, camera_from_model, pin, buffers, albedo, shading));
    if (o.noise_sigma > 0) {
      cv::Mat noise(image.size(), CV_16SC3);
      rng.fill(noise, cv::RNG::NORMAL, 0.0, o.noise_sigma);
      cv::Mat wide;
      image.convertTo(wide, CV_16SC3);
      wide += noise;
      wide.convertTo(image, CV_8UC3);
    }
    if (depth) {
      cv::Mat z(cam.height, cam.width, CV_32F);
      for (int y = 0; y < cam.height; ++y)
        for (int x = 0; x < cam.width; ++x) {
          const float v = buffers.depth[buffers.index(x, y)];
          z.at<float>(y, x) = std::isfinite(v) ? v : 0.0f;
        }
      *depth = lens.Apply(z);
    }
    return image;
  };
  s.left = render(left, o.left_from_default, &s.depth);
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  right_from_left.linear() = ext.right_from_left_R;
  right_from_left.translation() = ext.right_from_left_t;
  s.right = render(right, right_from_left * o.left_from_default, nullptr);
  return s;
}

}  // namespace resectar::phantom
