#include "core/io/mesh_io.h"

#include <Eigen/Dense>
#include <cmath>
#include <cstring>
#include <map>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/parse_util.h"
#include "core/io/ply.h"
#include "core/io/vtk_io.h"

namespace resectar::io {

using geometry::TriMesh;
using internal::ByteReader;
using internal::LineReader;

const char* SpaceName(Space space) {
  switch (space) {
    case Space::kRAS: return "RAS";
    case Space::kLPS: return "LPS";
    default: return "unknown";
  }
}

Space ParseSpace(const std::string& text) {
  const std::string t = internal::ToLower(text);
  if (t == "ras" || t == "right-anterior-superior") return Space::kRAS;
  if (t == "lps" || t == "left-posterior-superior") return Space::kLPS;
  if (t == "unknown" || t.empty()) return Space::kUnknown;
  throw base::InputError("unknown coordinate space '" + text + "' (expected RAS or LPS)");
}

namespace {

Space FindSpaceHint(std::string_view text) {
  const auto pos = text.find("SPACE=");
  if (pos == std::string_view::npos) return Space::kUnknown;
  const std::string_view v = text.substr(pos + 6, 3);
  if (v == "RAS") return Space::kRAS;
  if (v == "LPS") return Space::kLPS;
  return Space::kUnknown;
}

// Merges the per-face vertex copies of STL into shared vertices (exact coordinate match), so
// that topology (closedness, manifoldness) can be analysed.
TriMesh WeldTriangleSoup(const std::vector<Eigen::Vector3f>& soup) {
  struct Key {
    float x, y, z;
    bool operator<(const Key& o) const {
      if (x != o.x) return x < o.x;
      if (y != o.y) return y < o.y;
      return z < o.z;
    }
  };
  std::map<Key, int> index;
  TriMesh m;
  std::vector<Eigen::Vector3d> verts;
  m.F.resize(static_cast<Eigen::Index>(soup.size() / 3), 3);
  for (std::size_t i = 0; i < soup.size(); ++i) {
    const Key k{soup[i].x() == 0.0f ? 0.0f : soup[i].x(), soup[i].y() == 0.0f ? 0.0f : soup[i].y(),
                soup[i].z() == 0.0f ? 0.0f : soup[i].z()};  // fold -0 onto +0
    auto [it, inserted] = index.emplace(k, static_cast<int>(verts.size()));
    if (inserted) verts.push_back(soup[i].cast<double>());
    m.F(static_cast<Eigen::Index>(i / 3), static_cast<Eigen::Index>(i % 3)) = it->second;
  }
  m.V.resize(static_cast<Eigen::Index>(verts.size()), 3);
  for (std::size_t i = 0; i < verts.size(); ++i) m.V.row(i) = verts[i].transpose();
  return m;
}

void CheckFinite(const std::vector<Eigen::Vector3f>& soup, const std::string& source) {
  for (std::size_t i = 0; i < soup.size(); ++i) {
    if (!soup[i].allFinite()) {
      throw base::FormatError(source, "triangle " + std::to_string(i / 3) +
                                          " has a non-finite coordinate (NaN or inf)");
    }
  }
}

TriMesh ParseStlBinary(std::string_view bytes, const std::string& source) {
  ByteReader r(bytes, source);
  r.Skip(80);
  const std::uint32_t n = r.Read<std::uint32_t>("triangle count");
  if (static_cast<std::uint64_t>(n) * 50 != r.remaining()) {
    if (static_cast<std::uint64_t>(n) * 50 > r.remaining()) {
      r.Fail("header declares " + std::to_string(n) + " triangles (" +
             std::to_string(84 + 50ull * n) + " bytes) but the file has " +
             std::to_string(bytes.size()) + " bytes (truncated)");
    }
    // Trailing bytes after the triangles are tolerated (some exporters pad), not read.
  }
  std::vector<Eigen::Vector3f> soup;
  soup.reserve(3ull * n);
  for (std::uint32_t t = 0; t < n; ++t) {
    r.Skip(12);  // the stored normal is not trusted; orientation comes from vertex order
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3f v;
      for (int c = 0; c < 3; ++c) v[c] = r.Read<float>("triangle");
      soup.push_back(v);
    }
    r.Skip(2);
  }
  CheckFinite(soup, source);
  return WeldTriangleSoup(soup);
}

TriMesh ParseStlAscii(std::string_view bytes, const std::string& source) {
  LineReader lines(bytes, source);
  std::string_view line;
  std::vector<Eigen::Vector3f> soup;
  int in_loop = 0;
  bool ended = false;
  while (lines.Next(&line)) {
    const auto w = internal::SplitWords(line);
    if (w.empty()) continue;
    if (w[0] == "solid" || w[0] == "facet" || w[0] == "endfacet") {
      if (w[0] == "facet" && in_loop != 0) lines.Fail("'facet' inside an open loop");
      continue;
    }
    if (w[0] == "outer") {
      in_loop = 1;
    } else if (w[0] == "vertex") {
      if (!in_loop) lines.Fail("'vertex' outside 'outer loop'");
      Eigen::Vector3d v;
      if (w.size() != 4 || !internal::ParseDouble(w[1], &v[0]) ||
          !internal::ParseDouble(w[2], &v[1]) || !internal::ParseDouble(w[3], &v[2])) {
        lines.Fail("malformed vertex line '" + std::string(line) + "'");
      }
      if (!v.allFinite()) lines.Fail("vertex has a non-finite coordinate (NaN or inf)");
      soup.push_back(v.cast<float>());
      ++in_loop;
    } else if (w[0] == "endloop") {
      if (in_loop != 4) lines.Fail("a facet must have exactly 3 vertices");
      in_loop = 0;
    } else if (w[0] == "endsolid") {
      ended = true;
      break;
    } else {
      lines.Fail("unexpected '" + std::string(w[0]) + "' in ASCII STL");
    }
  }
  if (in_loop) throw base::FormatError(source, "file ends inside a facet (truncated)");
  if (!ended) throw base::FormatError(source, "no 'endsolid' line (truncated ASCII STL)");
  return WeldTriangleSoup(soup);
}

void Validate(const TriMesh& m, const std::string& source) {
  if (m.F.rows() == 0) throw base::FormatError(source, "the mesh has no triangles");
  if (!m.V.allFinite()) throw base::FormatError(source, "a vertex has a non-finite coordinate");
  for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
    if ((m.F.row(f).array() < 0).any() || (m.F.row(f).array() >= m.V.rows()).any()) {
      throw base::FormatError(source, "triangle " + std::to_string(f) +
                                          " refers to a vertex that does not exist");
    }
  }
}

}  // namespace

