// Keyframes from the exploratory video (core paper §2.3 "Interventional 3D reconstruction",
// DESIGN.md §4): the video is split into N intervals and each keeps its sharpest-steadiest frame,
// the one with the lowest sum of absolute differences to its neighbour (motion blur and fast
// sweeps give large differences); the frame that ports.json names is kept too, so that the
// ports enter the reference frame. Keyframes are named by their exploration frame index and
// written undistorted with the calibration (same camera matrix, zero distortion).
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/base/progress.h"
#include "core/io/calibration.h"

namespace resectar::recon {

// How a stereo laparoscope's two views reach us.
enum class StereoLayout { kMono, kTwoFiles, kSideBySide, kInterlaced };

struct KeyframeOptions {
  int intervals = 12;        // N
  int extra_frame = -1;      // a frame to keep as well (ports.json's), -1: none
  double sad_scale = 0.25;   // image scale for the difference score
  bool Check() const;
};

struct Keyframe {
  int frame = 0;
  double time_s = 0.0;
  double score = 0.0;       // mean absolute difference to the next frame [grey levels]
  bool forced = false;      // kept because ports.json names it
  cv::Mat image;            // undistorted BGR (left eye)
  cv::Mat image_right;      // undistorted BGR (right eye), stereo only
};

// Every frame as the first pass decodes it: index, left and (stereo) right view, raw.
using FrameVisitor = std::function<void(int frame, const cv::Mat& left, const cv::Mat& right)>;

// Reads the video(s) once. Throws base::InputError when the video has fewer frames than
// intervals, base::IoError / FormatError when it cannot be read. `right_video` is used for
// kTwoFiles; for kSideBySide / kInterlaced the one video holds both views. `on_frame`, when
// given, sees every frame of the first pass in order (the direct odometry rides on it).
std::vector<Keyframe> SelectKeyframes(const std::filesystem::path& video, const io::Calibration& calibration,
                                      const KeyframeOptions& options, StereoLayout layout = StereoLayout::kMono,
                                      const std::filesystem::path& right_video = {},
                                      const base::Progress& progress = base::Progress(),
                                      const FrameVisitor& on_frame = {});

// Splits a stereo frame of the given layout into its left and right views.
void SplitStereoFrame(const cv::Mat& frame, StereoLayout layout, cv::Mat* left, cv::Mat* right);

// The file name a keyframe image has in keyframes/images/ (and in the COLMAP workspace), and
// back; FrameFromImageName returns -1 for other names.
std::string KeyframeImageName(int frame);
int FrameFromImageName(const std::string& name);

// How much texture SfM can use: FAST corners of the slightly blurred grey image per megapixel.
double TextureStrength(const cv::Mat& bgr);

}  // namespace resectar::recon
