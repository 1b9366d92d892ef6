// The VTK-backed readers and writers (VTK XML .vtp/.vtu and legacy .vtk), kept in one
// translation unit so that only it pulls in VTK headers. VTK reports parse errors through
// observers rather than exceptions; these functions turn them into FormatError.
#pragma once

#include <map>
#include <string>
#include <string_view>

#include "core/geometry/tri_mesh.h"
#include "core/io/mesh_io.h"
#include "core/io/tet_mesh_io.h"

namespace resectar::io {

struct PolyMesh {
  geometry::TriMesh mesh;
  Space space = Space::kUnknown;  // from a "SPACE" field-data string or a SPACE= comment
  int num_split_polygons = 0;
  int num_ignored_cells = 0;
  std::map<std::string, Eigen::MatrixXd> point_data;  // numeric point-data arrays, #V×k
};

// xml: VTK XML PolyData (.vtp); otherwise legacy VTK POLYDATA (.vtk).
PolyMesh ParseVtkPolyData(std::string_view bytes, const std::string& source, bool xml);
// point_data: name -> #V×k arrays written as VTK point data (may be null).
std::string SerializeVtp(const geometry::TriMesh& mesh, Space space,
                         const std::map<std::string, Eigen::MatrixXd>* point_data = nullptr);

TetMeshFile ParseVtu(std::string_view bytes, const std::string& source);
std::string SerializeVtu(const TetMesh& mesh);

}  // namespace resectar::io
