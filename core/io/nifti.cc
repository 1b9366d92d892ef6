// NIfTI-1 (.nii, .nii.gz): the fixed 348-byte header, sform/qform, scaling.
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

namespace {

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


namespace label_internal {

std::string EncodeNifti(const LabelVolume& volume, const std::string& raw, bool int16, bool gzip) {
  std::string bytes;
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
  return gzip ? GzipCompress(bytes) : bytes;
}

}  // namespace label_internal
}  // namespace resectar::io
