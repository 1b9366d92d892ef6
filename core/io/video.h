// Video input (files and camera devices) through OpenCV's videoio, with the errors a user
// needs: a missing file, a file no installed codec can decode, a device that will not open.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include <opencv2/core.hpp>

namespace cv {
class VideoCapture;
}

namespace resectar::io {

struct VideoInfo {
  int width = 0, height = 0;  // [px]
  double fps = 0.0;           // frames per second as the container states it
  std::int64_t frame_count = 0;  // -1 for live devices
  std::string codec;          // FourCC, e.g. "avc1", "MJPG"
  double duration_s() const { return fps > 0 && frame_count > 0 ? frame_count / fps : 0.0; }
};

class VideoReader {
 public:
  // Opens a video file; throws IoError (missing) or FormatError (cannot be decoded). The first
  // frame is decoded once to be sure the codec works.
  static VideoReader OpenFile(const std::filesystem::path& path);
  // Opens camera device N (/dev/videoN); throws IoError.
  static VideoReader OpenDevice(int index);

  VideoReader(VideoReader&&) noexcept;
  VideoReader& operator=(VideoReader&&) noexcept;
  ~VideoReader();

  const VideoInfo& info() const { return info_; }
  bool is_device() const { return is_device_; }
  // Index of the frame the next Read() returns.
  std::int64_t position() const { return position_; }
  // Seeks so that the next Read() returns frame `index` (files only). Throws InputError when
  // out of range, FormatError when the container does not allow it.
  void Seek(std::int64_t index);
  // Reads the next frame (BGR, 8-bit); false at the end of a file.
  bool Read(cv::Mat* frame);

 private:
  VideoReader() = default;
  std::unique_ptr<cv::VideoCapture> capture_;
  VideoInfo info_;
  std::string source_;
  bool is_device_ = false;
  std::int64_t position_ = 0;
};

bool IsVideoExtension(const std::string& lower_extension);  // mp4, avi, mkv, mov, m4v, webm, mpg

}  // namespace resectar::io
