// Binocular direct odometry (issue 18 item 4; seed 002 §3.4): the stereo laparoscope's pose per
// frame by minimising the photometric error of the last keyframe's pixels in the current frame —
// Levenberg–Marquardt on se(3) with an affine brightness change and Student-t weights, coarse to
// fine over a 4-level pyramid (each level half the size of the next), from a constant-velocity
// prediction and from the last pose (the better kept). The keyframe's depth comes from its own stereo pair (recon/stereo_depth.h, matched
// pixels only); pixels are picked as DSO does, the strongest gradient per cell. The image's
// large-scale brightness (the scope's light and the lens's vignetting, which move with the
// camera, not the tissue) is divided out first.
//
// Our addition, the feature start: the keyframe's ORB features lifted by its stereo depth are
// matched in every frame and PnP (RANSAC, then LM) gives a pose; when the photometric result
// puts those features more than feature_check_px beyond PnP's own RMS, the alignment runs again
// from the PnP pose and the one that agrees with the features is kept. On the default stereo
// phantom's exploration (640×360, 360 frames, up to 2°/frame in view of the organ) the
// photometric starts alone drift to APE mean 9.1 mm, with the feature start 3.9 mm (it decides
// 8 frames), with the keyframe map too 2.1 mm; on a rendered sweep in 9 frames 8.7 mm against
// 0.08 mm.
//
// Our addition too, the keyframe map: a new keyframe is posed by PnP against the features of the
// two keyframes before the current one (in the world), so that the chain's error does not grow
// by every link (map_keyframes).
//
// And after the last frame, the keyframe bundle adjustment (recon/keyframe_ba.h, AdjustedPoses):
// all keyframes refined jointly on their features' reprojection into each other, frames between
// them re-posed on the adjusted keyframes where the features disagree. On the default stereo
// phantom, seeds 1–4, APE mean 2.09 / 3.41 / 11.9 / 4.51 mm → 0.47 / 0.90 / 0.44 / 0.48 mm.
//
// Our addition after seeds 5 and 6 failed (issue 18), the feature tracks and the override: the
// keyframe's features are followed frame to frame by pyramidal Lucas–Kanade (forward-backward
// checked) and enter the feature start's PnP RANSAC beside the ORB matches; when neither start's
// photometric minimum agrees with the features, the features' own pose is kept
// (feature_trust_inliers). Diagnosis on seed 5 (frames 214–235, the organ's weakly textured side
// under the scope's own light, whose shading moves with the camera): the photometric minimum lay
// at 0.0–0.6 mm per frame against the true 1.7 mm, at a lower RMS than the right pose (frame 220:
// 14.7 against 21), and an alignment started from the tracks' pose slid back into it; the tracks'
// pose followed the truth to 0.05 mm per frame, the ORB start agreed with the wrong pose or found
// too few matches. APE mean [mm], the default stereo phantom's options, default adjustment, before
// → after:
//   looked at while designing: seed 5 13.3 → 1.10 (chain alone 21.1), seed 5 --lesion 4 18.7 →
//   1.01, seed 6 --lesion 4 14.9 → 6.89, seed 1 --lesion 4 1.29 → 0.78, seed 8 --lesion 4 35.6 →
//   0.65, seeds 1–4 0.47 / 0.90 / 0.44 / 0.48 → 0.55 / 0.63 / 0.38 / 0.43;
//   measured only after the choice: seed 7 3.78 → 0.34, seed 9 --lesion 4 0.29 → 0.29, seed 10
//   31.0 → 0.64.
// Variants measured: the tracks alone, ORB only where they fail — seeds 1 / 2 / 5 / 5 with the
// mark / 6 with the mark / 8 with the mark 0.60 / 0.65 / 0.61 / 0.68 / 9.79 / 4.59 (an override
// threshold of 100 inliers the same but seed 6, 12.5); ORB first, the tracks only where it fails
// — seeds 1 / 2 / 5 / 5 with the mark 0.45 / 0.98 / 0.70 / 0.93; the tracks as that fallback
// without the override: seed 5's chain 21.1 (ORB still decides). Still failing: seed 6 --lesion 4,
// frames 246–259 turn 5–6° per frame past a view with few features (84 tracks, 30–60 inliers),
// each frame's pose 1–3 mm off. Tried before without a gain (seed 5, chain 21.1 mm): a highlight
// mask (19.2), no last-pose start (18.9), a new keyframe when the RMS grows 1.2–1.4× (20.6–20.9),
// smoothing 2 px or min_gradient 8 (no change), lighting_scale 0.15 / 0.25 (27.3 / 30.2), an
// appearance loop search in the adjustment (13.34 against 13.32).
//
// Hand-written rather than OpenCV's rgbd::RgbdOdometry, which needs a depth map for every frame
// (a stereo match per frame: 70–120 ms at 640×360 on two cores) and has no brightness model.
// Measured on the same stereo depth (direct_odometry_test.cc, and the default phantom's
// exploration frame to frame): on a 36-frame rendered sweep ours 0.11 mm APE mean against
// RgbdOdometry 1.46, ICPOdometry 0.39, RgbdICPOdometry 0.32 mm; on the phantom (seeds 1, 2)
// ours 3.9 / 7.7 mm (before the keyframe map) against RgbdICPOdometry 8.5 / 17.5, ICPOdometry
// 16.1 and RgbdOdometry 47.1 mm (seed 1).
//
// Frames: camera_from_world of the UNRECTIFIED left camera of the calibration [mm]; the world is
// the first frame's left camera.
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/io/calibration.h"
#include "core/recon/keyframe_ba.h"
#include "core/recon/stereo_depth.h"

