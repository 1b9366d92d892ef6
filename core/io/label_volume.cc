#include "core/io/label_volume.h"

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/label_volume_codec.h"

// The formats each have their own file (nifti.cc, nrrd.cc, metaimage.cc); this one holds what
// they share at the top: label counts, space conversion, and the dispatch by extension.
namespace resectar::io {

using base::FormatError;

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

void WriteLabelVolume(const std::filesystem::path& path, const LabelVolume& volume) {
  if (static_cast<std::int64_t>(volume.labels.size()) != volume.num_voxels()) {
    throw base::InputError("label volume has " + std::to_string(volume.labels.size()) +
                           " voxels but its size says " + std::to_string(volume.num_voxels()));
  }
  const std::string ext = base::LowerExtension(path);
  bool int16 = false;
  const std::string raw = label_internal::RawLabels(volume, &int16);
  std::string bytes;
  if (ext == "nii" || ext == "nii.gz") {
    bytes = label_internal::EncodeNifti(volume, raw, int16, ext == "nii.gz");
  } else if (ext == "nrrd") {
    bytes = label_internal::EncodeNrrd(volume, raw, int16);
  } else if (ext == "mha") {
    bytes = label_internal::EncodeMetaImage(volume, raw, int16);
  } else {
    throw base::InputError(path.string() + ": cannot write label volume format '." + ext +
                           "' (use .nii, .nii.gz, .nrrd or .mha)");
  }
  base::WriteFileAtomic(path, bytes);
}

}  // namespace resectar::io
