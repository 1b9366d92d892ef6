// Contour fragments from the operator's rough strokes (core paper §2.3, DESIGN.md §4): each
// stroke is snapped to the image's edges with OpenCV's intelligent scissors
// (cv::segmentation::IntelligentScissorsMB), guided by the stroke: the scissors' edge costs are
// kept only in a band around it, so the path follows the organ's silhouette the operator meant
// and not a stronger edge elsewhere. Pixels are those of the undistorted keyframe image.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/io/annotations.h"

namespace resectar::reg {

struct SnapOptions {
  double band_px = 8.0;      // how far from the stroke the edge may be [px]
  double segment_px = 60.0;  // the stroke is snapped in pieces of about this length [px]
  bool Check() const;
};

// The refined fragment of one stroke: a connected pixel path along the edge (≥ 2 points), or
// empty when the stroke is shorter than 2 px.
io::Polyline2d SnapStroke(const cv::Mat& bgr, const io::Polyline2d& stroke, const SnapOptions& options = {});

// Every stroke of a keyframe.
std::vector<io::Polyline2d> SnapStrokes(const cv::Mat& bgr, const std::vector<io::Polyline2d>& strokes,
                                        const SnapOptions& options = {});

}  // namespace resectar::reg
