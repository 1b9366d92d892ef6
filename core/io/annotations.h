// The operator's input for the keyframes (DESIGN.md §3, core paper §2.3): contour strokes and
// their refined fragments, the initialisation correspondences, and the crop lasso, in
// annotations/{contours,init,crop}.json. Pixels are those of the undistorted keyframe image in
// the OpenCV convention ((0, 0) = centre of the top-left pixel); a keyframe is named by its
// exploration-video frame index. A person's files and `annotate --simulate`'s are the same.
#pragma once

#include <filesystem>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace resectar::io {

using Polyline2d = std::vector<Eigen::Vector2d>;  // [px]

struct ContourKeyframe {
  int frame = -1;
  std::vector<Polyline2d> strokes;    // rough, as drawn
  std::vector<Polyline2d> fragments;  // refined (snapped to edges); empty until register
};

struct ContourAnnotations {
  std::vector<ContourKeyframe> keyframes;
};

struct InitPair {
  Eigen::Vector3d model_mm = Eigen::Vector3d::Zero();  // pre-operative frame [mm]
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();     // [px]
  std::string label;                                   // optional, for people
};

struct InitAnnotations {
  int frame = -1;  // the keyframe the pixels are in
  std::vector<InitPair> pairs;
};

struct CropLasso {
  int frame = -1;
  Polyline2d polygon;  // closed (the last vertex connects to the first) [px]
};

struct CropAnnotations {
  std::vector<CropLasso> lassos;
};

// What the annotations must agree with: the image size and, when known, the keyframes.
struct AnnotationContext {
  int width = 0, height = 0;  // [px]
  std::set<int> keyframes;    // empty: any frame in [0, frame_count)
  int frame_count = 0;        // exploration frames (0: unknown)
};

constexpr int kAnnotationSchemaVersion = 1;

// Parse + validate; throw base::FormatError naming `source` and the field (e.g.
// "pairs[2].pixel"): missing or non-finite numbers, pixels outside the image, frames that are
// not keyframes, fewer than 4 or degenerate (collinear, repeated) initialisation pairs, strokes
// of one point, lassos with fewer than 3 vertices, no area or crossing edges.
ContourAnnotations ParseContours(const nlohmann::json& j, const std::string& source, const AnnotationContext& c);
InitAnnotations ParseInit(const nlohmann::json& j, const std::string& source, const AnnotationContext& c);
CropAnnotations ParseCrop(const nlohmann::json& j, const std::string& source, const AnnotationContext& c);

nlohmann::json ToJson(const ContourAnnotations& a);
nlohmann::json ToJson(const InitAnnotations& a);
nlohmann::json ToJson(const CropAnnotations& a);

// File forms (ReadJsonFile errors name the file; writes are atomic).
ContourAnnotations ReadContours(const std::filesystem::path& path, const AnnotationContext& c);
InitAnnotations ReadInit(const std::filesystem::path& path, const AnnotationContext& c);
CropAnnotations ReadCrop(const std::filesystem::path& path, const AnnotationContext& c);
void WriteAnnotation(const std::filesystem::path& path, const nlohmann::json& j);

// The context of a case: image size from its calibration, keyframes from
// keyframes/keyframes.json when it exists, else the exploration video's frame count.
AnnotationContext CaseAnnotationContext(const std::filesystem::path& case_dir);

// True when polygon edges cross (non-adjacent edges intersect).
bool PolygonSelfIntersects(const Polyline2d& polygon);

}  // namespace resectar::io
