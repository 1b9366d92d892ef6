// The live input of a stereo case; see stereo_live.h.
#include "core/track/stereo_live.h"

#include "core/base/error.h"

namespace resectar::track {

StereoLive OpenStereoLive(const std::filesystem::path& case_dir, const std::string& command, int start,
                          const std::string& start_label) {
  io::CaseManifest m = io::LoadCase(case_dir);
  if (m.calibration.empty()) throw base::InputError((case_dir / "case.json").string() + " names no calibration");
  io::Calibration calibration = io::ReadCalibration(case_dir / m.calibration);
  if (!calibration.is_stereo())
    throw base::InputError((case_dir / m.calibration).string() + ": " + command +
                           " needs a stereo calibration (this one has one eye)");
  if (m.live_video.empty() || m.live_video_right.empty())
    throw base::InputError((case_dir / "case.json").string() + ": " + command +
                           " needs the live video of both eyes (live_video, live_video_right)");
  io::VideoReader left = io::VideoReader::OpenFile(case_dir / m.live_video);
  io::VideoReader right = io::VideoReader::OpenFile(case_dir / m.live_video_right);
  const io::VideoInfo info = left.info();
  if (right.info().width != info.width || right.info().height != info.height)
    throw base::InputError(m.live_video_right + " is " + std::to_string(right.info().width) + "×" +
                           std::to_string(right.info().height) + " but " + m.live_video + " is " +
                           std::to_string(info.width) + "×" + std::to_string(info.height));
  if (info.frame_count > 0 && start >= info.frame_count)
    throw base::InputError(start_label + " is past the end of " + m.live_video + " (" + std::to_string(info.frame_count) +
                           " frames)");
  return StereoLive{std::move(m), std::move(calibration), std::move(left), std::move(right), info};
}

void ReadStereoFrame(StereoLive* live, int frame, cv::Mat* left, cv::Mat* right) {
  live->left.Seek(frame);
  live->right.Seek(frame);
  if (!live->left.Read(left) || !live->right.Read(right))
    throw base::InputError("frame " + std::to_string(frame) + " of the live videos could not be read");
}

}  // namespace resectar::track
