// Label volumes (segmentations): NIfTI-1 (.nii, .nii.gz), NRRD (.nrrd, .nhdr + detached data)
// and MetaImage (.mha, .mhd + .raw/.zraw). Spacing, origin and direction cosines are honoured:
// the world position of voxel (i, j, k) is origin + direction · diag(spacing) · (i, j, k).
//
// Written by hand instead of through VTK's readers because VTK 9.1 keeps only spacing and
// origin in vtkImageData for NRRD and MetaImage (the direction is dropped) and returns NIfTI's
// orientation as a separate matrix after flipping the data; those differences are exactly the
// silent misregistration a surgical system must not have. The headers are small text (NRRD,
// MetaImage) or a fixed 348-byte struct (NIfTI-1); the voxel data is raw or zlib/gzip (zlib).
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "core/io/mesh_io.h"

namespace resectar::io {

struct LabelVolume {
  Eigen::Vector3i size = Eigen::Vector3i::Zero();          // voxels along i, j, k
  Eigen::Vector3d spacing = Eigen::Vector3d::Ones();       // [mm]
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();        // centre of voxel (0,0,0) [mm]
  Eigen::Matrix3d direction = Eigen::Matrix3d::Identity(); // column a = world direction of axis a
  Space space = Space::kUnknown;  // the world frame of origin/direction (NIfTI: RAS, ITK: LPS)
  std::vector<std::int32_t> labels;  // i fastest, then j, then k
  std::string format;                // "nifti", "nrrd", "metaimage"

  std::int64_t num_voxels() const {
    return static_cast<std::int64_t>(size[0]) * size[1] * size[2];
  }
  std::int32_t at(int i, int j, int k) const {
    return labels[static_cast<std::size_t>(i) +
                  static_cast<std::size_t>(size[0]) * (j + static_cast<std::size_t>(size[1]) * k)];
  }
  // World position [mm] of a (possibly fractional) voxel index.
  Eigen::Vector3d WorldFromIndex(const Eigen::Vector3d& ijk) const {
    return origin + direction * spacing.asDiagonal() * ijk;
  }
  // Voxel count of every label present (label 0 included).
  std::map<std::int32_t, std::int64_t> LabelCounts() const;
  // Expresses origin and direction in another space (RAS <-> LPS negates x and y).
  void ConvertTo(Space target);
};

bool IsLabelVolumeExtension(const std::string& lower_extension);  // nii, nii.gz, nrrd, nhdr, mha, mhd

// Reads a label volume; throws IoError / FormatError naming the file. Non-integer voxel values
// are rejected (an intensity image is not a segmentation).
LabelVolume ReadLabelVolume(const std::filesystem::path& path);

// In-memory parsers (detached data files are looked up next to `source`).
LabelVolume ParseNifti(std::string_view bytes, const std::string& source);
LabelVolume ParseNrrd(std::string_view bytes, const std::string& source);
LabelVolume ParseMetaImage(std::string_view bytes, const std::string& source);

// Writers (atomic): .nii / .nii.gz (sform and qform set, int16 or int32 as needed), .nrrd
// (gzip) and .mha (raw). The volume is written in its own space; NIfTI requires RAS, so a
// volume in LPS is converted on the way.
void WriteLabelVolume(const std::filesystem::path& path, const LabelVolume& volume);

}  // namespace resectar::io
