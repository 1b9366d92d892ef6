// The live input of a stereo case, as `roi-track` and `safety-volume` open it: the case's stereo
// calibration and both eyes' live videos, checked against each other and positioned at a start
// frame, with the messages a user gets when the case lacks one of them.
#pragma once

#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/video.h"

namespace resectar::track {

struct StereoLive {
  io::CaseManifest manifest;
  io::Calibration calibration;
  io::VideoReader left, right;
  io::VideoInfo info;  // the left video's
};

// Opens the case's stereo live input for `command`. Throws base::InputError naming the file and
// what is missing: no calibration, a mono one, no right (or left) live video, eyes of different
// sizes. `start` past the end is refused as "`start_label` is past the end of …".
StereoLive OpenStereoLive(const std::filesystem::path& case_dir, const std::string& command, int start,
                          const std::string& start_label);

// Seeks both eyes to `frame` and reads it. Throws base::InputError when it cannot be read.
void ReadStereoFrame(StereoLive* live, int frame, cv::Mat* left, cv::Mat* right);

}  // namespace resectar::track
