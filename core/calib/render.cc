#include "core/calib/render.h"

#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/calib/calibrate.h"

namespace resectar::calib {

cv::Mat RenderPatternView(const Pattern& pattern, const io::CameraIntrinsics& camera, const cv::Matx33d& R,
                          const cv::Vec3d& t, const RenderSettings& s, const cv::Mat& printed_in) {
  const cv::Mat printed = printed_in.empty() ? DrawPattern(pattern, s.px_per_mm) : printed_in;
  const int w = camera.width, h = camera.height;
  std::vector<cv::Point2f> pixels;
  pixels.reserve(static_cast<std::size_t>(w) * h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) pixels.emplace_back(static_cast<float>(u), static_cast<float>(v));
  std::vector<cv::Point2f> normalised;
  cv::undistortPoints(pixels, normalised, CameraMatrix(camera), DistortionRow(camera), cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 30, 1e-12));
  const cv::Matx33d Rt = R.t();
  const cv::Vec3d origin = -(Rt * t);  // the camera centre in the board frame
  const cv::Point2d offset = PrintOffsetMm(pattern);
  cv::Mat map_x(h, w, CV_32F), map_y(h, w, CV_32F);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const cv::Point2f n = normalised[static_cast<std::size_t>(v) * w + u];
      const cv::Vec3d dir = Rt * cv::Vec3d(n.x, n.y, 1.0);
      float mx = -1e6f, my = -1e6f;
      if (std::abs(dir[2]) > 1e-12) {
        const double lambda = -origin[2] / dir[2];
        if (lambda > 0) {
          const double bx = origin[0] + lambda * dir[0], by = origin[1] + lambda * dir[1];
          // Pattern pixel i covers [i, i+1) / px_per_mm; its centre is at index i.
          mx = static_cast<float>((bx + offset.x) * s.px_per_mm - 0.5);
          my = static_cast<float>((by + offset.y) * s.px_per_mm - 0.5);
        }
      }
      map_x.at<float>(v, u) = mx;
      map_y.at<float>(v, u) = my;
    }
  }
  // The printed sheet is prefiltered to about one image pixel before it is sampled, so that a
  // print much finer than the image does not alias (edges quantised to print pixels moved the
  // rendered corners by ~0.1 px): σ = half the print pixels per image pixel at the sheet's
  // mean depth.
  cv::Mat sheet;
  printed.convertTo(sheet, CV_32F);
  {
    double depth = 0.0;
    const double W = printed.cols / s.px_per_mm, Hmm = printed.rows / s.px_per_mm;
    for (const cv::Vec3d& corner : {cv::Vec3d(0, 0, 0), cv::Vec3d(W, 0, 0), cv::Vec3d(0, Hmm, 0), cv::Vec3d(W, Hmm, 0)}) {
      depth += 0.25 * (R * (corner - cv::Vec3d(offset.x, offset.y, 0)) + t)[2];
    }
    const double print_px_per_image_px = s.px_per_mm * std::max(1.0, depth) / camera.fx();
    if (print_px_per_image_px > 1.5) cv::GaussianBlur(sheet, sheet, cv::Size(), 0.5 * print_px_per_image_px);
  }
  cv::Mat grey;
  cv::remap(sheet, grey, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(s.background));
  if (s.blur_sigma_px > 0) cv::GaussianBlur(grey, grey, cv::Size(), s.blur_sigma_px);
  if (s.noise_sigma > 0) {
    std::mt19937 rng(s.seed);
    std::normal_distribution<float> noise(0.0f, static_cast<float>(s.noise_sigma));
    for (int v = 0; v < h; ++v) {
      float* row = grey.ptr<float>(v);
      for (int u = 0; u < w; ++u) row[u] += noise(rng);
    }
  }
  cv::Mat grey8, bgr;
  grey.convertTo(grey8, CV_8U);
  cv::cvtColor(grey8, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

std::vector<cv::Point2f> ProjectPattern(const Pattern& pattern, const io::CameraIntrinsics& camera, const cv::Matx33d& R,
                                        const cv::Vec3d& t) {
  std::vector<cv::Point3f> obj;
  for (int id = 0; id < pattern.num_points(); ++id) obj.push_back(pattern.ObjectPoint(id));
  cv::Vec3d rvec;
  cv::Rodrigues(cv::Mat(R), rvec);
  std::vector<cv::Point2f> out;
  cv::projectPoints(obj, rvec, t, CameraMatrix(camera), DistortionRow(camera), out);
  return out;
}

}  // namespace resectar::calib
