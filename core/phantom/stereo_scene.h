// A stereo view of textured tissue with its true depth (issue 19): a wavy tissue sheet
// (fractal height, lobule texture, wet specular highlights) filling the view of a calibrated
// stereo laparoscope, rendered in both eyes through the camera's lens distortion with sensor
// noise, and the true left-camera depth per raw left pixel. For the stereo depth tests and
// benchmarks, where a whole phantom case would be slow and hide the matcher's own error.
#pragma once

#include <cstdint>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/geometry/tri_mesh.h"
#include "core/io/calibration.h"

namespace resectar::phantom {

struct StereoSceneOptions {
  int width = 640, height = 360;     // per eye [px]
  double fx = 560.0;                 // [px]; fy = fx · pixel_aspect
  double pixel_aspect = 1.0;         // fy / fx (0.5: an interlaced camera's field)
  double baseline_mm = 5.0;
  double right_cx_offset_px = 0.0;   // the right eye's principal point minus the left's (x)
  double k1 = -0.12, k2 = 0.05;      // radial distortion of both eyes …
  Eigen::VectorXd distortion;        // … or any OpenCV model (4, 5, 8, 12, 14) when not empty
  double distance_mm = 70.0;         // the sheet's mean distance along the view axis
  double relief_mm = 6.0;            // peak-to-peak height of its folds
  double tilt_deg = 20.0;            // the sheet's tilt about the camera's x axis
  double specular = 0.35;            // highlight strength (0: matte)
  double vignetting = 0.35;          // brightness loss at the image corners
  double ambient = 0.08;             // fraction lit without the scope's light (1: flat lighting)
  double noise_sigma = 2.0;          // sensor noise [grey levels]
  std::uint32_t seed = 1;
  // The left camera's pose relative to the default view (the sheet stays where it is), for
  // sequences; the sheet is the same for every pose, wide enough for moves of up to 30 mm and
  // turns of up to 0.3 rad.
  Eigen::Isometry3d left_from_default = Eigen::Isometry3d::Identity();
};

struct StereoScene {
  cv::Mat left, right;               // 8-bit BGR, as the cameras record them (distorted)
  cv::Mat depth;                     // CV_32F true left-camera z [mm] per raw left pixel, 0 where none
  io::Calibration calibration;       // the true calibration (right from left, mm)
  geometry::TriMesh surface;         // the sheet in the default left camera frame [mm]
};

StereoScene RenderStereoScene(const StereoSceneOptions& options);

}  // namespace resectar::phantom
