// Camera poses in files: trajectories as CSV (DESIGN.md §3: ground_truth/*_camera_from_scene.csv
// — a header line, then `frame,time_s,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz` per frame,
// camera_from_scene with t in mm), and single rigid transforms as 4×4 JSON arrays (row-major).
#pragma once

#include <filesystem>
#include <vector>

#include <string>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

namespace resectar::io {

struct PoseRow {
  int frame = 0;
  double time_s = 0.0;
  Eigen::Isometry3d camera_from_scene = Eigen::Isometry3d::Identity();
};

// Throws base::IoError / FormatError naming the file and the line (wrong column count,
// numbers that do not parse, a rotation that is not one).
std::vector<PoseRow> ReadPoseCsv(const std::filesystem::path& path);

// A rigid transform as [[r00, r01, r02, tx], ..., [0, 0, 0, 1]], and back. The reader throws
// base::FormatError naming `source` and `field` when it is not a 4×4 (or 3×4) numeric array.
nlohmann::json TransformJson(const Eigen::Isometry3d& T);
Eigen::Isometry3d TransformFromJson(const nlohmann::json& j, const std::string& source, const std::string& field);

}  // namespace resectar::io
