// The EnViSoRS safety volume's pieces (issue 19 item 2; seed 000 §2.2.3–§2.2.5, §2.3):
//   - AreaTracker: the long-term safety-area tracker (LT-SAT's role, §2.2.3). Shi–Tomasi corners
//     inside the drawn polygon tracked frame to frame by pyramidal Lucas–Kanade with a
//     forward–backward check, a RANSAC homography from the reference frame, a confidence rule on
//     its inliers and shape, and re-detection from an ORB database of the area (plus one
//     appearance model added after each long confident stretch: §2.2.3's model update strategy)
//     when the rule fails. The seed's Bayesian failure detector is replaced by that explicit rule.
//   - SafetyVolume: fitted to the area's reconstructed cloud (§2.2.5) as the seed's axis-aligned
//     ellipsoid (axes of the left camera at the reconstruction), a PCA-aligned one, or an offset
//     surface (the reconstructed surface grown by a margin: the "closer shape" the surgeons asked
//     for in §5). Each ellipsoid is the smallest of its axes' aspect ratios (the trimmed cloud's
//     extents, at least `min_radius_mm`) enclosing the trimmed cloud.
//   - Distances from an instrument tip to the volume (exact point–ellipsoid distance, or to the
//     offset surface) and to the reconstructed surface, through a CGAL AABB tree
//     (geometry::SurfaceQuery) instead of the seed's PCL octree.
//   - The volume's projection into an eye (its image area, for the overlay and precision/recall).
// Conventions: pixels are raw (distorted) image pixels; 3D is the left camera frame [mm].
#pragma once

#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/geometry/tri_mesh.h"

namespace resectar::geometry {
class SurfaceQuery;
}

namespace resectar::track {

// ------------------------------------------------------------------ the area tracker

struct AreaTrackerOptions {
  int max_corners = 200;            // Shi–Tomasi corners kept inside the area
  double corner_quality = 0.005;
  double min_corner_distance_px = 5.0;
  int klt_window = 21;              // Lucas–Kanade window [px]
  int klt_levels = 3;
  double forward_backward_px = 1.0; // a corner whose backward track misses by more is dropped
  double ransac_px = 3.0;           // homography inlier threshold
  int min_inliers = 8;              // the confidence rule: inliers of the frame step …
  double min_inlier_ratio = 0.5;    // … as a share of the tracked corners …
  double max_area_change = 4.0;     // … and the polygon's area within [1/k, k] of the reference, convex
  int orb_features = 1500;          // re-detection: ORB in the frame, matched to the area's database
  double ratio_test = 0.85;
  int min_redetect_inliers = 15;
  int model_update_frames = 20;     // confident frames before one appearance model is added (≤ 3)
  bool Check(std::string* why = nullptr) const;
};

enum class AreaStatus { kTracked, kRedetected, kLost };
const char* ToString(AreaStatus s);

struct AreaTrackFrame {
  AreaStatus status = AreaStatus::kLost;
  Eigen::Matrix3d H = Eigen::Matrix3d::Identity();  // current pixel ~ H · reference pixel
  std::vector<Eigen::Vector2d> polygon;              // the area in this frame (raw left px)
  int corners = 0, inliers = 0;
  // The tracked corners of this frame: their ids and pixels (for carrying the cloud, §2.3).
  std::vector<int> ids;
  std::vector<cv::Point2f> points;
};

class AreaTracker {
 public:
  // `gray` is the reference frame (8-bit), `polygon` the safety area in it (≥ 3 vertices).
  // Throws base::InputError when the area has too little texture to track (fewer than
  // min_inliers corners).
  AreaTracker(const cv::Mat& gray, const std::vector<Eigen::Vector2d>& polygon, const AreaTrackerOptions& options = {});
  AreaTrackFrame Track(const cv::Mat& gray);
  // Stops tracking these corners (found off the tissue by a reconstruction: on an instrument over
  // the area, whose motion would otherwise drag the area with it).
  void DropCorners(const std::vector<int>& ids);
  const std::vector<Eigen::Vector2d>& reference_polygon() const { return reference_polygon_; }
  int models() const { return static_cast<int>(models_.size()); }

 private:
  struct Model {
    std::vector<cv::KeyPoint> keypoints;  // in that model's image …
    cv::Mat descriptors;
    std::vector<cv::Point2f> reference;   // … their reference-frame pixels
  };
  void Seed(const cv::Mat& gray, const Eigen::Matrix3d& H);  // new corners inside the area
  Model MakeModel(const cv::Mat& gray, const Eigen::Matrix3d& H) const;
  bool Accept(const Eigen::Matrix3d& H, int inliers, int total) const;
  bool Redetect(const cv::Mat& gray, Eigen::Matrix3d* H, int* inliers) const;

