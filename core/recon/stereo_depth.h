// Depth from one calibrated stereo pair (issue 19; seed 000 §2.2.4 and §2.3): rectification,
// a specular-highlight mask, matching with OpenCV's SGBM or our own modified census transform,
// and the EnViSoRS refinement (SLIC superpixels, a RANSAC plane per superpixel filling the
// invalid disparities, red–black Gauss–Seidel smoothing with the superpixel contours as
// boundaries and a jump threshold), restricted to a region when a mask is given. The one stereo
// depth module of the project: `resectar stereo`, the safety volume and the stereo odometry use
// it.
//
// Conventions: calibration as io/calibration.h (right camera from left: x_r = R·x_l + T, mm);
// every OpenCV distortion model (4, 5, 8, 12 or 14 coefficients) is honoured through
// stereoRectify / initUndistortRectifyMap. Non-square pixels (interlaced cameras, one field per
// eye, fy ≈ fx/2) are rectified to non-square rectified pixels: both eyes share fx, fy and the
// rows, which is all matching along rows needs. Principal points that differ between the eyes
// are brought together (CALIB_ZERO_DISPARITY); any residual offset enters the depth as
// Z = fx·B / (d − (cx_left − cx_right)).
//
// Results are in the UNRECTIFIED left camera frame of the calibration, in mm, per raw left pixel.
#pragma once

#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/io/calibration.h"
#include "core/io/point_cloud.h"

namespace resectar::recon {

enum class StereoMatcher { kCensus, kSgbm };
const char* ToString(StereoMatcher m);

struct StereoDepthOptions {
  StereoMatcher matcher = StereoMatcher::kCensus;
  bool refine = true;                 // the EnViSoRS refinement (seed 000 §2.2.4)
  int height = 288;                   // matching height [px] (seed 000 §2.3); 0 = the raw height
  double z_min_mm = 15.0, z_max_mm = 250.0;  // depth range: the disparity search range
  // Census (Ma et al. 2013 as seed 000 cites it: each bit compares a window pixel with the
  // window's mean, not with the centre pixel, so one noisy centre does not flip every bit).
  int census_width = 9, census_height = 7;   // ≤ 64 bits
  int aggregation = 11;               // box aggregation window of the Hamming costs [px]
  double uniqueness = 0.03;           // best < (1 − u) × the best non-adjacent other
  double lr_tolerance = 1.0;          // left–right check [px]
  double min_texture = 2.0;           // grey-level std dev the census window needs: below it the
                                      // bits encode sensor noise, and the match is left to refinement
  // The rows of a real rig's rectified pair disagree by a fraction of a pixel (calibration drift;
  // 0.26 px median, up to 0.8 px, on the UCL laparoscope's board frame), which on near-horizontal
  // edges becomes pixels of disparity error. Measured per pair from corners tracked by
  // Lucas–Kanade (an affine dy = a + b·x + c·y) and removed from the right image before matching.
  bool correct_rows = true;
  double max_row_offset_px = 3.0;     // matches further off the row are not the rig's drift
  // SGBM (OpenCV's documented penalties P1 = 8·cn·b², P2 = 32·cn·b²).
  int sgbm_block = 5;
  // Specular highlights: bright and unsaturated, dilated; never matched.
  bool mask_highlights = true;
  int highlight_value = 250;          // HSV V ≥ this (specularities clip the sensor) …
  int highlight_saturation = 50;      // … and S ≤ this (white paper at V 230–245 is not one)
  int highlight_dilate = 2;           // [px]
  // Refinement.
  int superpixel_size = 16;           // SLIC region size [px, at matching resolution]
  double plane_inlier_px = 1.0;       // RANSAC plane inlier band [disparity px]
  int plane_iterations = 60;
  int plane_min_points = 12;          // valid disparities a superpixel needs for a plane
  int smooth_iterations = 20;         // red–black Gauss–Seidel sweeps
  double smooth_jump_px = 2.0;        // θ_smooth: a larger step across a contour is kept
  bool Check(std::string* why = nullptr) const;
};

// The rectification of a calibrated pair at one raw image size and matching height.
class StereoRectifier {
 public:
  // Throws base::InputError when the calibration has no right eye, the eyes are not side by
  // side (the right camera must lie to the right: T_x < 0), or the raw size disagrees with the
  // calibration's by other than a common scale.
  StereoRectifier(const io::Calibration& calibration, cv::Size raw_size, int matching_height);

