// MetaImage (.mha, .mhd with .raw/.zraw): text header, TransformMatrix, LPS by convention.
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

LabelVolume ParseMetaImage(std::string_view bytes, const std::string& source) {
  internal::LineReader lines(bytes, source);
  std::string_view line;
  std::map<std::string, std::string> fields;
  bool have_data_file = false;
  std::size_t data_start = 0;
  int header_lines = 0;
  while (lines.Next(&line)) {
    if (++header_lines > 200) lines.Fail("no ElementDataFile within 200 header lines");
    const auto eq = line.find('=');
    if (eq == std::string_view::npos) {
      if (internal::Trim(line).empty()) continue;
      lines.Fail("not a MetaImage header line (expected 'Key = Value')");
    }
    const std::string key = internal::ToLower(internal::Trim(line.substr(0, eq)));
    fields[key] = std::string(internal::Trim(line.substr(eq + 1)));
    if (key == "elementdatafile") {  // always the last header field
      have_data_file = true;
      data_start = lines.position();
      break;
    }
  }
  if (!fields.count("ndims") && !fields.count("objecttype")) {
    throw FormatError(source, "not a MetaImage file (no ObjectType or NDims)");
  }
  if (!have_data_file) throw FormatError(source, "MetaImage header has no ElementDataFile");
  auto need = [&](const char* key) -> const std::string& {
    const auto it = fields.find(key);
    if (it == fields.end()) throw FormatError(source, std::string("MetaImage header lacks '") + key + "'");
    return it->second;
  };
  LabelVolume v;
  v.format = "metaimage";
  v.space = Space::kLPS;  // ITK's world frame
  if (need("ndims") != "3") throw FormatError(source, "NDims " + need("ndims") + ": 3 needed");
  if (fields.count("elementnumberofchannels") && fields["elementnumberofchannels"] != "1") {
    throw FormatError(source, "multi-channel images are not label volumes");
  }
  VoxelType type;
  if (!NamedType(need("elementtype"), &type)) {
    throw FormatError(source, "unsupported ElementType '" + need("elementtype") + "'");
  }
  v.size = SizeFrom(ExactNumbers(need("dimsize"), 3, source, "DimSize"), source, "DimSize");
  CheckSize(v.size, source);
  for (const char* key : {"elementspacing", "elementsize"}) {
    if (fields.count(key)) {
      const auto s = ExactNumbers(fields[key], 3, source, key);
      v.spacing = Eigen::Vector3d(s[0], s[1], s[2]);
      break;
    }
  }
  for (const char* key : {"offset", "origin", "position"}) {
    if (fields.count(key)) {
      const auto o = ExactNumbers(fields[key], 3, source, key);
      v.origin = Eigen::Vector3d(o[0], o[1], o[2]);
      break;
    }
  }
  for (const char* key : {"transformmatrix", "rotation", "orientation"}) {
    if (fields.count(key)) {
      // Stored axis by axis: the first three numbers are the world direction of axis i.
      const auto m = ExactNumbers(fields[key], 9, source, key);
      for (int a = 0; a < 3; ++a) v.direction.col(a) << m[3 * a], m[3 * a + 1], m[3 * a + 2];
      break;
    }
  }
  CheckGeometry(v, source);
  auto is_true = [&](const char* key) {
    return fields.count(key) && internal::ToLower(fields[key]) == "true";
  };
  const bool big_endian = is_true("elementbyteordermsb") || is_true("binarydatabyteordermsb");
  const bool compressed = is_true("compresseddata");
  const std::string& data_file = fields["elementdatafile"];
  std::string detached;
  std::string_view payload;
  if (data_file == "LOCAL" || data_file == "local") {
    payload = bytes.substr(data_start);
  } else {
    if (data_file.find(' ') != std::string::npos || data_file == "LIST") {
      throw FormatError(source, "multi-file MetaImage data is not supported");
    }
    detached = ReadDetached(source, data_file);
    payload = detached;
  }
  const std::size_t data_bytes = static_cast<std::size_t>(v.num_voxels()) * VoxelBytes(type);
  if (compressed) {
    const std::string raw = InflateUpTo(payload, source, true, data_bytes);
    v.labels = ConvertVoxels(raw, type, big_endian, v.num_voxels(), 0, 0, source);
  } else {
    v.labels = ConvertVoxels(payload, type, big_endian, v.num_voxels(), 0, 0, source);
  }
  return v;
}


namespace label_internal {

std::string EncodeMetaImage(const LabelVolume& volume, const std::string& raw, bool int16) {
  std::string bytes;
    LabelVolume v = volume;
    if (v.space == Space::kRAS) v.ConvertTo(Space::kLPS);
    std::ostringstream o;
    o.precision(17);
    o << "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
      << "CompressedData = False\nTransformMatrix = " << Vec(v.direction.col(0)) << ' '
      << Vec(v.direction.col(1)) << ' ' << Vec(v.direction.col(2)) << "\nOffset = "
      << Vec(v.origin) << "\nElementSpacing = " << Vec(v.spacing) << "\nDimSize = " << v.size[0]
      << ' ' << v.size[1] << ' ' << v.size[2] << "\nElementType = "
      << (int16 ? "MET_SHORT" : "MET_INT") << "\nElementDataFile = LOCAL\n";
    bytes = o.str() + raw;
  return bytes;
}

}  // namespace label_internal
}  // namespace resectar::io
