// PLY (ASCII, binary little- and big-endian) for triangle meshes and point clouds. Written by
// hand rather than through vtkPLYReader because VTK's reader reports a truncated or malformed
// file only through its output window (often returning an empty or partly filled mesh) and
// allocates whatever the header declares; here every count is checked against the bytes that
// remain and every problem is a FormatError naming the file and the line or byte.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include <Eigen/Core>

namespace resectar::io {

struct PlyData {
  Eigen::MatrixX3d vertices;                           // #V×3 [file units]
  Eigen::MatrixX3d normals;                            // #V×3 or empty
  Eigen::Matrix<std::uint8_t, Eigen::Dynamic, 3> colors;  // #V×3 RGB or empty
  Eigen::MatrixX3i faces;                              // #F×3, polygons fan-triangulated
  std::string format;                                  // "ascii", "binary_little_endian", ...
  std::vector<std::string> comments;
};

// Parses a PLY file held in memory. Throws FormatError (naming `source`).
PlyData ParsePly(std::string_view bytes, const std::string& source);

// Serialises as binary little-endian PLY with the given optional attributes.
std::string SerializePly(const PlyData& data);

}  // namespace resectar::io
