#include "core/io/ply.h"

#include <algorithm>
#include <cmath>

#include "core/base/error.h"
#include "core/io/parse_util.h"

namespace resectar::io {
namespace {

using internal::ByteReader;
using internal::LineReader;

enum class Scalar { kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kFloat32, kFloat64 };

bool ParseScalar(std::string_view name, Scalar* s) {
  const std::string n(name);
  if (n == "char" || n == "int8") *s = Scalar::kInt8;
  else if (n == "uchar" || n == "uint8") *s = Scalar::kUInt8;
  else if (n == "short" || n == "int16") *s = Scalar::kInt16;
  else if (n == "ushort" || n == "uint16") *s = Scalar::kUInt16;
  else if (n == "int" || n == "int32") *s = Scalar::kInt32;
  else if (n == "uint" || n == "uint32") *s = Scalar::kUInt32;
  else if (n == "float" || n == "float32") *s = Scalar::kFloat32;
  else if (n == "double" || n == "float64") *s = Scalar::kFloat64;
  else return false;
  return true;
}

std::size_t ScalarSize(Scalar s) {
  switch (s) {
    case Scalar::kInt8: case Scalar::kUInt8: return 1;
    case Scalar::kInt16: case Scalar::kUInt16: return 2;
    case Scalar::kInt32: case Scalar::kUInt32: case Scalar::kFloat32: return 4;
    case Scalar::kFloat64: return 8;
  }
  return 1;
}

struct Property {
  std::string name;
  bool is_list = false;
  Scalar count_type = Scalar::kUInt8;
  Scalar type = Scalar::kFloat32;
};

struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Property> properties;
};

double ReadBinary(ByteReader& r, Scalar s, const char* what) {
  switch (s) {
    case Scalar::kInt8: return r.Read<std::int8_t>(what);
    case Scalar::kUInt8: return r.Read<std::uint8_t>(what);
    case Scalar::kInt16: return r.Read<std::int16_t>(what);
    case Scalar::kUInt16: return r.Read<std::uint16_t>(what);
    case Scalar::kInt32: return r.Read<std::int32_t>(what);
    case Scalar::kUInt32: return r.Read<std::uint32_t>(what);
    case Scalar::kFloat32: return r.Read<float>(what);
    case Scalar::kFloat64: return r.Read<double>(what);
  }
  return 0.0;
}

// Reads values either from binary or from ASCII tokens, with one interface.
class ValueSource {
 public:
  ValueSource(ByteReader* binary, LineReader* text) : binary_(binary), text_(text) {}
  double Next(Scalar s, const char* what) {
    if (binary_) return ReadBinary(*binary_, s, what);
    while (word_ >= words_.size()) {
      std::string_view line;
      if (!text_->Next(&line)) {
        throw base::FormatError(text_->source(), std::string("file ends inside ") + what +
                                                     " (truncated)");
      }
      words_ = internal::SplitWords(line);
      word_ = 0;
    }
    double v;
    if (!internal::ParseDouble(words_[word_], &v)) {
      text_->Fail("'" + std::string(words_[word_]) + "' is not a number (" + what + ")");
    }
    ++word_;
    return v;
  }
  // ASCII files have one element per line: a new element starts on a new line.
  void EndElement() {
    if (!binary_ && word_ < words_.size()) {
      text_->Fail("line has more values than the element's properties");
    }
    words_.clear();
    word_ = 0;
  }
  [[noreturn]] void Fail(const std::string& problem) {
    if (binary_) binary_->Fail(problem);
    text_->Fail(problem);
  }

 private:
  ByteReader* binary_;
  LineReader* text_;
  std::vector<std::string_view> words_;
  std::size_t word_ = 0;
};

constexpr std::uint64_t kMaxListLength = 1024;

}  // namespace

