// The live input of a stereo case, as `roi-track` and `safety-volume` open it: the case's stereo
// calibration and both eyes' live videos — two frame-synchronous files (video.live and
// video.live_right), or one side-by-side video twice the calibration's width, as `new-case`
// accepts it — checked against each other and positioned at a start frame, with the messages a
// user gets when the case lacks one of them.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/video.h"

namespace resectar::track {

struct StereoLive {
  io::CaseManifest manifest;
  io::Calibration calibration;
  io::VideoReader left;
  std::optional<io::VideoReader> right;  // none for a side-by-side video
  io::VideoInfo info;           // one eye's: the left video's (half its width when side by side)
  bool side_by_side = false;

  enum class Read { kFrame, kEnd, kRightEnded };
  // The next frame of both eyes (raw). kEnd at the end of the left (or the side-by-side) video;
  // kRightEnded when the right eye's file ends first.
  Read Next(cv::Mat* left_eye, cv::Mat* right_eye);
  // The files the input came from, for a result's inputs.
  std::vector<std::string> Files() const;
};

// Opens the case's stereo live input for `command`. Throws base::InputError naming the file and
// what is missing: no calibration, a mono one, no right (or left) live video, eyes of different
// sizes. `start` past the end is refused as "`start_label` is past the end of …".
StereoLive OpenStereoLive(const std::filesystem::path& case_dir, const std::string& command, int start,
                          const std::string& start_label);

// Seeks both eyes to `frame` and reads it. Throws base::InputError when it cannot be read.
void ReadStereoFrame(StereoLive* live, int frame, cv::Mat* left, cv::Mat* right);

}  // namespace resectar::track
