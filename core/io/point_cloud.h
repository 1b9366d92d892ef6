// Point clouds (the SfM/dense reconstructions): PLY with optional normals and colours.
#pragma once

#include <cstdint>
#include <filesystem>

#include <Eigen/Core>

namespace resectar::io {

struct PointCloud {
  Eigen::MatrixX3d points;                               // #P×3 [mm, or SfM units]
  Eigen::MatrixX3d normals;                              // #P×3 unit normals, or empty
  Eigen::Matrix<std::uint8_t, Eigen::Dynamic, 3> colors; // #P×3 RGB, or empty

  int size() const { return static_cast<int>(points.rows()); }
  bool has_normals() const { return normals.rows() == points.rows() && points.rows() > 0; }
  bool has_colors() const { return colors.rows() == points.rows() && points.rows() > 0; }
};

// Reads a .ply point cloud (faces, if any, are ignored). An empty cloud is an error: every
// consumer needs points. Throws IoError / FormatError naming the file.
PointCloud ReadPointCloud(const std::filesystem::path& path);

// Writes binary PLY atomically.
void WritePointCloud(const std::filesystem::path& path, const PointCloud& cloud);

}  // namespace resectar::io