namespace resectar::recon {

struct DirectOdometryOptions {
  int levels = 4;
  int iterations = 12;               // Gauss–Newton steps per level at most
  double min_gradient = 3.0;         // grey levels per pixel a selected pixel needs
  int max_points = 4000;             // selected pixels per level, about (one per cell)
  double huber = 8.0;                // grey levels: residuals beyond weigh less
  double keyframe_visible = 0.75;    // a new keyframe when fewer of its pixels stay in view …
  double keyframe_motion = 0.08;     // … or the camera moved this fraction of the median depth
  double keyframe_rotation_deg = 6.0;  // … or turned this much
  double max_rms = 60.0;             // grey levels (after the normalisation: mean 128): above, lost
  bool normalise_lighting = true;    // divide out the image's large-scale brightness (light, vignetting)
  double lighting_scale = 0.08;      // its Gaussian σ as a fraction of the image height
  double smoothing = 0.8;            // Gaussian σ [px] before the pyramid: texture finer than this aliases
  // The feature start: ORB features of the keyframe with their stereo depth, matched in each
  // frame, PnP; when the photometric pose puts their inliers more than `feature_check_px` off
  // (beyond PnP's own RMS), the alignment runs again from the PnP pose and the pose that agrees
  // with the features is kept. false: the photometric starts alone (seed 002's form).
  bool feature_start = true;
  int features = 1000;               // ORB features per frame
  int feature_min_inliers = 30;      // PnP inliers for a feature pose
  double feature_check_px = 3.0;
  // The keyframe's features followed frame to frame by pyramidal Lucas–Kanade (forward-backward
  // checked to 1 px), in one PnP RANSAC with the ORB matches. false: the ORB matches alone.
  bool feature_tracks = true;
  // When neither start's photometric minimum agrees with the features and at least this many
  // feature inliers agree on their own pose, that pose is kept (the photometric fit overruled);
  // 0: never.
  int feature_trust_inliers = 30;
  // The keyframe map: a new keyframe is posed by PnP against the features of up to this many
  // earlier keyframes (not the current one) when 40 agree; 0: the chain of keyframes alone.
  // Measured on the default stereo phantom's exploration (APE mean, seeds 1/2/3/4): 0 gives
  // 3.88 / 7.74 / 16.1 / 5.13 mm, 2 gives 2.09 / 3.41 / 11.9 / 4.51; on seeds 1/2, 1 gave 4.26 / –,
  // 4 gave 3.33 / 7.11, 8 gave 4.71 / 5.38 and all of them 3.77 / – (a wider map mixes in
  // keyframes whose own drift the anchor then inherits).
  int map_keyframes = 2;
  // The keyframe bundle adjustment after the last frame (recon/keyframe_ba.h; needs the feature
  // start's features): AdjustedPoses.
  bool bundle_adjust = true;
  KeyframeBaOptions ba;
  StereoDepthOptions depth;          // the keyframes' stereo depth
  bool Check() const;
};

struct OdometryFrame {
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();
  bool keyframe = false;
  bool tracked = true;               // false: lost (the pose is the prediction)
  double rms = 0.0;                  // photometric RMS at the finest level [grey levels]
  int points = 0;                    // pixels used at the finest level
  double ms = 0.0;                   // time for this frame (keyframe depth included)
};

class DirectOdometry {
 public:
  // `raw_size` is each eye's image size. Throws base::InputError for a calibration without a
  // right eye or that does not fit the size.
  DirectOdometry(const io::Calibration& calibration, cv::Size raw_size, const DirectOdometryOptions& options = {});
  ~DirectOdometry();
  // Tracks the next stereo pair (raw, as recorded; 8-bit BGR or grey).
  OdometryFrame Track(const cv::Mat& left, const cv::Mat& right);
  const StereoRectifier& rectifier() const;
  int feature_starts() const;  // frames so far whose pose came from the feature start
  int map_anchors() const;     // keyframes so far posed from the keyframe map
  int feature_overrides() const;  // frames so far whose pose is the features' own (feature_trust_inliers)
  // After the last frame: the keyframes' poses adjusted jointly (recon/keyframe_ba.h) and every
  // frame's pose put back on its keyframe's, as Track's camera_from_world (one per frame tracked,
  // lost ones included). Empty when not adjusted (options.bundle_adjust false, no feature start,
  // fewer than two keyframes or no verified pair); `report` says why.
  std::vector<Eigen::Isometry3d> AdjustedPoses(KeyframeBaResult* report = nullptr) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace resectar::recon
