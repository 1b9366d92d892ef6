// The phantom's calibration captures (issue 18 item 7): pattern views rendered through the
// phantom's own laparoscope — its true intrinsics, distortion and stereo extrinsics — with a
// known hand-eye transform and the tracker poses a real optical tracker would report (noisy),
// so that `calibrate` and `handeye` can be measured against the truth.
//
// Writes into DIR:
//   chessboard/left/left-NN.png, chessboard/right/right-NN.png   chessboard:9x6:10
//   dots/left/left-NN.png, dots/right/right-NN.png               dots:25x18:5 (the UCL grid)
//   tracking/tracking.NN.txt   tracker_from_hand (4×4, mm) as the tracker reports it: the true
//                              pose · a per-axis error of σ noise_mm and noise_deg
//   truth/tracking.NN.txt      the true tracker_from_hand
//   truth.json                 the patterns, hand_from_camera_left (X), tracker_from_board (Y),
//                              the noise, and the conventions
// The board stays put in the tracker's frame; every view sees the whole pattern.
#pragma once

#include <cstdint>
#include <filesystem>

#include "core/io/calibration.h"

namespace resectar::phantom {

struct CaptureOptions {
  int views = 12;
  std::uint32_t seed = 1;
  double noise_mm = 0.25;   // tracker translation noise per axis [mm]
  double noise_deg = 0.1;   // tracker rotation noise per axis [°]
  double image_noise = 2.0;  // sensor noise [grey levels]
};

// Returns the files written, relative to dir.
std::vector<std::string> WriteCalibrationCaptures(const std::filesystem::path& dir, const io::Calibration& calibration,
                                                  const CaptureOptions& options);

}  // namespace resectar::phantom
