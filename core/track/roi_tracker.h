// Deformable tracking of a tissue region in one eye (issue 19 item 3; seed 001 §2.3, §3.1.2):
// the region of the reference image is mapped into the current image by a thin-plate spline
// whose parameters are its control points' positions h in the current image (§2.3.1, eq. 2.4:
// w(x; h) = M(x)·K*·h per coordinate, the basis M(x)·K* precomputed per template pixel), and h
// is estimated by efficient second-order minimisation (§2.3.2, eq. 2.5: the step solves
// ((J_I + J_T)/2)·Δh = −f) coarse to fine on an image pyramid, with the sum of conditional
// variance (§2.3.3, eq. 2.6: the template replaced by E(I(w(x; h)) | T(x)) from the joint
// histogram at the start of each iteration) for lighting, until ‖Δh‖ < 1e-2 px or 30 iterations
// (§3.1.2).
//
// Our additions, each measured in tests/core/track/roi_tracker_test.cc:
// - J_T is the reference gradient carried into the current image through the warp's local
//   Jacobian (the seed uses it as is, right only for small deformations);
// - a bending-energy term λ·(hxᵀAhx + hyᵀAhy) (A = the n×n block of K⁻¹; it is zero on affine
//   maps), so that control points over weak texture cannot fold the grid;
// - the SCV map applied the other way round by default (the current image onto the template),
//   which keeps an instrument crossing the region from dragging the grid (RoiTrackerOptions);
// - the scope light's shading divided out at 12 px (with it, frames under an instrument are
//   given up as lost rather than tracked through; RoiTrackerOptions::shading_sigma);
// - saturated pixels (specular highlights) in either image are left out, and a Huber weight;
// - constant-velocity prediction, and re-detection (ORB matches of the reference region, a
//   RANSAC homography) when the normalised residual says the region is lost.
//
// Written by hand: OpenCV has TPS (shape module, checked against ours in the tests) but no
// template tracker with a TPS warp, ESM or SCV.
//
// Pixel convention (DESIGN.md §2): (0, 0) is the centre of the top-left pixel; every position is
// in pixels of the full-resolution image.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace resectar::track {

// The thin-plate spline of n ≥ 3 control points c_i (not all on one line).
class ThinPlateSpline {
 public:
  // Throws std::invalid_argument for fewer than 3 points or a singular (collinear) set.
  explicit ThinPlateSpline(std::vector<Eigen::Vector2d> control);
  int size() const { return static_cast<int>(control_.size()); }
  const std::vector<Eigen::Vector2d>& control() const { return control_; }
  // The row b(x) (1×n) with w(x; h) = (b(x)·h.col(0), b(x)·h.col(1)), h n×2 the control
  // points' images; b(c_i) = e_i, and b reproduces affine maps exactly.
  Eigen::RowVectorXd Basis(const Eigen::Vector2d& x) const;
  // ∂b/∂x and ∂b/∂y at x.
  void BasisGradient(const Eigen::Vector2d& x, Eigen::RowVectorXd* bx, Eigen::RowVectorXd* by) const;
  Eigen::Vector2d Warp(const Eigen::Vector2d& x, const Eigen::MatrixX2d& h) const;
  // The bending energy of the spline taking c to h, hxᵀ·A·hx + hyᵀ·A·hy (dimensionless; zero for
  // any affine map). A = the n×n block of K⁻¹ (Bookstein 1989), up to a constant factor.
  double BendingEnergy(const Eigen::MatrixX2d& h) const;
  const Eigen::MatrixXd& bending_matrix() const { return bending_; }

 private:
  std::vector<Eigen::Vector2d> control_;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();  // centroid of the control points
  double scale_ = 1.0;                                // 1 / their RMS spread
  Eigen::MatrixXd kstar_;   // (n + 3) × n: rows of K⁻¹'s first n columns
  Eigen::MatrixXd bending_; // n × n
};

// U(r) = r² log r (0 at r = 0), the TPS kernel of seed 001 §2.3.1.
double TpsKernel(double r);

// The RMS distance of h's points from the best affine image of c [px]: the part of the warp no
// rigid or affine motion explains (the deformation alarm's measure).
double NonAffineRms(const std::vector<Eigen::Vector2d>& c, const Eigen::MatrixX2d& h);

// Whether n control points make a k×k grid the tracker takes: 4, 9, 16, 25 or 36.
bool IsSquareGridCount(int n);

// Control points on a k×k grid over the square region of side `size` around `center`, inset by
// one eighth of the side (k = sqrt(n)); throws std::invalid_argument unless n is 4, 9, 16, 25 or 36.
std::vector<Eigen::Vector2d> GridControlPoints(const Eigen::Vector2d& center, double size, int n);

