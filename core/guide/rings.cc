#include "core/guide/rings.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "core/base/options.h"
#include "core/geometry/rasterizer.h"

namespace resectar::guide {

bool RingOptions::Check() const {
  RESECTAR_CHECK_OPTION(resolution >= 64 && resolution <= 8192);
  RESECTAR_CHECK_OPTION(window_factor >= 1.0 && window_factor <= 4.0);
  RESECTAR_CHECK_OPTION(spacing_mm > 0 && min_loop_mm >= 0);
  return true;
}

const char* RingStatusName(RingStatus s) {
  switch (s) {
    case RingStatus::kOk: return "ok";
    case RingStatus::kOffOrgan: return "off_organ";
    case RingStatus::kBlocked: return "blocked";
    case RingStatus::kNoRegion: return "no_region";
  }
  return "unknown";
}

namespace {

double LoopLength(const RingLoop& loop) {
  double l = 0;
  for (std::size_t i = 0; i < loop.size(); ++i) l += (loop[(i + 1) % loop.size()] - loop[i]).norm();
  return l;
}

// Resamples a closed polyline at (about) equal arc-length steps.
RingLoop Resample(const RingLoop& loop, double spacing) {
  const double total = LoopLength(loop);
  const int n = std::max(3, static_cast<int>(std::lround(total / spacing)));
  const double step = total / n;
  RingLoop out;
  out.reserve(n);
  double at = 0.0;  // arc length at the start of segment i
  std::size_t i = 0;
  for (int k = 0; k < n; ++k) {
    const double want = k * step;
    while (i < loop.size()) {
      const double seg = (loop[(i + 1) % loop.size()] - loop[i]).norm();
      if (at + seg >= want || i + 1 == loop.size()) {
        const double u = seg > 0 ? std::clamp((want - at) / seg, 0.0, 1.0) : 0.0;
        out.push_back(loop[i] + u * (loop[(i + 1) % loop.size()] - loop[i]));
        break;
      }
      at += seg;
      ++i;
    }
  }
  return out;
}

}  // namespace

RingResult ComputeGuidanceRing(const geometry::TriMesh& organ, const geometry::TriMesh& margin,
                               const Eigen::Vector3d& port,
                               const std::vector<const geometry::TriMesh*>& obstacles,
                               const RingOptions& options) {
  base::CheckOptions(options, "guidance ring");
  RingResult result;
  if (margin.V.rows() == 0 || organ.V.rows() == 0) {
    result.message = "empty organ or margin surface";
    return result;
  }
  // A virtual camera at the port looking at the margin, its window fitted to the margin.
  const Eigen::Vector3d centre = margin.V.colwise().mean().transpose();
  if ((centre - port).norm() < 1e-6) {
    result.message = "the port is at the margin's centre";
    return result;
  }
  const Eigen::Isometry3d camera_from_world = geometry::CameraLookingAt(port, centre);
  double extent = 0.0;  // largest tan of the angle off the axis
  for (Eigen::Index i = 0; i < margin.V.rows(); ++i) {
    const Eigen::Vector3d p = camera_from_world * Eigen::Vector3d(margin.V.row(i).transpose());
    if (p.z() <= 1e-3) {
      result.message = "the port lies inside or beside the margin";
      return result;
    }
    extent = std::max({extent, std::abs(p.x() / p.z()), std::abs(p.y() / p.z())});
  }
  geometry::PinholeCamera camera;
  camera.width = camera.height = options.resolution;
  camera.cx = camera.cy = 0.5 * (options.resolution - 1);
  camera.fx = camera.fy = 0.5 * options.resolution / (extent * options.window_factor);
  geometry::RasterOptions raster;
  raster.near_mm = 1e-3;
  geometry::RenderBuffers organ_buf, margin_buf, obstacle_buf;
  geometry::Rasterize(organ, camera_from_world, camera, &organ_buf, raster);
  geometry::Rasterize(margin, camera_from_world, camera, &margin_buf, raster);
  // The margin's near depth per pixel is its rendered depth (both sides drawn, nearest wins).
  const int n = options.resolution;
  cv::Mat region = cv::Mat::zeros(n, n, CV_8U);
  std::vector<float> obstacle_depth(static_cast<std::size_t>(n) * n, std::numeric_limits<float>::infinity());
  for (const geometry::TriMesh* o : obstacles) {
    if (!o || o->V.rows() == 0) continue;
    geometry::Rasterize(*o, camera_from_world, camera, &obstacle_buf, raster);
    for (std::size_t k = 0; k < obstacle_depth.size(); ++k) obstacle_depth[k] = std::min(obstacle_depth[k], obstacle_buf.depth[k]);
  }
  long long margin_px = 0, off_px = 0, region_px = 0, blocked_px = 0;
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      const std::size_t k = organ_buf.index(x, y);
      if (margin_buf.face[k] < 0) continue;
      ++margin_px;
      if (organ_buf.face[k] < 0) {
        ++off_px;
        continue;
      }
      region.at<unsigned char>(y, x) = 255;
      ++region_px;
      if (obstacle_depth[k] < margin_buf.depth[k]) ++blocked_px;
    }
  if (region_px == 0) {
    result.message = "no organ surface lies in front of the margin from this port";
    return result;
  }
  result.off_organ_fraction = static_cast<double>(off_px) / margin_px;
  result.blocked_fraction = static_cast<double>(blocked_px) / region_px;
  // Contours of the region (outer boundaries and holes), each pixel lifted to the organ surface.
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(region, contours, cv::RETR_LIST, cv::CHAIN_APPROX_NONE);
  for (const auto& c : contours) {
    RingLoop loop;
    loop.reserve(c.size());
    for (const cv::Point& p : c) loop.push_back(geometry::SurfacePoint(organ, organ_buf, p.x, p.y));
    if (loop.size() < 3 || LoopLength(loop) < options.min_loop_mm) continue;
    result.loops.push_back(Resample(loop, options.spacing_mm));
  }
  std::sort(result.loops.begin(), result.loops.end(),
            [](const RingLoop& a, const RingLoop& b) { return LoopLength(a) > LoopLength(b); });
  for (const auto& l : result.loops) result.perimeter_mm += LoopLength(l);
  // A few stray pixels at a grazing silhouette do not make a tumour unreachable.
  if (result.off_organ_fraction > 0.002) {
    result.status = RingStatus::kOffOrgan;
    result.message = "part of the tool path through the margin misses the organ (" +
                     std::to_string(static_cast<int>(std::lround(100 * result.off_organ_fraction))) +
                     " % of the margin's projection)";
  } else if (result.blocked_fraction > 0.002) {
    result.status = RingStatus::kBlocked;
    result.message = "another structure lies between the port and the margin (" +
                     std::to_string(static_cast<int>(std::lround(100 * result.blocked_fraction))) +
                     " % of the ring's region)";
  } else if (result.loops.empty()) {
    result.status = RingStatus::kNoRegion;
    result.message = "the region is too small for a ring";
  } else {
    result.status = RingStatus::kOk;
    result.message = std::to_string(result.loops.size()) + " loop(s), perimeter " +
                     std::to_string(static_cast<int>(std::lround(result.perimeter_mm))) + " mm";
  }
  return result;
}

}  // namespace resectar::guide