  cv::Size raw_size() const { return raw_size_; }
  cv::Size rect_size() const { return rect_size_; }
  double scale() const { return scale_; }       // rectified / raw
  double fx() const { return fx_; }
  double fy() const { return fy_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  double disparity_offset() const { return doff_; }  // cx_left − cx_right of the rectified pair
  double baseline_mm() const { return baseline_; }
  // The disparity range [d_min, d_max] of the depth range.
  void DisparityRange(double z_min, double z_max, int* d_min, int* d_max) const;

  void RectifyLeft(const cv::Mat& raw, cv::Mat* rect, bool nearest = false) const;  // nearest: masks
  void RectifyRight(const cv::Mat& raw, cv::Mat* rect, bool nearest = false) const;
  // The point of rectified left pixel (u, v) at disparity d, in the unrectified left camera [mm].
  Eigen::Vector3d Point(double u, double v, double d) const;
  // Raw pixel positions of one eye in its rectified image.
  std::vector<cv::Point2f> RectifyPoints(const std::vector<cv::Point2f>& raw, bool right_eye) const;
  // The rotation from the rectified left camera to the unrectified one.
  const Eigen::Matrix3d& left_from_rect() const { return left_from_rect_; }
  // Where each raw left pixel lies in the rectified left image (CV_32FC2).
  const cv::Mat& raw_to_rect() const { return raw_to_rect_; }

 private:
  cv::Size raw_size_, rect_size_;
  double scale_ = 1, fx_ = 1, fy_ = 1, cx_ = 0, cy_ = 0, doff_ = 0, baseline_ = 0;
  Eigen::Matrix3d left_from_rect_ = Eigen::Matrix3d::Identity();
  cv::Mat map_lx_, map_ly_, map_rx_, map_ry_, raw_to_rect_;
  cv::Mat K_[2], D_[2], R_[2], P_[2];  // per eye: raw camera, distortion, rectifying rotation, new camera
};

struct StereoDepthResult {
  cv::Mat disparity;          // CV_32F rectified-left disparity, NaN where none
  cv::Mat disparity_raw;      // the same before refinement (for reports and comparisons)
  cv::Mat depth;              // CV_32F left camera z [mm] per RAW left pixel, 0 where none
  io::PointCloud cloud;       // valid raw pixels (in the mask): left camera frame [mm], RGB
  long long mask_pixels = 0;  // raw left pixels asked for (all when no mask)
  long long valid_pixels = 0; // of those, with a depth
  long long highlight_pixels = 0;
  double valid_fraction() const { return mask_pixels ? static_cast<double>(valid_pixels) / mask_pixels : 0.0; }
  double valid_fraction_before_refinement = 0.0;  // rectified pixels in the region, before
  int d_min = 0, d_max = 0;
  Eigen::Vector3d row_offset = Eigen::Vector3d::Zero();  // the removed dy = a + b·x + c·y [px]
  int row_matches = 0;                                 // matches it was measured on (0: none)
  double ms_rectify = 0, ms_match = 0, ms_refine = 0, ms_output = 0;
};

// Depth of the left raw image. `mask` (CV_8U, raw left size, non-zero = reconstruct here) may
// be empty for the whole image. Images are 8-bit grey or BGR of the same size. Throws
// base::InputError for images that do not fit the calibration.
StereoDepthResult ComputeStereoDepth(const cv::Mat& left, const cv::Mat& right, const StereoRectifier& rectifier,
                                     const cv::Mat& mask, const StereoDepthOptions& options);

// The pieces, for tests and the other seeds' loops.
//
// Specular highlights of a BGR image (CV_8U, 255 = highlight).
cv::Mat HighlightMask(const cv::Mat& bgr, const StereoDepthOptions& options);
// Modified census transform of an 8-bit grey image (CV_64FC1 reinterpreted: one uint64 per pixel,
// stored as CV_64F bits; use CensusBits()).
cv::Mat CensusTransform(const cv::Mat& gray, int width, int height);
inline std::uint64_t CensusBits(const cv::Mat& census, int y, int x) {
  return census.ptr<std::uint64_t>(y)[x];
}
// Census matching of rectified grey images over [d_min, d_max] inside `roi` (left image
// coordinates): WTA with uniqueness, equiangular sub-pixel fit and a left–right check. NaN where
// invalid.
cv::Mat MatchCensus(const cv::Mat& left_rect, const cv::Mat& right_rect, int d_min, int d_max, const cv::Rect& roi,
                    const StereoDepthOptions& options);
// The rows' residual misalignment of a rectified pair (left y − right y ≈ a + b·x + c·y) from
// corners tracked left → right → left within max_row_offset_px of the row and inside [d_min, d_max]; zero when fewer
// than 30 matches agree. `matches` receives the inlier count.
Eigen::Vector3d EstimateRowOffset(const cv::Mat& left_rect, const cv::Mat& right_rect, int d_min, int d_max,
                                  const StereoDepthOptions& options, int* matches);
// OpenCV SGBM on the same inputs, NaN where invalid.
cv::Mat MatchSgbm(const cv::Mat& left_rect, const cv::Mat& right_rect, int d_min, int d_max, const cv::Rect& roi,
                  const StereoDepthOptions& options);
// The EnViSoRS refinement of `disparity` (CV_32F, NaN invalid) inside `region` (CV_8U) with the
// rectified left colour image; results outside [d_min − 1, d_max + 1] are dropped.
void RefineDisparity(const cv::Mat& left_rect_bgr, const cv::Mat& region, int d_min, int d_max,
                     const StereoDepthOptions& options, cv::Mat* disparity);

}  // namespace resectar::recon
