#include "core/reg/contours.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>
#include <opencv2/imgproc/segmentation.hpp>

#include "core/base/options.h"

namespace resectar::reg {

bool SnapOptions::Check() const {
  RESECTAR_CHECK_OPTION(band_px >= 1 && band_px <= 50);
  RESECTAR_CHECK_OPTION(segment_px >= 10);
  return true;
}

namespace {

// The stroke resampled at 1 px steps.
std::vector<cv::Point2d> Densify(const io::Polyline2d& stroke) {
  std::vector<cv::Point2d> out;
  for (std::size_t i = 0; i + 1 < stroke.size(); ++i) {
    const Eigen::Vector2d a = stroke[i], b = stroke[i + 1];
    const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm())));
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector2d p = a + (b - a) * (static_cast<double>(k) / n);
      out.emplace_back(p.x(), p.y());
    }
  }
  if (!stroke.empty()) out.emplace_back(stroke.back().x(), stroke.back().y());
  return out;
}

}  // namespace

std::vector<io::Polyline2d> SnapStrokes(const cv::Mat& bgr, const std::vector<io::Polyline2d>& strokes,
                                        const SnapOptions& options) {
  base::CheckOptions(options, "contour snapping");
  // Edge features once per image: Canny edges (non-edge cost), gradient direction and a
  // magnitude cost in [0, 1] (0 on the strongest edges).
  cv::Mat grey, dx, dy, mag, edges;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cv::GaussianBlur(grey, grey, cv::Size(0, 0), 1.0);
  cv::Sobel(grey, dx, CV_32F, 1, 0);
  cv::Sobel(grey, dy, CV_32F, 0, 1);
  cv::magnitude(dx, dy, mag);
  cv::Canny(grey, edges, 20, 60);
  double max_mag = 0;
  cv::minMaxLoc(mag, nullptr, &max_mag);
  std::vector<io::Polyline2d> out;
  for (const io::Polyline2d& stroke : strokes) {
    const std::vector<cv::Point2d> dense = Densify(stroke);
    if (dense.size() < 2) {
      out.emplace_back();
      continue;
    }
    // Work in the stroke's bounding box (grown by the band): the scissors' shortest-path maps
    // are built over the whole image they get.
    double x0 = 1e18, y0 = 1e18, x1 = -1e18, y1 = -1e18;
    for (const auto& p : dense) {
      x0 = std::min(x0, p.x);
      y0 = std::min(y0, p.y);
      x1 = std::max(x1, p.x);
      y1 = std::max(y1, p.y);
    }
    const int pad = static_cast<int>(std::ceil(options.band_px)) + 2;
    const cv::Rect roi = cv::Rect(cv::Point(static_cast<int>(std::floor(x0)) - pad, static_cast<int>(std::floor(y0)) - pad),
                                  cv::Point(static_cast<int>(std::ceil(x1)) + pad + 1, static_cast<int>(std::ceil(y1)) + pad + 1)) &
                         cv::Rect(0, 0, grey.cols, grey.rows);
    if (roi.width < 2 || roi.height < 2) {
      out.emplace_back();
      continue;
    }
    const cv::Point2d origin(roi.x, roi.y);
    cv::Mat band = cv::Mat::zeros(roi.size(), CV_8U);
    std::vector<cv::Point> poly;
    for (const auto& p : dense) poly.emplace_back(cvRound(p.x - origin.x), cvRound(p.y - origin.y));
    cv::polylines(band, std::vector<std::vector<cv::Point>>{poly}, false, cv::Scalar(255),
                  static_cast<int>(2 * options.band_px + 1));
    const cv::Mat g = grey(roi), m_roi = mag(roi), dx_roi = dx(roi), dy_roi = dy(roi), e_roi = edges(roi);
    cv::Mat non_edge(roi.size(), CV_8U), direction(roi.size(), CV_32FC2), cost(roi.size(), CV_32F);
    for (int y = 0; y < roi.height; ++y)
      for (int x = 0; x < roi.width; ++x) {
        const bool in = band.at<unsigned char>(y, x) != 0;
        const float m = m_roi.at<float>(y, x);
        non_edge.at<unsigned char>(y, x) = in && e_roi.at<unsigned char>(y, x) ? 0 : 1;
        cost.at<float>(y, x) = in && max_mag > 0 ? 1.0f - static_cast<float>(m / max_mag) : 1.0f;
        direction.at<cv::Vec2f>(y, x) =
            m > 1e-6f ? cv::Vec2f(dx_roi.at<float>(y, x) / m, dy_roi.at<float>(y, x) / m) : cv::Vec2f(1, 0);
      }
    // Anchor points along the stroke, each moved to the strongest gradient within the band
    // (ROI coordinates).
    auto anchor = [&](const cv::Point2d& p) {
      const int cx = std::clamp(cvRound(p.x - origin.x), 0, roi.width - 1), cy = std::clamp(cvRound(p.y - origin.y), 0, roi.height - 1);
      cv::Point best(cx, cy);
      float best_mag = -1;
      const int r = static_cast<int>(options.band_px);
      for (int dyy = -r; dyy <= r; ++dyy)
        for (int dxx = -r; dxx <= r; ++dxx) {
          const int x = cx + dxx, y = cy + dyy;
          if (x < 0 || y < 0 || x >= roi.width || y >= roi.height || dxx * dxx + dyy * dyy > r * r) continue;
          if (m_roi.at<float>(y, x) > best_mag) {
            best_mag = m_roi.at<float>(y, x);
            best = cv::Point(x, y);
          }
        }
      return best;
    };
    const int step = std::max(2, static_cast<int>(options.segment_px));
    std::vector<cv::Point> anchors;
    std::vector<std::size_t> anchor_at;  // the dense stroke index of each anchor
    for (std::size_t i = 0; i < dense.size(); i += step) {
      anchors.push_back(anchor(dense[i]));
      anchor_at.push_back(i);
    }
    anchors.push_back(anchor(dense.back()));
    anchor_at.push_back(dense.size() - 1);
    io::Polyline2d fragment;
    for (std::size_t k = 0; k + 1 < anchors.size(); ++k) {
      if (anchors[k] == anchors[k + 1]) continue;
      // Each piece's shortest path is searched in the box of its own stretch of the stroke and
      // band (and its two anchors), not the whole stroke's: outside the band every pixel costs
      // the maximum, and a map over the whole stroke's box for each of a long stroke's pieces
      // made snapping most of the registration's set-up time.
      cv::Rect box = cv::Rect(anchors[k], cv::Size(1, 1)) | cv::Rect(anchors[k + 1], cv::Size(1, 1));
      for (std::size_t i = anchor_at[k]; i <= anchor_at[k + 1]; ++i) {
        box |= cv::Rect(cvRound(dense[i].x - origin.x), cvRound(dense[i].y - origin.y), 1, 1);
      }
      box = cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) & cv::Rect(0, 0, roi.width, roi.height);
      cv::segmentation::IntelligentScissorsMB tool;
      tool.applyImageFeatures(non_edge(box), direction(box), cost(box), g(box));
      tool.buildMap(anchors[k] - box.tl());
      std::vector<cv::Point> path;
      // The path as getContour gives it runs from the map's source (this anchor) to the target.
      tool.getContour(anchors[k + 1] - box.tl(), path, false);
      for (std::size_t i = fragment.empty() ? 0 : 1; i < path.size(); ++i) {
        fragment.emplace_back(path[i].x + box.x + origin.x, path[i].y + box.y + origin.y);
      }
    }
    out.push_back(std::move(fragment));
  }
  return out;
}

io::Polyline2d SnapStroke(const cv::Mat& bgr, const io::Polyline2d& stroke, const SnapOptions& options) {
  return SnapStrokes(bgr, {stroke}, options).front();
}

}  // namespace resectar::reg