TriMesh ParseStl(std::string_view bytes, const std::string& source, Space* space,
                 std::string* format) {
  if (bytes.empty()) throw base::FormatError(source, "file is empty");
  *space = FindSpaceHint(bytes.substr(0, std::min<std::size_t>(bytes.size(), 80)));
  // "solid" opens ASCII STL, but many binary exporters also start their header with it: the
  // binary size rule (84 + 50·n bytes) decides.
  bool binary = true;
  if (bytes.size() >= 5 && bytes.substr(0, 5) == "solid" &&
      internal::LooksLikeText(bytes)) {
    binary = false;
    if (bytes.size() >= 84) {
      std::uint32_t n;
      std::memcpy(&n, bytes.data() + 80, 4);
      if (84ull + 50ull * n == bytes.size()) binary = true;
    }
  }
  if (binary && bytes.size() < 84) {
    throw base::FormatError(source, "too short for a binary STL (" + std::to_string(bytes.size()) +
                                        " bytes, the header alone is 84)");
  }
  *format = binary ? "stl-binary" : "stl-ascii";
  return binary ? ParseStlBinary(bytes, source) : ParseStlAscii(bytes, source);
}

TriMesh ParseObj(std::string_view bytes, const std::string& source) {
  if (bytes.empty()) throw base::FormatError(source, "file is empty");
  if (!internal::LooksLikeText(bytes)) throw base::FormatError(source, "not a text OBJ file");
  LineReader lines(bytes, source);
  std::string_view line;
  std::vector<Eigen::Vector3d> verts;
  std::vector<Eigen::Vector3i> tris;
  std::vector<int> poly;
  while (lines.Next(&line)) {
    const auto w = internal::SplitWords(line);
    if (w.empty() || w[0][0] == '#') continue;
    if (w[0] == "v") {
      Eigen::Vector3d v;
      if (w.size() < 4 || !internal::ParseDouble(w[1], &v[0]) ||
          !internal::ParseDouble(w[2], &v[1]) || !internal::ParseDouble(w[3], &v[2])) {
        lines.Fail("malformed vertex line");
      }
      if (!v.allFinite()) lines.Fail("vertex has a non-finite coordinate (NaN or inf)");
      verts.push_back(v);
    } else if (w[0] == "f") {
      poly.clear();
      for (std::size_t k = 1; k < w.size(); ++k) {
        // "v", "v/vt", "v//vn" or "v/vt/vn"; negative indices count back from the last vertex.
        const std::string_view idx = w[k].substr(0, w[k].find('/'));
        std::int64_t i;
        if (!internal::ParseInt64(idx, &i) || i == 0) lines.Fail("malformed face index");
        const std::int64_t resolved = i > 0 ? i - 1 : static_cast<std::int64_t>(verts.size()) + i;
        if (resolved < 0 || resolved >= static_cast<std::int64_t>(verts.size())) {
          lines.Fail("face refers to vertex " + std::to_string(i) + " which is not defined");
        }
        poly.push_back(static_cast<int>(resolved));
      }
      if (poly.size() < 3) lines.Fail("face has fewer than 3 vertices");
      for (std::size_t m = 1; m + 1 < poly.size(); ++m) tris.emplace_back(poly[0], poly[m], poly[m + 1]);
    }
    // vt, vn, g, o, s, usemtl, mtllib, l: not needed for the surface.
  }
  TriMesh m;
  m.V.resize(static_cast<Eigen::Index>(verts.size()), 3);
  for (std::size_t i = 0; i < verts.size(); ++i) m.V.row(i) = verts[i].transpose();
  m.F.resize(static_cast<Eigen::Index>(tris.size()), 3);
  for (std::size_t i = 0; i < tris.size(); ++i) m.F.row(i) = tris[i].transpose();
  return m;
}