PlyData ParsePly(std::string_view bytes, const std::string& source) {
  if (bytes.size() < 4 || bytes.substr(0, 3) != "ply" || (bytes[3] != '\n' && bytes[3] != '\r')) {
    throw base::FormatError(source, "not a PLY file (it must start with the line 'ply')");
  }
  LineReader header(bytes, source);
  std::string_view line;
  header.Next(&line);
  PlyData out;
  std::vector<Element> elements;
  bool have_format = false, have_end = false;
  while (header.Next(&line)) {
    const auto w = internal::SplitWords(line);
    if (w.empty()) continue;
    if (w[0] == "end_header") {
      have_end = true;
      break;
    }
    if (w[0] == "comment" || w[0] == "obj_info") {
      out.comments.emplace_back(internal::Trim(line.substr(std::min(line.size(), w[0].size()))));
      continue;
    }
    if (w[0] == "format") {
      if (w.size() != 3 || (w[1] != "ascii" && w[1] != "binary_little_endian" &&
                            w[1] != "binary_big_endian")) {
        header.Fail("unknown format line '" + std::string(line) + "'");
      }
      out.format = std::string(w[1]);
      have_format = true;
    } else if (w[0] == "element") {
      std::int64_t count;
      if (w.size() != 3 || !internal::ParseInt64(w[2], &count) || count < 0) {
        header.Fail("malformed element line '" + std::string(line) + "'");
      }
      elements.push_back({std::string(w[1]), static_cast<std::uint64_t>(count), {}});
    } else if (w[0] == "property") {
      if (elements.empty()) header.Fail("property before any element");
      Property p;
      if (w.size() == 5 && w[1] == "list") {
        p.is_list = true;
        if (!ParseScalar(w[2], &p.count_type) || !ParseScalar(w[3], &p.type)) {
          header.Fail("unknown list types in '" + std::string(line) + "'");
        }
        p.name = std::string(w[4]);
      } else if (w.size() == 3) {
        if (!ParseScalar(w[1], &p.type)) header.Fail("unknown type '" + std::string(w[1]) + "'");
        p.name = std::string(w[2]);
      } else {
        header.Fail("malformed property line '" + std::string(line) + "'");
      }
      elements.back().properties.push_back(p);
    } else {
      header.Fail("unknown header keyword '" + std::string(w[0]) + "'");
    }
  }
  if (!have_end) throw base::FormatError(source, "header has no 'end_header' line (truncated?)");
  if (!have_format) throw base::FormatError(source, "header has no 'format' line");

  const bool binary = out.format != "ascii";
  ByteReader br(bytes, source, out.format == "binary_big_endian");
  br.Seek(header.position());
  LineReader text(bytes.substr(header.position()), source);
  ValueSource values(binary ? &br : nullptr, binary ? nullptr : &text);

  for (const Element& e : elements) {
    std::size_t min_bytes = 0;
    for (const auto& p : e.properties) min_bytes += p.is_list ? ScalarSize(p.count_type)
                                                              : ScalarSize(p.type);
    // Each element needs at least its fixed bytes (binary) or two characters per value (ASCII).
    if (binary) {
      br.RequireCount(e.count, std::max<std::size_t>(1, min_bytes), e.name.c_str());
    } else if (e.count > bytes.size()) {
      text.Fail("declares " + std::to_string(e.count) + " " + e.name +
                " elements, more than the file could hold");
    }
    const bool is_vertex = e.name == "vertex";
    const bool is_face = e.name == "face";
    int ix = -1, iy = -1, iz = -1, inx = -1, iny = -1, inz = -1, ir = -1, ig = -1, ib = -1, il = -1;
    for (int k = 0; k < static_cast<int>(e.properties.size()); ++k) {
      const auto& n = e.properties[k].name;
      if (e.properties[k].is_list) {
        if (n == "vertex_indices" || n == "vertex_index") il = k;
        continue;
      }
      if (n == "x") ix = k; else if (n == "y") iy = k; else if (n == "z") iz = k;
      else if (n == "nx") inx = k; else if (n == "ny") iny = k; else if (n == "nz") inz = k;
      else if (n == "red" || n == "r" || n == "diffuse_red") ir = k;
      else if (n == "green" || n == "g" || n == "diffuse_green") ig = k;
      else if (n == "blue" || n == "b" || n == "diffuse_blue") ib = k;
    }
    if (is_vertex && (ix < 0 || iy < 0 || iz < 0)) {
      throw base::FormatError(source, "element 'vertex' lacks x, y or z");
    }
    const bool has_normals = is_vertex && inx >= 0 && iny >= 0 && inz >= 0;
    const bool has_colors = is_vertex && ir >= 0 && ig >= 0 && ib >= 0;
    if (is_vertex) {
      out.vertices.resize(static_cast<Eigen::Index>(e.count), 3);
      if (has_normals) out.normals.resize(static_cast<Eigen::Index>(e.count), 3);
      if (has_colors) out.colors.resize(static_cast<Eigen::Index>(e.count), 3);
    }
    std::vector<Eigen::Vector3i> tris;
    std::vector<double> row(e.properties.size());
    std::vector<std::int64_t> poly;
    for (std::uint64_t i = 0; i < e.count; ++i) {
      for (std::size_t k = 0; k < e.properties.size(); ++k) {
        const Property& p = e.properties[k];
        if (!p.is_list) {
          row[k] = values.Next(p.type, e.name.c_str());
          continue;
        }
        const double n = values.Next(p.count_type, "list length");
        if (!(n >= 0) || n > static_cast<double>(kMaxListLength) || n != std::floor(n)) {
          values.Fail("list length " + std::to_string(n) + " in element '" + e.name + "' " +
                      std::to_string(i) + " is invalid");
        }
        poly.clear();
        for (int m = 0; m < static_cast<int>(n); ++m) {
          const double v = values.Next(p.type, "list");
          if (static_cast<int>(k) == il) {
            if (v != std::floor(v) || v < 0 || v > 2147483647.0) {
              values.Fail("face " + std::to_string(i) + " has an invalid vertex index");
            }
            poly.push_back(static_cast<std::int64_t>(v));
          }
        }
        if (is_face && static_cast<int>(k) == il) {
          if (poly.size() < 3) {
            values.Fail("face " + std::to_string(i) + " has fewer than 3 vertices");
          }
          for (std::size_t m = 1; m + 1 < poly.size(); ++m) {
            tris.emplace_back(static_cast<int>(poly[0]), static_cast<int>(poly[m]),
                              static_cast<int>(poly[m + 1]));
          }
        }
      }
      values.EndElement();
      if (is_vertex) {
        const auto r = static_cast<Eigen::Index>(i);
        out.vertices.row(r) << row[ix], row[iy], row[iz];
        if (!out.vertices.row(r).allFinite()) {
          values.Fail("vertex " + std::to_string(i) + " has a non-finite coordinate (NaN or inf)");
        }
        if (has_normals) out.normals.row(r) << row[inx], row[iny], row[inz];
        if (has_colors) {
          const int idx[3] = {ir, ig, ib};
          for (int c = 0; c < 3; ++c) {
            const Scalar type = e.properties[idx[c]].type;
            // Float colours are in [0, 1] by convention, integer ones in [0, 255].
            double v = row[idx[c]];
            if (type == Scalar::kFloat32 || type == Scalar::kFloat64) v *= 255.0;
            if (!std::isfinite(v)) v = 0.0;
            out.colors(r, c) = static_cast<std::uint8_t>(std::lround(std::clamp(v, 0.0, 255.0)));
          }
        }
      }
    }
    if (is_face) {
      if (il < 0) throw base::FormatError(source, "element 'face' has no vertex_indices list");
      out.faces.resize(static_cast<Eigen::Index>(tris.size()), 3);
      for (std::size_t t = 0; t < tris.size(); ++t) out.faces.row(t) = tris[t].transpose();
    }
  }
  const auto nv = out.vertices.rows();
  for (Eigen::Index f = 0; f < out.faces.rows(); ++f) {
    if ((out.faces.row(f).array() >= nv).any()) {
      throw base::FormatError(source, "face " + std::to_string(f) + " refers to vertex " +
                                          std::to_string(out.faces.row(f).maxCoeff()) +
                                          " but there are only " + std::to_string(nv));
    }
  }
  return out;
}

