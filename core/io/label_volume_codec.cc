#include "core/io/label_volume_codec.h"

#include <Eigen/Dense>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/parse_util.h"

namespace resectar::io::label_internal {

using base::FormatError;
using internal::ByteReader;


std::size_t VoxelBytes(VoxelType t) {
  switch (t) {
    case VoxelType::kInt8: case VoxelType::kUInt8: return 1;
    case VoxelType::kInt16: case VoxelType::kUInt16: return 2;
    case VoxelType::kInt32: case VoxelType::kUInt32: case VoxelType::kFloat32: return 4;
    default: return 8;
  }
}

void CheckSize(const Eigen::Vector3i& size, const std::string& source) {
  if ((size.array() <= 0).any()) {
    throw FormatError(source, "volume size has a zero or negative dimension");
  }
  if (static_cast<std::int64_t>(size[0]) * size[1] * size[2] > kMaxVoxels) {
    throw FormatError(source, "volume has more than 2^31 voxels");
  }
}

void CheckGeometry(const LabelVolume& v, const std::string& source) {
  if (!v.spacing.allFinite() || (v.spacing.array() <= 0.0).any()) {
    throw FormatError(source, "voxel spacing must be positive and finite");
  }
  if (!v.origin.allFinite()) throw FormatError(source, "origin is not finite");
  if (!v.direction.allFinite() || std::abs(v.direction.determinant()) < 1e-6) {
    throw FormatError(source, "direction cosines are degenerate (axes parallel or zero)");
  }
}

// Converts raw voxel bytes into labels; non-integer values are an error.
std::vector<std::int32_t> ConvertVoxels(std::string_view raw, VoxelType type, bool big_endian,
                                        std::int64_t n, double slope, double inter,
                                        const std::string& source) {
  const std::size_t need = static_cast<std::size_t>(n) * VoxelBytes(type);
  if (raw.size() < need) {
    throw FormatError(source, "voxel data has " + std::to_string(raw.size()) + " bytes, " +
                                  std::to_string(need) + " needed (truncated)");
  }
  ByteReader r(raw, source, big_endian);
  std::vector<std::int32_t> labels(static_cast<std::size_t>(n));
  const bool scaled = slope != 0.0 && (slope != 1.0 || inter != 0.0);
  for (std::int64_t i = 0; i < n; ++i) {
    double v = 0.0;
    switch (type) {
      case VoxelType::kInt8: v = r.Read<std::int8_t>("voxel"); break;
      case VoxelType::kUInt8: v = r.Read<std::uint8_t>("voxel"); break;
      case VoxelType::kInt16: v = r.Read<std::int16_t>("voxel"); break;
      case VoxelType::kUInt16: v = r.Read<std::uint16_t>("voxel"); break;
      case VoxelType::kInt32: v = r.Read<std::int32_t>("voxel"); break;
      case VoxelType::kUInt32: v = r.Read<std::uint32_t>("voxel"); break;
      case VoxelType::kInt64: v = static_cast<double>(r.Read<std::int64_t>("voxel")); break;
      case VoxelType::kUInt64: v = static_cast<double>(r.Read<std::uint64_t>("voxel")); break;
      case VoxelType::kFloat32: v = r.Read<float>("voxel"); break;
      case VoxelType::kFloat64: v = r.Read<double>("voxel"); break;
    }
    if (scaled) v = v * slope + inter;
    if (!std::isfinite(v) || v != std::floor(v) || v < -2147483648.0 || v > 2147483647.0) {
      throw FormatError(source, "voxel " + std::to_string(i) + " has value " + std::to_string(v) +
                                    ", not an integer label (is this an intensity image rather "
                                    "than a segmentation?)");
    }
    labels[static_cast<std::size_t>(i)] = static_cast<std::int32_t>(v);
  }
  return labels;
}

// Inflates at most `limit` bytes (more data is left unread).
std::string InflateUpTo(std::string_view compressed, const std::string& source, bool zlib_header,
                        std::size_t limit) {
  z_stream zs{};
  if (inflateInit2(&zs, zlib_header ? MAX_WBITS : 16 + MAX_WBITS) != Z_OK) {
    throw FormatError(source, "cannot initialise decompression");
  }
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(compressed.data()));
  zs.avail_in = static_cast<uInt>(std::min<std::size_t>(compressed.size(), UINT32_MAX));
  std::string out;
  char buffer[1 << 16];
  while (out.size() < limit) {
    zs.next_out = reinterpret_cast<Bytef*>(buffer);
    zs.avail_out = static_cast<uInt>(std::min(sizeof(buffer), limit - out.size()));
    const uInt before = zs.avail_out;
    const int ret = inflate(&zs, Z_NO_FLUSH);
    out.append(buffer, before - zs.avail_out);
    if (ret == Z_STREAM_END) break;
    if (ret != Z_OK || (before == zs.avail_out && zs.avail_in == 0)) {
      inflateEnd(&zs);
      throw FormatError(source, "compressed data is corrupt or truncated");
    }
  }
  inflateEnd(&zs);
  return out;
}

bool IsGzip(std::string_view bytes) {
  return bytes.size() >= 2 && static_cast<unsigned char>(bytes[0]) == 0x1f &&
         static_cast<unsigned char>(bytes[1]) == 0x8b;
}

