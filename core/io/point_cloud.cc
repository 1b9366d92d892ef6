#include "core/io/point_cloud.h"

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/ply.h"

namespace resectar::io {

PointCloud ReadPointCloud(const std::filesystem::path& path) {
  if (base::LowerExtension(path) != "ply") {
    throw base::InputError(path.string() + ": point clouds are read from .ply files");
  }
  const std::string bytes = base::ReadFileBytes(path);
  if (bytes.empty()) throw base::FormatError(path.string(), "file is empty");
  PlyData ply = ParsePly(bytes, path.string());
  if (ply.vertices.rows() == 0) {
    throw base::FormatError(path.string(), "the point cloud is empty (0 points)");
  }
  PointCloud c;
  c.points = std::move(ply.vertices);
  c.normals = std::move(ply.normals);
  c.colors = std::move(ply.colors);
  if (c.has_normals() && !c.normals.allFinite()) {
    throw base::FormatError(path.string(), "a normal has a non-finite component");
  }
  return c;
}

void WritePointCloud(const std::filesystem::path& path, const PointCloud& cloud) {
  if (!cloud.points.allFinite()) {
    throw base::InputError(path.string() + ": refusing to write a cloud with non-finite points");
  }
  PlyData d;
  d.vertices = cloud.points;
  if (cloud.has_normals()) d.normals = cloud.normals;
  if (cloud.has_colors()) d.colors = cloud.colors;
  base::WriteFileAtomic(path, SerializePly(d));
}

}  // namespace resectar::io
