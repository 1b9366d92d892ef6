#include "core/io/video.h"

#include <cstdlib>

#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::io {

bool IsVideoExtension(const std::string& e) {
  return e == "mp4" || e == "avi" || e == "mkv" || e == "mov" || e == "m4v" || e == "webm" ||
         e == "mpg" || e == "mpeg";
}

namespace {
// FFmpeg prints its own diagnostics ("moov atom not found") to stderr; ours say the same in
// one line naming the file. A user who wants FFmpeg's can set OPENCV_FFMPEG_LOGLEVEL.
void QuietFfmpeg() {
  static const bool once = [] {
    // OpenCV reads this in our own process when its FFmpeg backend starts: it configures a
    // library we link, not a program we run, so it cannot go through ProcessOptions.
    ::setenv("OPENCV_FFMPEG_LOGLEVEL", "-8", /*overwrite=*/0);  // AV_LOG_QUIET
    return true;
  }();
  (void)once;
}

std::string FourCC(double code) {
  const int c = static_cast<int>(code);
  std::string s;
  for (int k = 0; k < 4; ++k) {
    const char ch = static_cast<char>((c >> (8 * k)) & 0xff);
    s += (ch >= 32 && ch < 127) ? ch : '?';
  }
  return s;
}
}  // namespace

VideoReader::VideoReader(VideoReader&&) noexcept = default;
VideoReader& VideoReader::operator=(VideoReader&&) noexcept = default;
VideoReader::~VideoReader() = default;

VideoReader VideoReader::OpenFile(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw base::IoError(path.string(), std::filesystem::exists(path, ec) ? "not a file"
                                                                        : "file not found");
  }
  if (std::filesystem::file_size(path, ec) == 0) throw base::FormatError(path.string(), "file is empty");
  QuietFfmpeg();
  VideoReader r;
  r.source_ = path.string();
  r.capture_ = std::make_unique<cv::VideoCapture>();
  try {
    r.capture_->open(path.string(), cv::CAP_FFMPEG);
  } catch (const cv::Exception&) {
  }
  if (!r.capture_->isOpened()) {
    throw base::FormatError(path.string(), "cannot be opened as a video (unknown container or "
                                           "no installed codec can decode it)");
  }
  r.info_.width = static_cast<int>(r.capture_->get(cv::CAP_PROP_FRAME_WIDTH));
  r.info_.height = static_cast<int>(r.capture_->get(cv::CAP_PROP_FRAME_HEIGHT));
  r.info_.fps = r.capture_->get(cv::CAP_PROP_FPS);
  r.info_.frame_count = static_cast<std::int64_t>(r.capture_->get(cv::CAP_PROP_FRAME_COUNT));
  r.info_.codec = FourCC(r.capture_->get(cv::CAP_PROP_FOURCC));
  cv::Mat first;
  if (!r.capture_->read(first) || first.empty()) {
    throw base::FormatError(path.string(), "opens but no frame can be decoded (codec '" +
                                               r.info_.codec + "' unsupported or file corrupt)");
  }
  r.capture_->set(cv::CAP_PROP_POS_FRAMES, 0);
  if (r.info_.width <= 0) r.info_.width = first.cols;
  if (r.info_.height <= 0) r.info_.height = first.rows;
  return r;
}

VideoReader VideoReader::OpenDevice(int index) {
  VideoReader r;
  r.source_ = "/dev/video" + std::to_string(index);
  r.is_device_ = true;
  r.capture_ = std::make_unique<cv::VideoCapture>();
  try {
    r.capture_->open(index, cv::CAP_V4L2);
  } catch (const cv::Exception&) {
  }
  if (!r.capture_->isOpened()) {
    throw base::IoError(r.source_, "camera device cannot be opened (missing, busy or no access)");
  }
  r.info_.width = static_cast<int>(r.capture_->get(cv::CAP_PROP_FRAME_WIDTH));
  r.info_.height = static_cast<int>(r.capture_->get(cv::CAP_PROP_FRAME_HEIGHT));
  r.info_.fps = r.capture_->get(cv::CAP_PROP_FPS);
  r.info_.frame_count = -1;
  r.info_.codec = FourCC(r.capture_->get(cv::CAP_PROP_FOURCC));
  return r;
}

void VideoReader::Seek(std::int64_t index) {
  if (is_device_) throw base::InputError(source_ + ": a live camera cannot seek");
  if (index < 0 || (info_.frame_count > 0 && index >= info_.frame_count)) {
    throw base::InputError(source_ + ": frame " + std::to_string(index) + " is out of range (0.." +
                           std::to_string(info_.frame_count - 1) + ")");
  }
  if (!capture_->set(cv::CAP_PROP_POS_FRAMES, static_cast<double>(index))) {
    throw base::FormatError(source_, "the container does not allow seeking");
  }
  position_ = index;
}

bool VideoReader::Read(cv::Mat* frame) {
  if (!capture_->read(*frame) || frame->empty()) return false;
  ++position_;
  return true;
}

}  // namespace resectar::io
