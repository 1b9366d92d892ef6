// Camera trajectories as CSV (DESIGN.md §3: ground_truth/*_camera_from_scene.csv):
// a header line, then `frame,time_s,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz` per frame,
// camera_from_scene with t in mm.
#pragma once

#include <filesystem>
#include <vector>

#include <Eigen/Geometry>

namespace resectar::io {

struct PoseRow {
  int frame = 0;
  double time_s = 0.0;
  Eigen::Isometry3d camera_from_scene = Eigen::Isometry3d::Identity();
};

// Throws base::IoError / FormatError naming the file and the line (wrong column count,
// numbers that do not parse, a rotation that is not one).
std::vector<PoseRow> ReadPoseCsv(const std::filesystem::path& path);

}  // namespace resectar::io