namespace {
template <typename T>
void Append(std::string* out, T value) {
  out->append(reinterpret_cast<const char*>(&value), sizeof(T));
}
}  // namespace

std::string SerializePly(const PlyData& d) {
  const bool normals = d.normals.rows() == d.vertices.rows() && d.normals.rows() > 0;
  const bool colors = d.colors.rows() == d.vertices.rows() && d.colors.rows() > 0;
  std::string s = "ply\nformat binary_little_endian 1.0\n";
  for (const auto& c : d.comments) s += "comment " + c + "\n";
  s += "element vertex " + std::to_string(d.vertices.rows()) + "\n";
  s += "property double x\nproperty double y\nproperty double z\n";
  if (normals) s += "property float nx\nproperty float ny\nproperty float nz\n";
  if (colors) s += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  if (d.faces.rows() > 0) {
    s += "element face " + std::to_string(d.faces.rows()) + "\n";
    s += "property list uchar int vertex_indices\n";
  }
  s += "end_header\n";
  for (Eigen::Index i = 0; i < d.vertices.rows(); ++i) {
    for (int c = 0; c < 3; ++c) Append<double>(&s, d.vertices(i, c));
    if (normals) for (int c = 0; c < 3; ++c) Append<float>(&s, static_cast<float>(d.normals(i, c)));
    if (colors) for (int c = 0; c < 3; ++c) Append<std::uint8_t>(&s, d.colors(i, c));
  }
  for (Eigen::Index f = 0; f < d.faces.rows(); ++f) {
    Append<std::uint8_t>(&s, 3);
    for (int c = 0; c < 3; ++c) Append<std::int32_t>(&s, d.faces(f, c));
  }
  return s;
}

}  // namespace resectar::io
