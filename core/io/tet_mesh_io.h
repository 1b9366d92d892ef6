// Tetrahedral meshes: VTU (VTK XML unstructured grid, with point and cell data) read and
// written; Gmsh .msh versions 1 and 2 (ASCII and binary) read-only.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

namespace resectar::io {

struct TetMesh {
  Eigen::MatrixX3d V;  // #V×3 node positions [mm]
  Eigen::MatrixX4i T;  // #T×4 node indices (any orientation; see SignedVolumes)
  std::map<std::string, Eigen::MatrixXd> point_data;  // name -> #V×k
  std::map<std::string, Eigen::MatrixXd> cell_data;   // name -> #T×k
};

struct TetMeshFile {
  TetMesh mesh;
  std::string format;              // "vtu", "msh-1", "msh-2-ascii", "msh-2-binary"
  int num_ignored_cells = 0;       // cells that are not linear tetrahedra (triangles, lines...)
  std::vector<std::string> notes;
};

// Six times the signed volume of each tet ((b-a)·((c-a)×(d-a)) / 6 [mm³]).
Eigen::VectorXd SignedVolumes(const TetMesh& mesh);

// Reads .vtu or .msh; throws IoError / FormatError naming the file. Rejects meshes with no
// tetrahedra, non-finite coordinates or out-of-range indices.
TetMeshFile ReadTetMesh(const std::filesystem::path& path);
bool IsTetMeshExtension(const std::string& lower_extension);  // vtu, msh

// Gmsh .msh v1 or v2 held in memory.
TetMeshFile ParseGmsh(std::string_view bytes, const std::string& source);

// Writes .vtu atomically (binary, zlib-compressed appended data).
void WriteTetMesh(const std::filesystem::path& path, const TetMesh& mesh);

}  // namespace resectar::io
