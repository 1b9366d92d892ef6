// Shaded images from the rasterizer's buffers, as a laparoscope sees tissue: the light sits at
// the camera (Lambert diffuse with inverse-square fall-off, Blinn-Phong specular highlights
// that move with the camera), vignetting, and the lens distortion of the calibration applied
// to the final image. Used by the phantom generator (synthetic videos) and for overlays.
#pragma once

#include <functional>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/geometry/rasterizer.h"

namespace resectar::geometry {

struct ShadingOptions {
  double ambient = 0.08;             // fraction of albedo lit without the scope's light
  double specular = 0.35;            // specular strength (wet tissue)
  double shininess = 40.0;           // Blinn-Phong exponent
  double reference_distance_mm = 90.0;  // distance at which the light gives full diffuse
  double vignetting = 0.35;          // brightness loss at the image corners (0 = none)
  bool Check() const {
    return ambient >= 0 && specular >= 0 && shininess > 0 && reference_distance_mm > 0 &&
           vignetting >= 0 && vignetting < 1;
  }
};

// Albedo (RGB in [0, 1]) of the surface point on face f with barycentric weights `bary`
// (of the face's vertices 0, 1, 2) at p [mm, model frame]. The weights let a texture follow
// the tissue: interpolate material coordinates of the face's vertices.
using AlbedoFn = std::function<Eigen::Vector3f(int face, const Eigen::Vector3d& bary,
                                               const Eigen::Vector3d& p_model)>;

// Shades the covered pixels of `buffers` (made by Rasterize with the same pose and camera);
// uncovered pixels keep `background` (8-bit BGR, camera size; black when empty). Smooth
// normals from area-weighted vertex normals. Rows are shaded in parallel, so `albedo` must be
// safe to call from several threads. Returns 8-bit BGR.
cv::Mat ShadeImage(const TriMesh& mesh, const Eigen::Isometry3d& camera_from_model,
                   const PinholeCamera& camera, const RenderBuffers& buffers, const AlbedoFn& albedo,
                   const ShadingOptions& options, const cv::Mat& background = cv::Mat());

// Maps images rendered with the ideal pinhole K to the images a lens with OpenCV distortion
// `distortion` (k1 k2 p1 p2 [k3 ...]) records, same K. The map is built once per calibration;
// Apply() resamples bilinearly.
class LensDistortion {
 public:
  LensDistortion(const Eigen::Matrix3d& K, const Eigen::VectorXd& distortion, int width, int height);
  cv::Mat Apply(const cv::Mat& pinhole_image) const;
  // Nearest-neighbour: for images whose values must not blend across edges (depth, labels).
  cv::Mat ApplyNearest(const cv::Mat& pinhole_image) const;

 private:
  cv::Mat map_;  // CV_32FC2: source position in the pinhole image of each output pixel
  bool identity_ = false;
};

// One-off form of LensDistortion.
cv::Mat ApplyLensDistortion(const cv::Mat& pinhole_image, const Eigen::Matrix3d& K,
                            const Eigen::VectorXd& distortion);

}  // namespace resectar::geometry
