#include "core/recon/keyframes.h"

#include <cstdio>
#include <limits>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/options.h"
#include "core/io/video.h"

namespace resectar::recon {

namespace fs = std::filesystem;

bool KeyframeOptions::Check() const {
  RESECTAR_CHECK_OPTION(intervals >= 2 && intervals <= 500);
  RESECTAR_CHECK_OPTION(sad_scale > 0.05 && sad_scale <= 1.0);
  return true;
}

void SplitStereoFrame(const cv::Mat& frame, StereoLayout layout, cv::Mat* left, cv::Mat* right) {
  if (layout == StereoLayout::kSideBySide) {
    const int w = frame.cols / 2;
    *left = frame(cv::Rect(0, 0, w, frame.rows)).clone();
    *right = frame(cv::Rect(w, 0, w, frame.rows)).clone();
  } else if (layout == StereoLayout::kInterlaced) {
    // Even rows left, odd rows right, each stretched back to full height.
    cv::Mat l(frame.rows / 2, frame.cols, frame.type()), r(frame.rows / 2, frame.cols, frame.type());
    for (int y = 0; y < frame.rows / 2; ++y) {
      frame.row(2 * y).copyTo(l.row(y));
      frame.row(2 * y + 1).copyTo(r.row(y));
    }
    cv::resize(l, *left, cv::Size(frame.cols, 2 * (frame.rows / 2)), 0, 0, cv::INTER_LINEAR);
    cv::resize(r, *right, cv::Size(frame.cols, 2 * (frame.rows / 2)), 0, 0, cv::INTER_LINEAR);
  } else {
    *left = frame;
    right->release();
  }
}

std::string KeyframeImageName(int frame) {
  char name[32];
  std::snprintf(name, sizeof(name), "kf_%06d.png", frame);
  return name;
}

int FrameFromImageName(const std::string& name) {
  int frame = -1;
  char tail[8] = {0};
  if (std::sscanf(name.c_str(), "kf_%d.%4s", &frame, tail) == 2 && std::string(tail) == "png") return frame;
  return -1;
}

double TextureStrength(const cv::Mat& bgr) {
  // Corners that survive a slight blur (so sensor noise does not count), per megapixel.
  cv::Mat g;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  cv::GaussianBlur(g, g, cv::Size(0, 0), 1.0);
  std::vector<cv::KeyPoint> corners;
  cv::FAST(g, corners, 3, true);
  return corners.size() / (g.total() / 1e6);
}

std::vector<Keyframe> SelectKeyframes(const fs::path& video_path, const io::Calibration& calibration,
                                      const KeyframeOptions& options, StereoLayout layout,
                                      const fs::path& right_video, const base::Progress& progress,
                                      const FrameVisitor& on_frame) {
  base::CheckOptions(options, "keyframe");
  io::VideoReader video = io::VideoReader::OpenFile(video_path);
  std::unique_ptr<io::VideoReader> right;
  if (layout == StereoLayout::kTwoFiles) right = std::make_unique<io::VideoReader>(io::VideoReader::OpenFile(right_video));
  const std::int64_t n = video.info().frame_count;
  if (n < options.intervals) {
    throw base::InputError(video_path.string() + ": the video has " + std::to_string(n) + " frames, fewer than the " +
                           std::to_string(options.intervals) + " keyframe intervals asked (--keyframes)");
  }
  if (right && right->info().frame_count != n) {
    throw base::InputError(right_video.string() + ": the right-eye video has " + std::to_string(right->info().frame_count) +
                           " frames, the left one " + std::to_string(n) + "; the two must be frame-synchronous");
  }
  // Pass 1: the difference score of every frame to the next (the last frame's: to the previous).
  std::vector<double> score(static_cast<std::size_t>(n), std::numeric_limits<double>::infinity());
  cv::Mat frame, left, right_img, small, prev;
  for (std::int64_t i = 0; i < n; ++i) {
    if (i % 16 == 0) {
      progress.Report(0.8 * static_cast<double>(i) / n, "choosing keyframes");
      progress.ThrowIfCancelled();
    }
    if (!video.Read(&frame)) {
      throw base::FormatError(video_path.string(), "ends at frame " + std::to_string(i) + " although it states " + std::to_string(n));
    }
    SplitStereoFrame(frame, layout == StereoLayout::kTwoFiles ? StereoLayout::kMono : layout, &left, &right_img);
    if (on_frame && right && !right->Read(&right_img)) {
      throw base::FormatError(right_video.string(), "ends at frame " + std::to_string(i));
    }
    if (i == 0 && (left.cols != calibration.left.width || left.rows != calibration.left.height)) {
      throw base::InputError(video_path.string() + ": frames are " + std::to_string(left.cols) + "×" +
                             std::to_string(left.rows) + " but the calibration is for " +
                             std::to_string(calibration.left.width) + "×" + std::to_string(calibration.left.height));
    }
    if (on_frame) on_frame(static_cast<int>(i), left, right_img);
    cv::Mat grey;
    cv::cvtColor(left, grey, cv::COLOR_BGR2GRAY);
    cv::resize(grey, small, cv::Size(), options.sad_scale, options.sad_scale, cv::INTER_AREA);
    if (i > 0) {
      const double sad = cv::norm(small, prev, cv::NORM_L1) / static_cast<double>(small.total());
      score[i - 1] = sad;
      if (i == n - 1) score[i] = sad;
    }
    prev = small.clone();
  }
  // Pass 2: the best frame of each interval (+ the extra one).
  std::vector<int> chosen;
  for (int k = 0; k < options.intervals; ++k) {
    const std::int64_t a = k * n / options.intervals, b = (k + 1) * n / options.intervals;
    std::int64_t best = a;
    for (std::int64_t i = a; i < b; ++i) {
      if (score[i] < score[best]) best = i;
    }
    chosen.push_back(static_cast<int>(best));
  }
  const bool extra = options.extra_frame >= 0 && options.extra_frame < n &&
                     std::find(chosen.begin(), chosen.end(), options.extra_frame) == chosen.end();
  if (extra) chosen.push_back(options.extra_frame);
  std::sort(chosen.begin(), chosen.end());
  chosen.erase(std::unique(chosen.begin(), chosen.end()), chosen.end());
  // Pass 3: decode and undistort the chosen frames (same camera matrix, zero distortion).
  const cv::Mat K = io::CameraMatrix(calibration.left), D = io::DistortionRow(calibration.left);
  cv::Mat KR, DR;
  if (layout != StereoLayout::kMono) {
    if (!calibration.is_stereo()) throw base::InputError("a stereo video needs a stereo calibration (camera_matrix_right, R, T)");
    KR = io::CameraMatrix(*calibration.right);
    DR = io::DistortionRow(*calibration.right);
  }
  std::vector<Keyframe> out;
  for (std::size_t c = 0; c < chosen.size(); ++c) {
    progress.Report(0.8 + 0.2 * c / chosen.size(), "undistorting keyframes");
    Keyframe kf;
    kf.frame = chosen[c];
    kf.time_s = video.info().fps > 0 ? kf.frame / video.info().fps : 0.0;
    kf.score = score[kf.frame];
    kf.forced = extra && kf.frame == options.extra_frame;
    video.Seek(kf.frame);
    if (!video.Read(&frame)) throw base::FormatError(video_path.string(), "cannot decode frame " + std::to_string(kf.frame));
    SplitStereoFrame(frame, layout == StereoLayout::kTwoFiles ? StereoLayout::kMono : layout, &left, &right_img);
    if (layout == StereoLayout::kTwoFiles) {
      right->Seek(kf.frame);
      if (!right->Read(&right_img)) throw base::FormatError(right_video.string(), "cannot decode frame " + std::to_string(kf.frame));
    }
    cv::undistort(left, kf.image, K, D, K);
    if (!right_img.empty()) cv::undistort(right_img, kf.image_right, KR, DR, KR);
    out.push_back(std::move(kf));
  }
  progress.Report(1.0, "keyframes chosen");
  return out;
}

}  // namespace resectar::recon