bool IsMeshExtension(const std::string& e) {
  return e == "stl" || e == "obj" || e == "ply" || e == "vtp" || e == "vtk";
}

void ConvertSpace(TriMesh* mesh, Space from, Space to) {
  if (from == to || to == Space::kUnknown) return;
  if (from == Space::kUnknown) {
    throw base::InputError(std::string("cannot convert to ") + SpaceName(to) +
                           ": the mesh's own space is unknown (say which it is)");
  }
  mesh->V.col(0) *= -1.0;
  mesh->V.col(1) *= -1.0;
}

MeshFile ParseMesh(std::string_view bytes, const std::string& source, const std::string& ext,
                   const MeshReadOptions& options) {
  MeshFile out;
  if (ext == "stl") {
    out.mesh = ParseStl(bytes, source, &out.declared_space, &out.format);
  } else if (ext == "obj") {
    out.mesh = ParseObj(bytes, source);
    out.format = "obj";
    out.declared_space = FindSpaceHint(bytes.substr(0, std::min<std::size_t>(bytes.size(), 4096)));
  } else if (ext == "ply") {
    if (bytes.empty()) throw base::FormatError(source, "file is empty");
    PlyData ply = ParsePly(bytes, source);
    out.format = "ply-" + ply.format;
    out.mesh.V = std::move(ply.vertices);
    out.mesh.F = std::move(ply.faces);
    for (const auto& c : ply.comments) {
      if (FindSpaceHint(c) != Space::kUnknown) out.declared_space = FindSpaceHint(c);
    }
    if (out.mesh.F.rows() == 0 && out.mesh.V.rows() > 0) {
      throw base::FormatError(source, "has points but no faces: a point cloud, not a surface");
    }
  } else if (ext == "vtp" || ext == "vtk") {
    PolyMesh pm = ParseVtkPolyData(bytes, source, ext == "vtp");
    out.mesh = std::move(pm.mesh);
    out.format = ext == "vtp" ? "vtp" : "vtk-legacy";
    out.declared_space = pm.space;
    out.point_data = std::move(pm.point_data);
    if (pm.num_split_polygons > 0) {
      out.notes.push_back(std::to_string(pm.num_split_polygons) + " polygons split into triangles");
    }
    if (pm.num_ignored_cells > 0) {
      out.notes.push_back(std::to_string(pm.num_ignored_cells) +
                          " non-polygon cells (lines, vertices, strips) ignored");
    }
  } else {
    throw base::InputError(source + ": unsupported mesh format '." + ext +
                           "' (expected .stl, .obj, .ply, .vtp or .vtk)");
  }
  Validate(out.mesh, source);
  out.space = out.declared_space != Space::kUnknown ? out.declared_space : options.assume_space;
  if (options.convert_to != Space::kUnknown) {
    ConvertSpace(&out.mesh, out.space, options.convert_to);
    out.space = options.convert_to;
  }
  return out;
}

