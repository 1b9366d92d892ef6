#include "core/io/label_volume.h"

#include <Eigen/Dense>
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <sstream>

#include <Eigen/Geometry>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/parse_util.h"

namespace resectar::io {

using base::FormatError;
using internal::ByteReader;

std::map<std::int32_t, std::int64_t> LabelVolume::LabelCounts() const {
  std::map<std::int32_t, std::int64_t> counts;
  // Labels are few; a run-length cache avoids a map look-up per voxel.
  std::int32_t last = 0;
  std::int64_t run = 0;
  for (std::int32_t v : labels) {
    if (v == last) {
      ++run;
      continue;
    }
    if (run) counts[last] += run;
    last = v;
    run = 1;
  }
  if (run) counts[last] += run;
  return counts;
}

void LabelVolume::ConvertTo(Space target) {
  if (target == space || target == Space::kUnknown) return;
  if (space == Space::kUnknown) {
    throw base::InputError("cannot convert a label volume of unknown space");
  }
  const Eigen::Vector3d flip(-1.0, -1.0, 1.0);
  origin = flip.asDiagonal() * origin;
  direction = flip.asDiagonal() * direction;
  space = target;
}

bool IsLabelVolumeExtension(const std::string& e) {
  return e == "nii" || e == "nii.gz" || e == "nrrd" || e == "nhdr" || e == "mha" || e == "mhd";
}

namespace {

constexpr std::int64_t kMaxVoxels = std::int64_t{1} << 31;

enum class VoxelType { kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kInt64, kUInt64,
                       kFloat32, kFloat64 };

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

// ---------------------------------------------------------------- NIfTI-1

bool NiftiType(int code, VoxelType* t) {
  switch (code) {
    case 2: *t = VoxelType::kUInt8; return true;
    case 4: *t = VoxelType::kInt16; return true;
    case 8: *t = VoxelType::kInt32; return true;
    case 16: *t = VoxelType::kFloat32; return true;
    case 64: *t = VoxelType::kFloat64; return true;
    case 256: *t = VoxelType::kInt8; return true;
    case 512: *t = VoxelType::kUInt16; return true;
    case 768: *t = VoxelType::kUInt32; return true;
    case 1024: *t = VoxelType::kInt64; return true;
    case 1280: *t = VoxelType::kUInt64; return true;
    default: return false;
  }
}

LabelVolume ParseNiftiUncompressed(std::string_view bytes, const std::string& source,
                                   bool* need_more, std::size_t* needed) {
  if (bytes.size() < 348) {
    throw FormatError(source, "too short for a NIfTI-1 header (" + std::to_string(bytes.size()) +
                                  " bytes, 348 needed)");
  }
  std::int32_t sizeof_hdr;
  std::memcpy(&sizeof_hdr, bytes.data(), 4);
  bool big_endian = false;
  if (sizeof_hdr != 348) {
    const std::int32_t swapped = static_cast<std::int32_t>(__builtin_bswap32(static_cast<std::uint32_t>(sizeof_hdr)));
    if (swapped == 348) {
      big_endian = true;
    } else if (sizeof_hdr == 540 || swapped == 540) {
      throw FormatError(source, "NIfTI-2 files are not supported; save as NIfTI-1");
    } else {
      throw FormatError(source, "not a NIfTI-1 file (header size field is not 348)");
    }
  }
  const std::string_view magic = bytes.substr(344, 4);
  if (magic.substr(0, 3) == "ni1") {
    throw FormatError(source, "a NIfTI header/image pair (.hdr/.img) is not supported; "
                              "save as a single .nii or .nii.gz");
  }
  if (magic.substr(0, 3) != "n+1") throw FormatError(source, "NIfTI magic is not 'n+1'");
  ByteReader r(bytes, source, big_endian);
  auto i16 = [&](std::size_t off) { r.Seek(off); return r.Read<std::int16_t>("header"); };
  auto f32 = [&](std::size_t off) { r.Seek(off); return static_cast<double>(r.Read<float>("header")); };
  const int ndim = i16(40);
  if (ndim < 3 || ndim > 7) {
    throw FormatError(source, "has " + std::to_string(ndim) + " dimensions, a 3D volume needed");
  }
  LabelVolume v;
  v.format = "nifti";
  v.space = Space::kRAS;
  for (int a = 0; a < 3; ++a) v.size[a] = i16(42 + 2 * a);
  for (int a = 3; a < ndim; ++a) {
    if (i16(42 + 2 * a) > 1) {
      throw FormatError(source, "is a 4D (or higher) image; a single 3D label volume needed");
    }
  }
  CheckSize(v.size, source);
  VoxelType type;
  const int datatype = i16(70);
  if (!NiftiType(datatype, &type)) {
    throw FormatError(source, "NIfTI datatype " + std::to_string(datatype) +
                                  " is not supported for labels");
  }
  const double qfac = f32(76) < 0 ? -1.0 : 1.0;
  const Eigen::Vector3d pixdim(std::abs(f32(80)), std::abs(f32(84)), std::abs(f32(88)));
  const double vox_offset = f32(108);
  const double slope = f32(112), inter = f32(116);
  r.Seek(123);
  const int units = r.Read<std::uint8_t>("header") & 7;
  const double to_mm = units == 1 ? 1000.0 : units == 3 ? 0.001 : 1.0;  // 0 (unknown) = mm
  const int qform_code = i16(252), sform_code = i16(254);
  if (sform_code > 0) {
    Eigen::Matrix<double, 3, 4> s;
    for (int row = 0; row < 3; ++row) {
      for (int c = 0; c < 4; ++c) s(row, c) = f32(280 + 16 * row + 4 * c);
    }
    for (int a = 0; a < 3; ++a) {
      v.spacing[a] = s.col(a).norm();
      v.direction.col(a) = v.spacing[a] > 0 ? Eigen::Vector3d(s.col(a) / v.spacing[a])
                                            : Eigen::Vector3d::Zero();
    }
    v.origin = s.col(3);
  } else if (qform_code > 0) {
    const double b = f32(256), c = f32(260), d = f32(264);
    const double a = std::sqrt(std::max(0.0, 1.0 - (b * b + c * c + d * d)));
    Eigen::Matrix3d R;
    R << a * a + b * b - c * c - d * d, 2 * b * c - 2 * a * d, 2 * b * d + 2 * a * c,
        2 * b * c + 2 * a * d, a * a + c * c - b * b - d * d, 2 * c * d - 2 * a * b,
        2 * b * d - 2 * a * c, 2 * c * d + 2 * a * b, a * a + d * d - c * c - b * b;
    R.col(2) *= qfac;
    v.direction = R;
    v.spacing = pixdim;
    v.origin = Eigen::Vector3d(f32(268), f32(272), f32(276));
  } else {
    v.spacing = pixdim;  // NIfTI "method 1": no orientation, only voxel sizes
    v.space = Space::kUnknown;
  }
  v.spacing *= to_mm;
  v.origin *= to_mm;
  CheckGeometry(v, source);
  if (!(vox_offset >= 348.0) || vox_offset > 1e9) {
    throw FormatError(source, "vox_offset " + std::to_string(vox_offset) + " is invalid");
  }
  const auto offset = static_cast<std::size_t>(vox_offset);
  const std::size_t data_bytes = static_cast<std::size_t>(v.num_voxels()) * VoxelBytes(type);
  *needed = offset + data_bytes;
  if (bytes.size() < *needed) {
    if (need_more) {
      *need_more = true;
      return v;
    }
    throw FormatError(source, "voxel data is truncated (" + std::to_string(bytes.size()) +
                                  " bytes, " + std::to_string(*needed) + " needed)");
  }
  v.labels = ConvertVoxels(bytes.substr(offset, data_bytes), type, big_endian, v.num_voxels(),
                           slope, inter, source);
  return v;
}

// ---------------------------------------------------------------- text headers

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

}  // namespace

LabelVolume ParseNifti(std::string_view bytes, const std::string& source) {
  std::size_t needed = 0;
  if (IsGzip(bytes)) {
    const std::string header = InflateUpTo(bytes, source, false, 352);
    bool need_more = false;
    ParseNiftiUncompressed(header, source, &need_more, &needed);
    const std::string all = InflateUpTo(bytes, source, false, needed);
    return ParseNiftiUncompressed(all, source, nullptr, &needed);
  }
  return ParseNiftiUncompressed(bytes, source, nullptr, &needed);
}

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

LabelVolume ReadLabelVolume(const std::filesystem::path& path) {
  const std::string ext = base::LowerExtension(path);
  if (!IsLabelVolumeExtension(ext)) {
    throw base::InputError(path.string() + ": unsupported label volume format '." + ext +
                           "' (expected .nii, .nii.gz, .nrrd, .nhdr, .mha or .mhd)");
  }
  const std::string bytes = base::ReadFileBytes(path);
  if (bytes.empty()) throw FormatError(path.string(), "file is empty");
  if (ext == "nii" || ext == "nii.gz") return ParseNifti(bytes, path.string());
  if (ext == "nrrd" || ext == "nhdr") return ParseNrrd(bytes, path.string());
  return ParseMetaImage(bytes, path.string());
}

// ---------------------------------------------------------------- writers

namespace {

template <typename T>
void Put(std::string* s, std::size_t offset, T value) {
  std::memcpy(s->data() + offset, &value, sizeof(T));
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

}  // namespace

void WriteLabelVolume(const std::filesystem::path& path, const LabelVolume& volume) {
  if (static_cast<std::int64_t>(volume.labels.size()) != volume.num_voxels()) {
    throw base::InputError("label volume has " + std::to_string(volume.labels.size()) +
                           " voxels but its size says " + std::to_string(volume.num_voxels()));
  }
  const std::string ext = base::LowerExtension(path);
  bool int16 = false;
  const std::string raw = RawLabels(volume, &int16);
  std::string bytes;
  if (ext == "nii" || ext == "nii.gz") {
    LabelVolume v = volume;
    if (v.space == Space::kLPS) v.ConvertTo(Space::kRAS);
    std::string h(352, '\0');
    Put<std::int32_t>(&h, 0, 348);
    Put<char>(&h, 38, 'r');
    Put<std::int16_t>(&h, 40, 3);
    for (int a = 0; a < 3; ++a) Put<std::int16_t>(&h, 42 + 2 * a, static_cast<std::int16_t>(v.size[a]));
    for (int a = 3; a < 8; ++a) Put<std::int16_t>(&h, 42 + 2 * a, 1);
    Put<std::int16_t>(&h, 70, int16 ? 4 : 8);
    Put<std::int16_t>(&h, 72, int16 ? 16 : 32);
    // qform from the rotation part (a reflection is carried by qfac on the third axis).
    Eigen::Matrix3d R = v.direction;
    double qfac = 1.0;
    if (R.determinant() < 0) {
      R.col(2) *= -1.0;
      qfac = -1.0;
    }
    // Orthonormalise (directions read from files are only nearly orthogonal).
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
    R = svd.matrixU() * svd.matrixV().transpose();
    const Eigen::Quaterniond q(R);
    const double sign = q.w() < 0 ? -1.0 : 1.0;
    Put<float>(&h, 76, static_cast<float>(qfac));
    for (int a = 0; a < 3; ++a) Put<float>(&h, 80 + 4 * a, static_cast<float>(v.spacing[a]));
    Put<float>(&h, 108, 352.0f);
    Put<float>(&h, 112, 1.0f);
    Put<std::uint8_t>(&h, 123, 2);  // millimetres
    Put<std::int16_t>(&h, 252, 1);  // scanner anatomical
    Put<std::int16_t>(&h, 254, 1);
    Put<float>(&h, 256, static_cast<float>(sign * q.x()));
    Put<float>(&h, 260, static_cast<float>(sign * q.y()));
    Put<float>(&h, 264, static_cast<float>(sign * q.z()));
    for (int a = 0; a < 3; ++a) Put<float>(&h, 268 + 4 * a, static_cast<float>(v.origin[a]));
    const Eigen::Matrix3d A = v.direction * v.spacing.asDiagonal();
    for (int row = 0; row < 3; ++row) {
      for (int c = 0; c < 3; ++c) Put<float>(&h, 280 + 16 * row + 4 * c, static_cast<float>(A(row, c)));
      Put<float>(&h, 280 + 16 * row + 12, static_cast<float>(v.origin[row]));
    }
    std::memcpy(h.data() + 344, "n+1\0", 4);
    bytes = h + raw;
    if (ext == "nii.gz") bytes = GzipCompress(bytes);
  } else if (ext == "nrrd") {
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
  } else if (ext == "mha") {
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
  } else {
    throw base::InputError(path.string() + ": cannot write label volume format '." + ext +
                           "' (use .nii, .nii.gz, .nrrd or .mha)");
  }
  base::WriteFileAtomic(path, bytes);
}

}  // namespace resectar::io
