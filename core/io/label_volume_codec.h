// Shared by the label-volume codecs (label_volume.cc and one file per format: nifti.cc,
// nrrd.cc, metaimage.cc): voxel types and their conversion, size and geometry checks,
// (de)compression, text-header helpers, and the writers' byte helpers. Internal to core/io.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "core/io/label_volume.h"

namespace resectar::io::label_internal {

constexpr std::int64_t kMaxVoxels = std::int64_t{1} << 31;

enum class VoxelType { kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kInt64, kUInt64, kFloat32, kFloat64 };

std::size_t VoxelBytes(VoxelType t);
void CheckSize(const Eigen::Vector3i& size, const std::string& source);
void CheckGeometry(const LabelVolume& v, const std::string& source);
// Converts raw voxel bytes into labels; non-integer values are an error.
std::vector<std::int32_t> ConvertVoxels(std::string_view raw, VoxelType type, bool big_endian, std::int64_t n,
                                        double slope, double inter, const std::string& source);
// Inflates at most `limit` bytes (more data is left unread).
std::string InflateUpTo(std::string_view compressed, const std::string& source, bool zlib_header, std::size_t limit);
bool IsGzip(std::string_view bytes);

// Text headers (NRRD, MetaImage).
bool NamedType(const std::string& name, VoxelType* t);
std::vector<double> Numbers(std::string_view text, const std::string& source, const std::string& field);
std::vector<double> ExactNumbers(std::string_view text, std::size_t n, const std::string& source,
                                 const std::string& field);
Eigen::Vector3i SizeFrom(const std::vector<double>& s, const std::string& source, const std::string& field);
std::string ReadDetached(const std::string& source, const std::string& name);

// Writers.
template <typename T>
void Put(std::string* s, std::size_t offset, T value) {
  std::memcpy(s->data() + offset, &value, sizeof(T));
}
std::string GzipCompress(const std::string& raw);
// The labels as little-endian int16 when they fit (is_int16), else int32.
std::string RawLabels(const LabelVolume& v, bool* is_int16);
std::string Vec(const Eigen::Vector3d& v);

// One encoder per format: the file's bytes for `volume` (raw: RawLabels' bytes).
std::string EncodeNifti(const LabelVolume& volume, const std::string& raw, bool int16, bool gzip);
std::string EncodeNrrd(const LabelVolume& volume, const std::string& raw, bool int16);
std::string EncodeMetaImage(const LabelVolume& volume, const std::string& raw, bool int16);

}  // namespace resectar::io::label_internal