bool NamedType(const std::string& name, VoxelType* t) {
  static const std::map<std::string, VoxelType> kTypes = {
      {"signed char", VoxelType::kInt8}, {"int8", VoxelType::kInt8}, {"int8_t", VoxelType::kInt8},
      {"uchar", VoxelType::kUInt8}, {"unsigned char", VoxelType::kUInt8},
      {"uint8", VoxelType::kUInt8}, {"uint8_t", VoxelType::kUInt8},
      {"short", VoxelType::kInt16}, {"short int", VoxelType::kInt16},
      {"signed short", VoxelType::kInt16}, {"signed short int", VoxelType::kInt16},
      {"int16", VoxelType::kInt16}, {"int16_t", VoxelType::kInt16},
      {"ushort", VoxelType::kUInt16}, {"unsigned short", VoxelType::kUInt16},
      {"unsigned short int", VoxelType::kUInt16}, {"uint16", VoxelType::kUInt16},
      {"uint16_t", VoxelType::kUInt16}, {"int", VoxelType::kInt32},
      {"signed int", VoxelType::kInt32}, {"int32", VoxelType::kInt32},
      {"int32_t", VoxelType::kInt32}, {"uint", VoxelType::kUInt32},
      {"unsigned int", VoxelType::kUInt32}, {"uint32", VoxelType::kUInt32},
      {"uint32_t", VoxelType::kUInt32}, {"longlong", VoxelType::kInt64},
      {"long long", VoxelType::kInt64}, {"int64", VoxelType::kInt64},
      {"int64_t", VoxelType::kInt64}, {"ulonglong", VoxelType::kUInt64},
      {"unsigned long long", VoxelType::kUInt64}, {"uint64", VoxelType::kUInt64},
      {"uint64_t", VoxelType::kUInt64}, {"float", VoxelType::kFloat32},
      {"double", VoxelType::kFloat64},
      // MetaImage names
      {"met_char", VoxelType::kInt8}, {"met_uchar", VoxelType::kUInt8},
      {"met_short", VoxelType::kInt16}, {"met_ushort", VoxelType::kUInt16},
      {"met_int", VoxelType::kInt32}, {"met_uint", VoxelType::kUInt32},
      {"met_long", VoxelType::kInt32}, {"met_ulong", VoxelType::kUInt32},
      {"met_long_long", VoxelType::kInt64}, {"met_ulong_long", VoxelType::kUInt64},
      {"met_float", VoxelType::kFloat32}, {"met_double", VoxelType::kFloat64}};
  const auto it = kTypes.find(internal::ToLower(name));
  if (it == kTypes.end()) return false;
  *t = it->second;
  return true;
}

std::vector<double> Numbers(std::string_view text, const std::string& source,
                            const std::string& field) {
  std::string cleaned(text);
  for (char& c : cleaned) {
    if (c == '(' || c == ')' || c == ',') c = ' ';
  }
  std::vector<double> out;
  for (auto w : internal::SplitWords(cleaned)) {
    double d;
    if (!internal::ParseDouble(w, &d)) {
      throw FormatError(source, "'" + std::string(w) + "' is not a number", "field '" + field + "'");
    }
    out.push_back(d);
  }
  return out;
}

std::vector<double> ExactNumbers(std::string_view text, std::size_t n, const std::string& source,
                                 const std::string& field) {
  auto v = Numbers(text, source, field);
  if (v.size() != n) {
    throw FormatError(source, "needs " + std::to_string(n) + " numbers, has " +
                                  std::to_string(v.size()), "field '" + field + "'");
  }
  return v;
}

Eigen::Vector3i SizeFrom(const std::vector<double>& s, const std::string& source,
                         const std::string& field) {
  Eigen::Vector3i out;
  for (int a = 0; a < 3; ++a) {
    if (s[a] != std::floor(s[a]) || s[a] < 1 || s[a] > 1e9) {
      throw FormatError(source, "sizes must be positive integers", "field '" + field + "'");
    }
    out[a] = static_cast<int>(s[a]);
  }
  return out;
}

// Reads a detached data file named in the header at `source`; errors name both.
std::string ReadDetached(const std::string& source, const std::string& name) {
  const std::filesystem::path p(name);
  const std::filesystem::path full =
      p.is_absolute() ? p : std::filesystem::path(source).parent_path() / p;
  try {
    return base::ReadFileBytes(full);
  } catch (const base::IoError& e) {
    throw FormatError(source, "its data file cannot be read: " + std::string(e.what()));
  }
}

std::string GzipCompress(const std::string& raw) {
  z_stream zs{};
  deflateInit2(&zs, 6, Z_DEFLATED, 16 + MAX_WBITS, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&zs, raw.size()) + 64, '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(raw.data()));
  zs.avail_in = static_cast<uInt>(raw.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  deflate(&zs, Z_FINISH);
  out.resize(zs.total_out);
  deflateEnd(&zs);
  return out;
}

std::string RawLabels(const LabelVolume& v, bool* is_int16) {
  std::int32_t lo = 0, hi = 0;
  for (auto l : v.labels) { lo = std::min(lo, l); hi = std::max(hi, l); }
  *is_int16 = lo >= -32768 && hi <= 32767;
  std::string raw;
  raw.reserve(v.labels.size() * (*is_int16 ? 2 : 4));
  for (auto l : v.labels) {
    if (*is_int16) {
      const auto s = static_cast<std::int16_t>(l);
      raw.append(reinterpret_cast<const char*>(&s), 2);
    } else {
      raw.append(reinterpret_cast<const char*>(&l), 4);
    }
  }
  return raw;
}

std::string Vec(const Eigen::Vector3d& v) {
  std::ostringstream o;
  o.precision(17);
  o << v[0] << ' ' << v[1] << ' ' << v[2];
  return o.str();
}

}  // namespace resectar::io::label_internal