  AreaTrackerOptions options_;
  std::vector<Eigen::Vector2d> reference_polygon_;
  double reference_area_ = 0.0;
  cv::Mat previous_;
  std::vector<cv::Point2f> points_, reference_points_;
  std::vector<int> ids_;
  int next_id_ = 0;
  bool lost_ = false;
  Eigen::Matrix3d H_ = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d last_step_ = Eigen::Matrix3d::Identity();  // the last frame step (constant-velocity prediction)
  std::vector<Model> models_;
  int confident_run_ = 0;
};

// Pixels of `polygon` mapped by H.
std::vector<Eigen::Vector2d> MapPolygon(const Eigen::Matrix3d& H, const std::vector<Eigen::Vector2d>& polygon);
// A filled CV_8U mask (255 inside) of `size`.
cv::Mat PolygonMask(const std::vector<Eigen::Vector2d>& polygon, cv::Size size);

// ------------------------------------------------------------------ the safety volume

enum class VolumeShape { kEllipsoid, kPca, kOffset };
const char* ToString(VolumeShape s);

struct SafetyVolumeOptions {
  VolumeShape shape = VolumeShape::kEllipsoid;
  double trim = 0.01;             // share of the cloud's outlying points left out of the fit
  double min_radius_mm = 1.0;     // an ellipsoid's thinnest semi-axis
  double offset_mm = 2.0;         // the offset surface's margin
  int max_points = 4000;          // the cloud is subsampled to this for the fit
  // Stereo outliers (a specular highlight's filled disparities put 6 % of one area 60–200 mm
  // behind the tissue): points off a robust quadric over the area by more than 3 σ (at least
  // this) are dropped before the fit. 0 keeps every point.
  double outlier_band_mm = 1.5;
};

// A reconstructed safety area: its cloud and surface (a grid mesh over the depth map's
// neighbouring valid pixels) in the left camera of the frame it was reconstructed in.
struct AreaSurface {
  std::vector<Eigen::Vector3d> points;
  geometry::TriMesh mesh;
  // The depth the area is expected at (the previous volume carried to this frame), NaN when
  // there is none: the outlier rejection starts from it instead of the cloud's median, which a
  // highlight covering over half the area had moved 50–200 mm behind the tissue.
  double prior_depth_mm = std::numeric_limits<double>::quiet_NaN();
};
// From a depth map (CV_32F left camera z per raw left pixel, 0 where none) inside `mask`, with
// the left camera's K and distortion: points on a `step`-pixel grid, triangles between
// neighbours whose depths differ by less than `max_jump_mm`.
AreaSurface SurfaceFromDepth(const cv::Mat& depth, const cv::Mat& mask, const cv::Mat& K, const cv::Mat& distortion,
                             int step, double max_jump_mm = 3.0);

// Drops the points of `surface` off a robust quadric fitted over it (see
// SafetyVolumeOptions::outlier_band_mm) and the triangles that used them; returns how many.
int RejectSurfaceOutliers(AreaSurface* surface, double min_band_mm);

class SafetyVolume {
 public:
  // Throws base::InputError when the cloud has fewer than 10 points.
  SafetyVolume(AreaSurface surface, const SafetyVolumeOptions& options);
  ~SafetyVolume();
  SafetyVolume(SafetyVolume&&) noexcept;
  SafetyVolume& operator=(SafetyVolume&&) noexcept;

  VolumeShape shape() const { return options_.shape; }
  double offset_mm() const { return options_.offset_mm; }
  // The ellipsoid in the reconstruction's frame: centre, axes (columns, unit), semi-axes [mm]
  // (for the offset shape: the PCA ellipsoid of the cloud, as a summary).
  const Eigen::Vector3d& centre() const { return centre_; }
  const Eigen::Matrix3d& axes() const { return axes_; }
  const Eigen::Vector3d& radii() const { return radii_; }
  const AreaSurface& surface() const { return surface_; }
  // Distance [mm] of a point given in the reconstruction's frame to the volume (0 inside) and to
  // the reconstructed surface.
  double DistanceToVolume(const Eigen::Vector3d& p) const;
  double DistanceToSurface(const Eigen::Vector3d& p) const;
  int outliers() const { return outliers_; }  // points dropped as stereo outliers

 private:
  SafetyVolumeOptions options_;
  AreaSurface surface_;
  Eigen::Vector3d centre_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d axes_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d radii_ = Eigen::Vector3d::Ones();
  int outliers_ = 0;
  std::unique_ptr<geometry::SurfaceQuery> query_;
};

// Distance [mm] from p to the ellipsoid x²/a² + y²/b² + z²/c² = 1 (p in its axes), 0 inside.
double DistanceToEllipsoid(const Eigen::Vector3d& radii, const Eigen::Vector3d& p);

// The image area (CV_8U, 255) the volume covers in an eye: `eye_from_volume` takes the volume's
// frame to that eye's camera, K and distortion are the eye's. Empty-filled when it is behind.
cv::Mat ProjectVolume(const SafetyVolume& volume, const Eigen::Isometry3d& eye_from_volume, const cv::Mat& K,
                      const cv::Mat& distortion, cv::Size size);

// The offset shape's image area: the surface's triangles (and points) filled, grown by the
// margin's image size at the surface's median depth. A surface without triangles (a saved
// cloud) is filled from its points alone.
cv::Mat ProjectOffsetSurface(const AreaSurface& surface, double offset_mm, const Eigen::Isometry3d& eye_from_volume,
                             const cv::Mat& K, const cv::Mat& distortion, cv::Size size);

// The image area of the ellipsoid {centre + axes·diag(radii)·u : |u| ≤ 1} given in an eye's
// camera frame (convex: the hull of its boundary's projected samples).
cv::Mat ProjectEllipsoid(const Eigen::Vector3d& centre, const Eigen::Matrix3d& axes, const Eigen::Vector3d& radii,
                         const cv::Mat& K, const cv::Mat& distortion, cv::Size size);

// The gauge's band (seed 000 §2.2.5): "safe" above far_mm, "warning" in [near_mm, far_mm],
// "danger" below near_mm.
const char* GaugeLevel(double distance_mm, double near_mm = 2.0, double far_mm = 20.0);

}  // namespace resectar::track
