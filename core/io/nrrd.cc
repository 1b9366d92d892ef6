// NRRD (.nrrd, .nhdr with detached data): text header, space directions, gzip/raw encodings.
#include <Eigen/Dense>
#include <Eigen/Geometry>

#include <cmath>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/label_volume.h"
#include "core/io/label_volume_codec.h"
#include "core/io/parse_util.h"

namespace resectar::io {

using base::FormatError;
using internal::ByteReader;
using namespace label_internal;

LabelVolume ParseNrrd(std::string_view bytes, const std::string& source) {
  if (bytes.size() < 8 || bytes.substr(0, 7) != "NRRD000") {
    throw FormatError(source, "not a NRRD file (it must start with 'NRRD000')");
  }
  internal::LineReader lines(bytes, source);
  std::string_view line;
  lines.Next(&line);
  std::map<std::string, std::string> fields;
  bool blank = false;
  while (lines.Next(&line)) {
    if (line.empty()) {
      blank = true;
      break;
    }
    if (line[0] == '#') continue;
    const auto colon = line.find(": ");
    if (colon == std::string_view::npos) {
      if (line.find(":=") != std::string_view::npos) continue;  // key/value pair: not needed
      lines.Fail("malformed NRRD header line '" + std::string(line.substr(0, 80)) + "'");
    }
    fields[internal::ToLower(line.substr(0, colon))] = std::string(internal::Trim(line.substr(colon + 2)));
  }
  auto need = [&](const char* key) -> const std::string& {
    const auto it = fields.find(key);
    if (it == fields.end()) throw FormatError(source, std::string("NRRD header lacks '") + key + "'");
    return it->second;
  };
  LabelVolume v;
  v.format = "nrrd";
  if (need("dimension") != "3") {
    throw FormatError(source, "dimension " + need("dimension") + ": a 3D label volume needed");
  }
  VoxelType type;
  if (!NamedType(need("type"), &type)) {
    throw FormatError(source, "unsupported voxel type '" + need("type") + "'", "field 'type'");
  }
  v.size = SizeFrom(ExactNumbers(need("sizes"), 3, source, "sizes"), source, "sizes");
  CheckSize(v.size, source);
  if (fields.count("space")) {
    const std::string s = internal::ToLower(fields["space"]);
    if (s == "right-anterior-superior" || s == "ras") v.space = Space::kRAS;
    else if (s == "left-posterior-superior" || s == "lps") v.space = Space::kLPS;
    else throw FormatError(source, "unsupported space '" + fields["space"] + "'", "field 'space'");
  }
  if (fields.count("space directions")) {
    const auto d = ExactNumbers(fields["space directions"], 9, source, "space directions");
    for (int a = 0; a < 3; ++a) {
      const Eigen::Vector3d axis(d[3 * a], d[3 * a + 1], d[3 * a + 2]);
      v.spacing[a] = axis.norm();
      if (v.spacing[a] > 0) v.direction.col(a) = axis / v.spacing[a];
    }
  } else if (fields.count("spacings")) {
    const auto s = ExactNumbers(fields["spacings"], 3, source, "spacings");
    v.spacing = Eigen::Vector3d(s[0], s[1], s[2]);
  }
  if (fields.count("space origin")) {
    const auto o = ExactNumbers(fields["space origin"], 3, source, "space origin");
    v.origin = Eigen::Vector3d(o[0], o[1], o[2]);
  }
  if (fields.count("space units")) {
    std::string u = fields["space units"];
    for (char& c : u) if (c == '"') c = ' ';
    const auto w = internal::SplitWords(u);
    if (!w.empty() && w[0] == "m") { v.spacing *= 1000.0; v.origin *= 1000.0; }
    else if (!w.empty() && w[0] == "cm") { v.spacing *= 10.0; v.origin *= 10.0; }
  }
  CheckGeometry(v, source);
  const std::string encoding = internal::ToLower(need("encoding"));
  const bool big_endian = fields.count("endian") && internal::ToLower(fields["endian"]) == "big";
  std::string detached;
  std::string_view payload;
  if (fields.count("data file") || fields.count("datafile")) {
    const std::string name = fields.count("data file") ? fields["data file"] : fields["datafile"];
    if (name.rfind("LIST", 0) == 0 || name.find('%') != std::string::npos) {
      throw FormatError(source, "multi-file NRRD data is not supported", "field 'data file'");
    }
    detached = ReadDetached(source, name);
    payload = detached;
  } else {
    if (!blank) throw FormatError(source, "NRRD header has no blank line before the data");
    payload = bytes.substr(lines.position());
  }
  if (fields.count("byte skip")) {
    std::int64_t skip;
    if (!internal::ParseInt64(fields["byte skip"], &skip) || skip < 0 ||
        static_cast<std::uint64_t>(skip) > payload.size()) {
      throw FormatError(source, "invalid byte skip", "field 'byte skip'");
    }
    payload.remove_prefix(static_cast<std::size_t>(skip));
  }
  const std::size_t data_bytes = static_cast<std::size_t>(v.num_voxels()) * VoxelBytes(type);
  if (encoding == "raw") {
    v.labels = ConvertVoxels(payload, type, big_endian, v.num_voxels(), 0, 0, source);
  } else if (encoding == "gzip" || encoding == "gz") {
    const std::string raw = InflateUpTo(payload, source, false, data_bytes);
    v.labels = ConvertVoxels(raw, type, big_endian, v.num_voxels(), 0, 0, source);
  } else if (encoding == "ascii" || encoding == "text" || encoding == "txt") {
    std::string text(payload);
    for (char& c : text) if (c == '\n' || c == '\r' || c == ',') c = ' ';
    const auto words = internal::SplitWords(text);
    if (static_cast<std::int64_t>(words.size()) < v.num_voxels()) {
      throw FormatError(source, "ASCII data has " + std::to_string(words.size()) +
                                    " values, " + std::to_string(v.num_voxels()) + " needed");
    }
    v.labels.resize(static_cast<std::size_t>(v.num_voxels()));
    for (std::size_t i = 0; i < v.labels.size(); ++i) {
      double d;
      if (!internal::ParseDouble(words[i], &d) || d != std::floor(d) || std::abs(d) > 2147483647.0) {
        throw FormatError(source, "voxel " + std::to_string(i) + " is not an integer label");
      }
      v.labels[i] = static_cast<std::int32_t>(d);
    }
  } else {
    throw FormatError(source, "unsupported encoding '" + encoding + "' (raw, gzip, ascii)",
                      "field 'encoding'");
  }
  return v;
}


namespace label_internal {

std::string EncodeNrrd(const LabelVolume& volume, const std::string& raw, bool int16) {
  std::string bytes;
    std::ostringstream o;
    o.precision(17);
    o << "NRRD0004\n# written by ResectAR\ntype: " << (int16 ? "int16" : "int32")
      << "\ndimension: 3\n";
    if (volume.space != Space::kUnknown) {
      o << "space: " << (volume.space == Space::kRAS ? "right-anterior-superior"
                                                     : "left-posterior-superior") << "\n";
    } else {
      o << "space dimension: 3\n";
    }
    o << "sizes: " << volume.size[0] << ' ' << volume.size[1] << ' ' << volume.size[2] << "\n";
    o << "space directions:";
    for (int a = 0; a < 3; ++a) {
      const Eigen::Vector3d axis = volume.direction.col(a) * volume.spacing[a];
      o << " (" << axis[0] << ',' << axis[1] << ',' << axis[2] << ')';
    }
    o << "\nkinds: domain domain domain\nendian: little\nencoding: gzip\n";
    o << "space origin: (" << volume.origin[0] << ',' << volume.origin[1] << ','
      << volume.origin[2] << ")\n\n";
    bytes = o.str() + GzipCompress(raw);
  return bytes;
}

}  // namespace label_internal
}  // namespace resectar::io
