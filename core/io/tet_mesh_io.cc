#include "core/io/tet_mesh_io.h"

#include <Eigen/Dense>
#include <cmath>
#include <unordered_map>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/parse_util.h"
#include "core/io/vtk_io.h"

namespace resectar::io {

using internal::ByteReader;
using internal::LineReader;

Eigen::VectorXd SignedVolumes(const TetMesh& m) {
  Eigen::VectorXd vol(m.T.rows());
  for (Eigen::Index t = 0; t < m.T.rows(); ++t) {
    const Eigen::Vector3d a = m.V.row(m.T(t, 0)), b = m.V.row(m.T(t, 1)), c = m.V.row(m.T(t, 2)),
                          d = m.V.row(m.T(t, 3));
    vol[t] = (b - a).dot((c - a).cross(d - a)) / 6.0;
  }
  return vol;
}

bool IsTetMeshExtension(const std::string& e) { return e == "vtu" || e == "msh"; }

namespace {

// Nodes of each Gmsh element type (types 1..15 of the v1/v2 formats).
int GmshNodesPerElement(int type) {
  static const int kNodes[] = {0, 2, 3, 4, 4, 8, 6, 5, 3, 6, 9, 10, 27, 18, 14, 1};
  return type >= 1 && type <= 15 ? kNodes[type] : -1;
}

struct GmshBuilder {
  std::vector<Eigen::Vector3d> nodes;
  std::unordered_map<std::int64_t, int> node_index;
  std::vector<Eigen::Vector4i> tets;
  std::vector<double> physical;
  int ignored = 0;
  std::vector<std::int64_t> pending_tet_ids;  // node ids, resolved after all nodes are read
};

void AddNode(GmshBuilder& b, std::int64_t id, const Eigen::Vector3d& p, const std::string& source,
             const std::string& where) {
  if (!p.allFinite()) {
    throw base::FormatError(source, "node " + std::to_string(id) + " has a non-finite coordinate",
                            where);
  }
  if (!b.node_index.emplace(id, static_cast<int>(b.nodes.size())).second) {
    throw base::FormatError(source, "node id " + std::to_string(id) + " appears twice", where);
  }
  b.nodes.push_back(p);
}

void AddElement(GmshBuilder& b, int type, const std::int64_t* node_ids, double physical) {
  if (type != 4) {
    ++b.ignored;
    return;
  }
  for (int k = 0; k < 4; ++k) b.pending_tet_ids.push_back(node_ids[k]);
  b.physical.push_back(physical);
}

TetMeshFile Finish(GmshBuilder& b, const std::string& source, const std::string& format) {
  TetMeshFile out;
  out.format = format;
  out.num_ignored_cells = b.ignored;
  out.mesh.V.resize(static_cast<Eigen::Index>(b.nodes.size()), 3);
  for (std::size_t i = 0; i < b.nodes.size(); ++i) out.mesh.V.row(i) = b.nodes[i].transpose();
  const auto nt = static_cast<Eigen::Index>(b.pending_tet_ids.size() / 4);
  out.mesh.T.resize(nt, 4);
  for (Eigen::Index t = 0; t < nt; ++t) {
    for (int k = 0; k < 4; ++k) {
      const auto id = b.pending_tet_ids[4 * t + k];
      const auto it = b.node_index.find(id);
      if (it == b.node_index.end()) {
        throw base::FormatError(source, "tetrahedron " + std::to_string(t) + " uses node " +
                                            std::to_string(id) + " which is not defined");
      }
      out.mesh.T(t, k) = it->second;
    }
  }
  out.mesh.cell_data["gmsh:physical"] =
      Eigen::Map<Eigen::VectorXd>(b.physical.data(), static_cast<Eigen::Index>(b.physical.size()));
  return out;
}

std::int64_t ParseCount(LineReader& lines, const char* what) {
  std::string_view line;
  if (!lines.Next(&line)) lines.Fail(std::string("file ends before the ") + what + " count");
  std::int64_t n;
  if (!internal::ParseInt64(internal::Trim(line), &n) || n < 0) {
    lines.Fail(std::string("invalid ") + what + " count '" + std::string(line) + "'");
  }
  return n;
}

void ExpectLine(LineReader& lines, const char* expected) {
  std::string_view line;
  if (!lines.Next(&line) || internal::Trim(line) != expected) {
    lines.Fail(std::string("expected '") + expected + "'");
  }
}

// ASCII node and element sections of v1 ($NOD/$ELM) and v2 ($Nodes/$Elements).
void ParseAsciiNodes(LineReader& lines, GmshBuilder& b, std::size_t max_records,
                     const char* end_tag) {
  const std::int64_t n = ParseCount(lines, "node");
  if (static_cast<std::uint64_t>(n) > max_records) lines.Fail("node count larger than the file");
  std::string_view line;
  for (std::int64_t i = 0; i < n; ++i) {
    if (!lines.Next(&line)) lines.Fail("file ends inside the node list (truncated)");
    const auto w = internal::SplitWords(line);
    std::int64_t id;
    Eigen::Vector3d p;
    if (w.size() < 4 || !internal::ParseInt64(w[0], &id) || !internal::ParseDouble(w[1], &p[0]) ||
        !internal::ParseDouble(w[2], &p[1]) || !internal::ParseDouble(w[3], &p[2])) {
      lines.Fail("malformed node line");
    }
    AddNode(b, id, p, lines.source(), "line " + std::to_string(lines.line_number()));
  }
  ExpectLine(lines, end_tag);
}

void ParseAsciiElements(LineReader& lines, GmshBuilder& b, std::size_t max_records, bool v1,
                        const char* end_tag) {
  const std::int64_t n = ParseCount(lines, "element");
  if (static_cast<std::uint64_t>(n) > max_records) lines.Fail("element count larger than the file");
  std::string_view line;
  for (std::int64_t i = 0; i < n; ++i) {
    if (!lines.Next(&line)) lines.Fail("file ends inside the element list (truncated)");
    const auto w = internal::SplitWords(line);
    std::vector<std::int64_t> v(w.size());
    for (std::size_t k = 0; k < w.size(); ++k) {
      if (!internal::ParseInt64(w[k], &v[k])) lines.Fail("malformed element line");
    }
    if (v.size() < 3) lines.Fail("malformed element line");
    const int type = static_cast<int>(v[1]);
    const int expected_nodes = GmshNodesPerElement(type);
    if (expected_nodes < 0) lines.Fail("unknown element type " + std::to_string(type));
    std::size_t first_node;
    double physical;
    if (v1) {  // id type reg-phys reg-elem n nodes...
      if (v.size() < 5 || v[4] != expected_nodes) lines.Fail("node count does not match the type");
      first_node = 5;
      physical = static_cast<double>(v[2]);
    } else {  // id type ntags tags... nodes...
      if (v[2] < 0 || v[2] > 64) lines.Fail("invalid tag count");
      first_node = 3 + static_cast<std::size_t>(v[2]);
      physical = v[2] > 0 ? static_cast<double>(v[3]) : 0.0;
    }
    if (v.size() != first_node + static_cast<std::size_t>(expected_nodes)) {
      lines.Fail("element has " + std::to_string(v.size() - std::min(v.size(), first_node)) +
                 " nodes, type " + std::to_string(type) + " needs " +
                 std::to_string(expected_nodes));
    }
    AddElement(b, type, v.data() + first_node, physical);
  }
  ExpectLine(lines, end_tag);
}

}  // namespace

TetMeshFile ParseGmsh(std::string_view bytes, const std::string& source) {
  if (bytes.empty()) throw base::FormatError(source, "file is empty");
  GmshBuilder b;
  const std::size_t max_records = bytes.size() / 4 + 1;
  LineReader lines(bytes, source);
  std::string_view line;
  if (!lines.Next(&line)) throw base::FormatError(source, "file is empty");
  const std::string_view first = internal::Trim(line);
  if (first == "$NOD") {  // version 1
    ParseAsciiNodes(lines, b, max_records, "$ENDNOD");
    ExpectLine(lines, "$ELM");
    ParseAsciiElements(lines, b, max_records, /*v1=*/true, "$ENDELM");
    return Finish(b, source, "msh-1");
  }
  if (first != "$MeshFormat") {
    throw base::FormatError(source, "not a Gmsh mesh (expected '$MeshFormat' or '$NOD')", "line 1");
  }
  if (!lines.Next(&line)) lines.Fail("file ends inside $MeshFormat");
  const auto w = internal::SplitWords(line);
  double version;
  std::int64_t file_type, data_size;
  if (w.size() != 3 || !internal::ParseDouble(w[0], &version) ||
      !internal::ParseInt64(w[1], &file_type) || !internal::ParseInt64(w[2], &data_size)) {
    lines.Fail("malformed $MeshFormat line");
  }
  if (version < 2.0 || version >= 3.0) {
    lines.Fail("Gmsh format version " + std::string(w[0]) +
               " is not supported (versions 1 and 2 are; save as 'Version 2' in Gmsh)");
  }
  const bool binary = file_type == 1;
  if (binary && data_size != 8) lines.Fail("binary Gmsh files need 8-byte doubles");
  if (binary) {
    // One int of value 1 to detect endianness, then a newline.
    ByteReader r(bytes, source);
    r.Seek(lines.position());
    if (r.Read<std::int32_t>("endianness mark") != 1) {
      r.Fail("big-endian or corrupt binary Gmsh file (endianness mark is not 1)");
    }
    LineReader rest(bytes.substr(r.offset()), source);
    rest.Next(&line);  // the end of the mark's line
    ExpectLine(rest, "$EndMeshFormat");
    std::size_t pos = r.offset() + rest.position();
    // Sections: $Nodes then $Elements (others such as $PhysicalNames are skipped).
    auto next_section = [&](std::string* name) -> bool {
      while (pos < bytes.size()) {
        LineReader l(bytes.substr(pos), source);
        std::string_view s;
        if (!l.Next(&s)) return false;
        pos += l.position();
        s = internal::Trim(s);
        if (!s.empty() && s[0] == '$' && s.substr(0, 4) != "$End") {
          *name = std::string(s);
          return true;
        }
      }
      return false;
    };
    auto read_count = [&](const char* what) -> std::int64_t {
      LineReader l(bytes.substr(pos), source);
      const std::int64_t n = ParseCount(l, what);
      pos += l.position();
      return n;
    };
    std::string name;
    bool have_nodes = false, have_elements = false;
    while (next_section(&name)) {
      if (name == "$Nodes") {
        const std::int64_t n = read_count("node");
        ByteReader nr(bytes, source);
        nr.Seek(pos);
        nr.RequireCount(static_cast<std::uint64_t>(n), 28, "nodes");
        for (std::int64_t i = 0; i < n; ++i) {
          const std::int32_t id = nr.Read<std::int32_t>("node id");
          Eigen::Vector3d p;
          for (int c = 0; c < 3; ++c) p[c] = nr.Read<double>("node");
          AddNode(b, id, p, source, "byte " + std::to_string(nr.offset()));
        }
        pos = nr.offset();
        have_nodes = true;
      } else if (name == "$Elements") {
        const std::int64_t n = read_count("element");
        ByteReader er(bytes, source);
        er.Seek(pos);
        std::int64_t done = 0;
        while (done < n) {
          const std::int32_t type = er.Read<std::int32_t>("element block header");
          const std::int32_t count = er.Read<std::int32_t>("element block header");
          const std::int32_t ntags = er.Read<std::int32_t>("element block header");
          const int nodes = GmshNodesPerElement(type);
          if (nodes < 0) er.Fail("unknown element type " + std::to_string(type));
          if (count <= 0 || count > n - done || ntags < 0 || ntags > 64) {
            er.Fail("invalid element block header");
          }
          er.RequireCount(static_cast<std::uint64_t>(count), 4u * (1 + ntags + nodes), "elements");
          std::vector<std::int64_t> ids(nodes);
          for (std::int32_t e = 0; e < count; ++e) {
            er.Read<std::int32_t>("element id");
            double physical = 0.0;
            for (int t = 0; t < ntags; ++t) {
              const std::int32_t tag = er.Read<std::int32_t>("element tag");
              if (t == 0) physical = tag;
            }
            for (int k = 0; k < nodes; ++k) ids[k] = er.Read<std::int32_t>("element node");
            AddElement(b, type, ids.data(), physical);
          }
          done += count;
        }
        pos = er.offset();
        have_elements = true;
      }
    }
    if (!have_nodes || !have_elements) {
      throw base::FormatError(source, "binary Gmsh file lacks a $Nodes or $Elements section");
    }
    return Finish(b, source, "msh-2-binary");
  }
  ExpectLine(lines, "$EndMeshFormat");
  bool have_nodes = false, have_elements = false;
  while (lines.Next(&line)) {
    const std::string_view s = internal::Trim(line);
    if (s == "$Nodes") {
      ParseAsciiNodes(lines, b, max_records, "$EndNodes");
      have_nodes = true;
    } else if (s == "$Elements") {
      ParseAsciiElements(lines, b, max_records, /*v1=*/false, "$EndElements");
      have_elements = true;
    }
  }
  if (!have_nodes || !have_elements) {
    throw base::FormatError(source, "Gmsh file lacks a $Nodes or $Elements section");
  }
  return Finish(b, source, "msh-2-ascii");
}

TetMeshFile ReadTetMesh(const std::filesystem::path& path) {
  const std::string ext = base::LowerExtension(path);
  if (!IsTetMeshExtension(ext)) {
    throw base::InputError(path.string() + ": unsupported tetrahedral mesh format '." + ext +
                           "' (expected .vtu or .msh)");
  }
  const std::string bytes = base::ReadFileBytes(path);
  TetMeshFile f = ext == "vtu" ? ParseVtu(bytes, path.string()) : ParseGmsh(bytes, path.string());
  if (f.mesh.T.rows() == 0) {
    throw base::FormatError(path.string(), "contains no tetrahedra" +
                                               (f.num_ignored_cells > 0
                                                    ? " (only " + std::to_string(f.num_ignored_cells) +
                                                          " other cells, e.g. surface triangles)"
                                                    : std::string()));
  }
  if ((f.mesh.T.array() < 0).any() || (f.mesh.T.array() >= f.mesh.V.rows()).any()) {
    throw base::FormatError(path.string(), "a tetrahedron refers to a node that does not exist");
  }
  if (f.num_ignored_cells > 0) {
    f.notes.push_back(std::to_string(f.num_ignored_cells) +
                      " cells that are not linear tetrahedra were ignored");
  }
  return f;
}

void WriteTetMesh(const std::filesystem::path& path, const TetMesh& mesh) {
  if (base::LowerExtension(path) != "vtu") {
    throw base::InputError(path.string() + ": tetrahedral meshes are written as .vtu");
  }
  base::WriteFileAtomic(path, SerializeVtu(mesh));
}

}  // namespace resectar::io