struct RoiTrackerOptions {
  int size = 80;                 // side of the square region [px] (seed 001: 48–168)
  int control_points = 4;        // on a √n × √n grid: 4, 9, 16, 25 or 36 (seed 001: ≥ 3)
  int levels = 3;                // pyramid levels (seed 001: 2–3; a level needs ≥ 12 px of side)
  // The finest level on a checkerboard of its pixels (half of them): half its time, the
  // coarser levels having done the search (tests: POI error unchanged within 0.01 mm).
  bool finest_checkerboard = true;
  int max_iterations = 30;       // per level (§3.1.2)
  double tolerance_px = 1e-2;    // stop when ‖Δh‖ < this (§3.1.2)
  // How the grey levels of the two images are compared:
  //   kSsd         plain sum of squared differences;
  //   kScv         the seed's SCV (eq. 2.6): the template replaced by E(I(w) | T);
  //   kReverseScv  ours: the warped current image mapped onto the template, E(T | I(w)) − T.
  // Under gain and gamma changes both SCVs hold equally (SSD fails); with an instrument across a
  // third of the region (shading normalisation off) only the reverse one holds: the occluding grey level's bin maps to the
  // mean of the template under it and its slope mutes the occluder's edges, where SCV and SSD
  // see large residuals on strong gradients and lose the region (roi_tracker_test.cc measures
  // both). Both conditional means are estimated as offsets from the identity (roi_tracker.cc).
  enum class Similarity { kSsd, kScv, kReverseScv };
  Similarity similarity = Similarity::kReverseScv;
  int scv_bins = 32;             // joint-histogram bins
  double bending_weight = 2e-4;  // λ, relative to the data term's stiffness (0: none)
  double huber = 1.345;          // Huber threshold in robust standard deviations (0: least squares)
  // The brightness at this scale is divided out of both images [px] (0: off). The scope's light
  // moves with the camera, so the shading across the region changes with every move: on the
  // stereo phantom's live video (roi-track, evaluate) the POI error went from 0.36 / 35.8 mm
  // (median / max) to 0.22 / 0.44 mm, the ESM no longer sliding along the shading.
  double shading_sigma = 12.0;
  double presmooth = 0.8;        // Gaussian σ applied to both images before sampling [px]
  double saturation = 250.0;     // grey ≥ this in either image: a highlight, left out
  bool predict = true;           // constant-velocity prediction of h
  double lost_residual = 0.5;    // normalised residual (RoiFrame::residual) above which a frame is lost
  double min_valid = 0.5;        // fraction of the region's pixels that must be seen and unsaturated
  bool redetect = true;          // ORB re-detection of the reference region when lost
  bool Check(std::string* why = nullptr) const;
};

const char* ToString(RoiTrackerOptions::Similarity s);  // "ssd", "scv", "reverse-scv"

enum class RoiStatus { kTracked, kRecovered, kLost };
const char* ToString(RoiStatus s);

struct RoiFrame {
  RoiStatus status = RoiStatus::kLost;
  Eigen::MatrixX2d h;            // control points in the current image [px]
  double residual = 0.0;         // normalised residual: robust σ of I(w) − T̂ (1.4826 × median |r|) / the template's std
  double valid = 0.0;            // fraction of the region's pixels used
  int iterations = 0;            // at the finest level
  bool converged = false;        // ‖Δh‖ < tolerance at the finest level
  double non_affine_px = 0.0;    // NonAffineRms of h against the reference positions
  double ms = 0.0;               // time of this frame's estimate [ms]
};

// One eye's tracker. The template is the square region of the reference image, or (for the
// other eye of a stereo pair) the reference image seen through a warp h_ref of the same control
// points: then every eye shares the reference grid, and a point x of the region lies at
// w(x; h) in each eye.
class RoiTracker {
 public:
  // `reference` 8-bit grey or BGR. Throws std::invalid_argument for bad options or a region that
  // does not lie inside the image.
  RoiTracker(const cv::Mat& reference, const Eigen::Vector2d& center, const RoiTrackerOptions& options,
             const Eigen::MatrixX2d* h_ref = nullptr);
  ~RoiTracker();
  RoiTracker(RoiTracker&&) noexcept;
  RoiTracker& operator=(RoiTracker&&) noexcept;

  // The next frame: prediction (constant velocity), ESM coarse to fine, re-detection when lost.
  // On loss h keeps the last good estimate and the velocity is cleared.
  RoiFrame Track(const cv::Mat& image);
  // ESM from h0 alone (no prediction, no re-detection, no state change).
  RoiFrame Align(const cv::Mat& image, const Eigen::MatrixX2d& h0) const;
  // Starts tracking again from h (e.g. after the other eye's initialisation).
  void Reset(const Eigen::MatrixX2d& h);

  const ThinPlateSpline& spline() const;
  const Eigen::MatrixX2d& h() const;       // the last estimate
  const Eigen::MatrixX2d& h_ref() const;   // the control points in the reference image
  const RoiTrackerOptions& options() const;
  // The template's grey-level standard deviation at full resolution, after the shading
  // normalisation: below ~8 the sensor noise is a large part of it and the region drifts or is
  // given up early (a region on a bare highlight).
  double texture() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace resectar::track
