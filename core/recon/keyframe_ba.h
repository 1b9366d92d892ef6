// Keyframe bundle adjustment for the binocular direct odometry (issue 18 item 4; our addition to
// seed 002 §3.4, whose odometry is a chain of keyframe-to-frame alignments that drifts by every
// link's error): every keyframe carries ORB features lifted by its own stereo depth; pairs of
// keyframes that see the same surface (predicted by the chain's poses: the share of one's
// features that project into the other's view) are matched (the ratio test over all features,
// and the best descriptor near where the chain puts each feature), verified by PnP RANSAC and by the
// chain's relative pose, and all keyframe poses are then refined jointly (Ceres, Huber loss) on
// the reprojection of each keyframe's 3D features into the keyframes that matched them, in both
// directions, the first keyframe held fixed. The stereo depth fixes the scale, so no gauge is
// left. A revisited view (the survey's way back) closes the loop: the drift is spread over the
// keyframes instead of accumulating. Frames between keyframes are then re-posed on the adjusted
// keyframes' features where these disagree with the odometry's pose (RelocateFrame).
//
// Measured on the default stereo phantom's exploration (640×360, 360 frames, analytic; APE mean
// over all frames, seeds 1/2/3/4): the chain 2.09 / 3.41 / 11.9 / 4.51 mm; adjusted keyframes
// 0.51 / 2.27 / 0.41 / 1.82; + frames re-posed 0.51 / 1.85 / 0.31 / 0.45; + guided matching (the
// default) 0.47 / 0.90 / 0.44 / 0.48. About 11 s for 60 keyframes on two cores (matching 6 s,
// Ceres 0.7 s, re-posing 4 s), after tracking at 8 fps.
//
// The points are per keyframe (each keyframe's own stereo depth), not shared landmarks: a match
// ties two poses, as a pose graph does, but on pixels, where ORB's error is known (≈ 0.5 px),
// rather than on 6-dof relative poses whose covariance the chain does not give.
//
// Measured and not kept: a loop search by appearance (every pair more than two keyframes apart
// matched by the ratio test, 60 PnP inliers needed where the chain contradicts it) with the poses
// re-initialised along the maximum spanning tree of the verified pairs and the contradicted chain
// links dropped: seeds 1 / 2 / 5 / 6 (5 without, 6 with --lesion 4) 0.444 / 0.874 / 13.34 / 14.81 mm
// against 0.47 / 0.90 / 13.3 / 14.90, for matching 18–38 s instead of 6–10 s. On seeds 5 and 6 no
// loop bridges the stretch the odometry tracked wrongly (direct_odometry.h), so the adjustment
// cannot repair it.
//
// Frames: camera_from_world of the rectified left camera, mm.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

namespace resectar::recon {

struct BaKeyframe {
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();  // the chain's estimate
  std::vector<cv::Point3f> points;  // features with a stereo depth, this camera's frame [mm]
  std::vector<cv::Point2f> pixels;  // their pixels (the keypoints they were lifted from)
  cv::Mat descriptors;              // their ORB descriptors, one row each
  double median_depth = 0.0;        // of the keyframe's view [mm]
};

struct KeyframeBaOptions {
  double min_overlap = 0.3;        // share of one keyframe's features predicted in the other's view
  int min_inliers = 30;            // PnP RANSAC inliers for a pair to count
  double ransac_px = 2.0;
  // Matches are the ratio test's over all features and, within this radius of where the chain's
  // relative pose puts a feature, the best descriptor there (0: the ratio test alone).
  double guided_px = 30.0;
  // A pair's PnP pose must agree with the chain's relative pose: a match set that puts the
  // cameras elsewhere is a false one (repeated texture), not drift.
  double check_translation = 0.25;  // fraction of the median depth
  double check_rotation_deg = 15.0;
  double huber_px = 1.0;
  int max_iterations = 50;
  int max_pairs_per_keyframe = 12;  // the nearest in the sequence first, then the best overlap
  int max_matches_per_pair = 100;   // inliers kept per pair (spread over the list): enough to fix 6 dof
  double chain_sigma_mm = 0.5;      // the chain's relative poses, as a weak prior (ChainCost)
  // Frames between keyframes (RelocateFrame): re-posed on the adjusted keyframes' features when
  // these put the odometry's pose more than `relocate_margin_px` beyond their own PnP RMS.
  bool relocate_frames = true;
  double relocate_margin_px = 1.5;
  bool Check() const;
};

struct KeyframeBaResult {
  std::vector<Eigen::Isometry3d> camera_from_world;  // refined, one per keyframe (the input when not run)
  bool adjusted = false;
  int pairs = 0;                 // verified keyframe pairs
  int loop_pairs = 0;            // of them, pairs more than 2 keyframes apart
  int observations = 0;          // reprojection residuals
  double rms_before_px = 0.0;    // of the inlier observations, chain poses
  double rms_after_px = 0.0;
  double max_correction_mm = 0.0;  // largest change of a camera centre
  int solver_iterations = 0;
  double seconds_matching = 0.0, seconds_solve = 0.0;
  int frames_relocated = 0;        // frames between keyframes re-posed on the features (RelocateFrame)
  std::string message;
};

// A frame between keyframes: its ORB features and the keyframes it lies between.
struct BaFrame {
  std::vector<cv::Point2f> pixels;
  cv::Mat descriptors;
  std::vector<int> keyframes;  // indices into the keyframes (the one it was tracked on, the next)
};

// K: the rectified camera (fx, fy, cx, cy); `size`: its image size.
KeyframeBaResult AdjustKeyframes(const std::vector<BaKeyframe>& keyframes, double fx, double fy, double cx, double cy,
                                 cv::Size size, const KeyframeBaOptions& options = {});

// The frame posed by PnP (RANSAC, then LM) against its keyframes' features placed by
// `adjusted` (camera_from_world per keyframe). `pose` holds the odometry's pose on input; it is
// replaced, and true returned, when at least min_inliers agree, the PnP pose lies within the
// check tolerances of it, and the odometry's pose puts the inliers more than relocate_margin_px
// beyond PnP's RMS (the photometric pose, from thousands of pixels, is kept where the features
// agree with it).
bool RelocateFrame(const BaFrame& frame, const std::vector<BaKeyframe>& keyframes,
                   const std::vector<Eigen::Isometry3d>& adjusted, double fx, double fy, double cx, double cy,
                   const KeyframeBaOptions& options, Eigen::Isometry3d* pose);

}  // namespace resectar::recon
