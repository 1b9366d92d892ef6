// A region of interest tracked in both eyes of a calibrated stereo laparoscope, and its point of
// interest in 3D (issue 19 item 3; seed 001 §2.3.4 and §3.1.2): each eye runs its own
// thin-plate-spline ESM/SCV tracker (roi_tracker.h) on the same reference grid, so a point x of
// the region lies at w_left(x) and w_right(x), and the point of interest is triangulated from the
// two.
//
// Initialisation (ours; the seed matched SURF features across the eyes): the region's depth from
// the project's stereo module (recon/stereo_depth.h, census + refinement inside the region), each
// left control point carried along its ray to the median depth around it (the region's median
// where it has none) and projected into the right eye, then refined by ESM of the left template
// in the right image.
//
// The deformation alarm: when the warp's non-affine part (NonAffineRms of the control points
// against the reference, in either eye) exceeds a fraction of the region's side, the tissue is
// bending under the region and the rigid tracking of the organ (tracker.h) no longer holds.
//
// Frames: points in the UNRECTIFIED left camera frame of the calibration [mm]; pixels raw
// (distorted), as the cameras record them.
#pragma once

#include <limits>
#include <memory>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/io/calibration.h"
#include "core/track/roi_tracker.h"

namespace resectar::track {

struct StereoRoiOptions {
  RoiTrackerOptions eye;              // each eye's tracker (size, control points, …)
  // Alarm above this non-affine RMS / region side. Measured: rigid camera motion over the stereo
  // phantom's organ (perspective alone) reaches 0.013 (4 control points) and 0.011 (9); a 10 px
  // bump under an 80 px region gives 0.029 with 9 control points but only 0.005 with 4, whose
  // single non-affine degree of freedom per axis a bump inside the grid hardly moves: choose 9
  // or more control points when the alarm matters (roi_tracker_test.cc).
  double alarm_non_affine = 0.02;
  double max_epipolar_px = 3.0;       // a triangulation whose rays miss by more is not used
  // The control points triangulated from the two eyes must keep their 3D distances to within
  // this RMS relative change of the reference's: an eye that slid along the epipolar line (which
  // no ray gap shows) changes every depth, and so the patch's size.
  double max_patch_strain = 0.08;
  double z_min_mm = 15.0, z_max_mm = 250.0;  // depth range of the initialisation
  bool Check(std::string* why = nullptr) const;
};

struct StereoRoiFrame {
  RoiFrame left, right;
  bool poi_valid = false;             // both eyes tracked and the rays meet
  Eigen::Vector3d poi_mm = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  Eigen::Vector2d poi_left_px = Eigen::Vector2d::Zero(), poi_right_px = Eigen::Vector2d::Zero();
  double ray_gap_px = 0.0;            // the triangulation's reprojection error (RMS over both eyes)
  double non_affine = 0.0;            // max over the eyes of non-affine RMS / region side
  double patch_strain = 0.0;          // RMS relative change of the 3D control points' distances
  bool deformation_alarm = false;
  double ms = 0.0;                    // both eyes and the triangulation
};

class StereoRoiTracker {
 public:
  // The region of side options.eye.size centred on the point of interest `poi` (raw left pixel)
  // of the reference pair. Throws base::InputError for a mono calibration, images that do not
  // fit it, a region outside the image, or a region whose depth or right-eye match cannot be
  // found (the message says which).
  StereoRoiTracker(const io::Calibration& calibration, const cv::Mat& left, const cv::Mat& right,
                   const Eigen::Vector2d& poi, const StereoRoiOptions& options);
  ~StereoRoiTracker();
  StereoRoiTracker(StereoRoiTracker&&) noexcept;
  StereoRoiTracker& operator=(StereoRoiTracker&&) noexcept;

  StereoRoiFrame Track(const cv::Mat& left, const cv::Mat& right);

  // The reference frame's result (the initialisation): frame 0 of a sequence.
  const StereoRoiFrame& reference() const;
  const RoiTracker& left_tracker() const;
  const RoiTracker& right_tracker() const;
  // Linear triangulation of a raw left and raw right pixel; `gap_px` the reprojection RMS.
  Eigen::Vector3d Triangulate(const Eigen::Vector2d& left_px, const Eigen::Vector2d& right_px, double* gap_px) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace resectar::track
