// The live input of a stereo case; see stereo_live.h.
#include "core/track/stereo_live.h"

#include "core/base/error.h"
#include "core/recon/keyframes.h"

namespace resectar::track {

StereoLive OpenStereoLive(const std::filesystem::path& case_dir, const std::string& command, int start,
                          const std::string& start_label) {
  io::CaseManifest m = io::LoadCase(case_dir);
  if (m.calibration.empty()) throw base::InputError((case_dir / "case.json").string() + " names no calibration");
  io::Calibration calibration = io::ReadCalibration(case_dir / m.calibration);
  if (!calibration.is_stereo())
    throw base::InputError((case_dir / m.calibration).string() + ": " + command +
                           " needs a stereo calibration (this one has one eye)");
  if (m.live_video.empty())
    throw base::InputError((case_dir / "case.json").string() + ": " + command +
                           " needs the live video of both eyes (live_video and live_video_right, or one side-by-side video)");
  io::VideoReader left = io::VideoReader::OpenFile(case_dir / m.live_video);
  io::VideoInfo info = left.info();
  const int cw = calibration.left.width, ch = calibration.left.height;
  const bool side_by_side = m.live_video_right.empty() && info.width == 2 * cw && info.height == ch;
  if (m.live_video_right.empty() && !side_by_side)
    throw base::InputError((case_dir / "case.json").string() + ": " + command +
                           " needs the live video of both eyes: there is no live_video_right, and " + m.live_video + " (" +
                           std::to_string(info.width) + "×" + std::to_string(info.height) +
                           " px) is not a side-by-side pair of the calibration's " + std::to_string(cw) + "×" +
                           std::to_string(ch) + " px eyes");
  std::optional<io::VideoReader> right;
  if (side_by_side) {
    info.width /= 2;
  } else {
    right = io::VideoReader::OpenFile(case_dir / m.live_video_right);
    if (right->info().width != info.width || right->info().height != info.height)
      throw base::InputError(m.live_video_right + " is " + std::to_string(right->info().width) + "×" +
                             std::to_string(right->info().height) + " but " + m.live_video + " is " +
                             std::to_string(info.width) + "×" + std::to_string(info.height));
  }
  if (info.frame_count > 0 && start >= info.frame_count)
    throw base::InputError(start_label + " is past the end of " + m.live_video + " (" + std::to_string(info.frame_count) +
                           " frames)");
  StereoLive live{std::move(m), std::move(calibration), std::move(left), std::move(right), info};
  live.side_by_side = side_by_side;
  return live;
}

StereoLive::Read StereoLive::Next(cv::Mat* left_eye, cv::Mat* right_eye) {
  if (side_by_side) {
    cv::Mat both;
    if (!left.Read(&both)) return Read::kEnd;
    recon::SplitStereoFrame(both, recon::StereoLayout::kSideBySide, left_eye, right_eye);
    return Read::kFrame;
  }
  if (!left.Read(left_eye)) return Read::kEnd;
  if (!right->Read(right_eye)) return Read::kRightEnded;
  return Read::kFrame;
}

std::vector<std::string> StereoLive::Files() const {
  std::vector<std::string> files{manifest.calibration, manifest.live_video};
  if (!side_by_side) files.push_back(manifest.live_video_right);
  return files;
}

void ReadStereoFrame(StereoLive* live, int frame, cv::Mat* left, cv::Mat* right) {
  live->left.Seek(frame);
  if (!live->side_by_side) live->right->Seek(frame);
  if (live->Next(left, right) != StereoLive::Read::kFrame)
    throw base::InputError("frame " + std::to_string(frame) + " of the live videos could not be read");
}

}  // namespace resectar::track