MeshFile ReadMesh(const std::filesystem::path& path, const MeshReadOptions& options) {
  const std::string ext = base::LowerExtension(path);
  if (!IsMeshExtension(ext)) {
    throw base::InputError(path.string() + ": unsupported mesh format '." + ext +
                           "' (expected .stl, .obj, .ply, .vtp or .vtk)");
  }
  const std::string bytes = base::ReadFileBytes(path);
  return ParseMesh(bytes, path.string(), ext, options);
}

std::string SerializeStl(const TriMesh& mesh, Space space) {
  std::string header = "ResectAR binary STL";
  if (space != Space::kUnknown) header += std::string(" SPACE=") + SpaceName(space);
  header.resize(80, ' ');
  std::string s = header;
  const auto n = static_cast<std::uint32_t>(mesh.F.rows());
  s.append(reinterpret_cast<const char*>(&n), 4);
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f) {
    const Eigen::Vector3d a = mesh.V.row(mesh.F(f, 0)), b = mesh.V.row(mesh.F(f, 1)),
                          c = mesh.V.row(mesh.F(f, 2));
    Eigen::Vector3f normal = (b - a).cross(c - a).normalized().cast<float>();
    if (!normal.allFinite()) normal.setZero();
    float values[12];
    for (int k = 0; k < 3; ++k) {
      values[k] = normal[k];
      values[3 + k] = static_cast<float>(a[k]);
      values[6 + k] = static_cast<float>(b[k]);
      values[9 + k] = static_cast<float>(c[k]);
    }
    s.append(reinterpret_cast<const char*>(values), sizeof(values));
    s.append(2, '\0');
  }
  return s;
}

std::string SerializeObj(const TriMesh& mesh) {
  std::ostringstream o;
  o.precision(17);
  o << "# ResectAR\n";
  for (Eigen::Index i = 0; i < mesh.V.rows(); ++i) {
    o << "v " << mesh.V(i, 0) << ' ' << mesh.V(i, 1) << ' ' << mesh.V(i, 2) << '\n';
  }
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f) {
    o << "f " << mesh.F(f, 0) + 1 << ' ' << mesh.F(f, 1) + 1 << ' ' << mesh.F(f, 2) + 1 << '\n';
  }
  return o.str();
}

void WriteMesh(const std::filesystem::path& path, const TriMesh& mesh, Space space) {
  const std::string ext = base::LowerExtension(path);
  std::string bytes;
  if (ext == "stl") {
    bytes = SerializeStl(mesh, space);
  } else if (ext == "obj") {
    bytes = SerializeObj(mesh);
  } else if (ext == "ply") {
    PlyData d;
    d.vertices = mesh.V;
    d.faces = mesh.F;
    if (space != Space::kUnknown) d.comments.push_back(std::string("SPACE=") + SpaceName(space));
    bytes = SerializePly(d);
  } else if (ext == "vtp") {
    bytes = SerializeVtp(mesh, space);
  } else {
    throw base::InputError(path.string() + ": cannot write mesh format '." + ext +
                           "' (use .stl, .ply, .obj or .vtp)");
  }
  base::WriteFileAtomic(path, bytes);
}

}  // namespace resectar::io

namespace resectar::io {

void WriteVtpWithData(const std::filesystem::path& path, const geometry::TriMesh& mesh, Space space,
                      const std::map<std::string, Eigen::MatrixXd>& point_data) {
  if (base::LowerExtension(path) != "vtp") {
    throw base::InputError(path.string() + ": surfaces with point data are written as .vtp");
  }
  base::WriteFileAtomic(path, SerializeVtp(mesh, space, &point_data));
}

}  // namespace resectar::io
