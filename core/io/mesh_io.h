// Triangle surface meshes: STL (ASCII and binary), OBJ, PLY, VTP and legacy VTK. Meshes from
// 3D Slicer are in LPS or RAS; Slicer writes "SPACE=RAS" (or LPS) into STL headers and
// comments of other formats. The reader reports the space the file declares, and can convert
// to the space the user asks for (x, y negated; orientation kept).
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "core/geometry/tri_mesh.h"

namespace resectar::io {

enum class Space { kUnknown, kRAS, kLPS };
const char* SpaceName(Space space);  // "RAS", "LPS", "unknown"
// Parses "RAS"/"LPS"/"unknown" (case-insensitive); throws InputError otherwise.
Space ParseSpace(const std::string& text);

struct MeshReadOptions {
  // The space to assume when the file declares none.
  Space assume_space = Space::kUnknown;
  // Convert the vertices to this space; kUnknown keeps the file's coordinates. Converting a
  // mesh whose space is unknown is an error.
  Space convert_to = Space::kUnknown;
  bool Check() const { return true; }
};

struct MeshFile {
  geometry::TriMesh mesh;    // [mm] after any conversion
  std::string format;        // "stl-binary", "stl-ascii", "obj", "ply-ascii", "vtp", ...
  Space space = Space::kUnknown;  // the space of mesh.V (after conversion)
  Space declared_space = Space::kUnknown;  // what the file itself said
  std::vector<std::string> notes;  // things worth telling the user (e.g. polygons split)
  // VTK formats: numeric point-data arrays (name -> #V×k), in the file's coordinates (not
  // converted between spaces).
  std::map<std::string, Eigen::MatrixXd> point_data;
};

// Extensions ReadMesh understands: stl, obj, ply, vtp, vtk.
bool IsMeshExtension(const std::string& lower_extension);

// Reads a surface; throws IoError / FormatError naming the file. Rejects empty meshes,
// non-finite coordinates and out-of-range face indices.
MeshFile ReadMesh(const std::filesystem::path& path, const MeshReadOptions& options = {});

// Parses bytes of the format named by `extension` ("stl", "obj", "ply", "vtp", "vtk").
MeshFile ParseMesh(std::string_view bytes, const std::string& source, const std::string& extension,
                   const MeshReadOptions& options = {});

geometry::TriMesh ParseStl(std::string_view bytes, const std::string& source, Space* space,
                           std::string* format);
geometry::TriMesh ParseObj(std::string_view bytes, const std::string& source);

// Writes atomically by extension: stl (binary; SPACE= in the header when known), ply (binary),
// obj, vtp. Throws IoError, InputError for an unknown extension.
void WriteMesh(const std::filesystem::path& path, const geometry::TriMesh& mesh,
               Space space = Space::kUnknown);

// Writes a .vtp with point data arrays (name -> #V×k), atomically.
void WriteVtpWithData(const std::filesystem::path& path, const geometry::TriMesh& mesh, Space space,
                      const std::map<std::string, Eigen::MatrixXd>& point_data);

std::string SerializeStl(const geometry::TriMesh& mesh, Space space);
std::string SerializeObj(const geometry::TriMesh& mesh);

// Converts vertices between RAS and LPS in place (negates x and y).
void ConvertSpace(geometry::TriMesh* mesh, Space from, Space to);

}  // namespace resectar::io
