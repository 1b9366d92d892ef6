// Structure-from-Motion with the `colmap` executable (core paper §2.3; DESIGN.md §7: Debian's
// COLMAP 3.8, CPU only): feature extraction with the calibrated intrinsics fixed (the keyframes
// are undistorted, so a PINHOLE camera), exhaustive matching for small sets and sequential
// matching for long ones, the incremental mapper with intrinsics refinement off. The model is
// read back with io::ReadColmapModel (which converts COLMAP's pixel centres to OpenCV's) and the
// largest model is kept. COLMAP's output goes to the log line by line; a timeout stops it.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "core/base/progress.h"
#include "core/io/calibration.h"
#include "core/io/colmap_model.h"

namespace resectar::recon {

struct SfmOptions {
  double timeout_s = 900.0;      // per COLMAP step [s]
  int max_image_size = 1280;     // [px] for SIFT
  int max_num_features = 8192;
  // Laparoscopic tissue is low in contrast: a lower SIFT peak threshold than COLMAP's 0.0067
  // finds more features, and the mapper may start from, and add images with, fewer inliers.
  double peak_threshold = 0.004;
  int init_min_num_inliers = 50;     // COLMAP: 100
  int abs_pose_min_num_inliers = 15;  // COLMAP: 30
  double init_min_tri_angle_deg = 8.0;  // COLMAP: 16 (keyframes of a survey are close together)
  int exhaustive_up_to = 40;     // images; sequential matching above
  int threads = 2;
  bool Check() const;
};

struct SfmResult {
  bool ok = false;
  std::string message;                              // why it failed, or a summary
  io::ColmapModel model;                            // the largest model (OpenCV pixel convention)
  std::map<int, Eigen::Isometry3d> camera_from_world;  // posed keyframes, by frame [SfM units]
  std::vector<int> unposed;                         // keyframes without a pose
  int models_found = 0;
  double mean_reprojection_error_px = 0.0;
  std::map<std::string, double> seconds;            // per COLMAP step
};

// Runs COLMAP on the images named by KeyframeImageName(frame) in `image_dir`, with its
// workspace (database, sparse/) in `workspace` (created; an older one is replaced). `log_line`
// receives COLMAP's output. Throws base::ExternalProgramError when colmap is not installed
// (naming the Debian package), base::CancelledError; COLMAP failing or finding no model is a
// result with ok == false.
SfmResult RunColmapSfm(const std::filesystem::path& workspace, const std::filesystem::path& image_dir,
                       const io::CameraIntrinsics& camera, const std::vector<int>& frames,
                       const SfmOptions& options, const base::Progress& progress = base::Progress(),
                       const std::function<void(const std::string&)>& log_line = {});

}  // namespace resectar::recon
