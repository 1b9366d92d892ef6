#include <cmath>
#include <cstring>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <vtkMatrix4x4.h>
#include <vtkNIFTIImageReader.h>
#include <vtkImageData.h>
#include <vtkNew.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/label_volume.h"
#include "tests/test_util.h"

namespace resectar::io {
namespace {

using test::TempDir;

// A rotated, anisotropic volume with a recognisable label pattern.
LabelVolume Rotated(Space space) {
  LabelVolume v;
  v.size = {7, 5, 4};
  v.spacing = {0.8, 1.25, 3.0};
  v.origin = {-12.5, 40.25, 7.0};
  v.direction = (Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 3).normalized()) *
                 Eigen::AngleAxisd(0.25, Eigen::Vector3d::UnitZ()))
                    .toRotationMatrix();
  v.space = space;
  v.labels.resize(v.num_voxels());
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 5; ++j)
      for (int i = 0; i < 7; ++i) v.labels[i + 7 * (j + 5 * k)] = (i + 2 * j + 3 * k) % 4;
  return v;
}

void ExpectSameWorld(const LabelVolume& a, const LabelVolume& b, double tol) {
  ASSERT_EQ(a.size, b.size);
  EXPECT_EQ(a.labels, b.labels);
  for (const Eigen::Vector3d& ijk : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(6, 0, 0),
                                    Eigen::Vector3d(0, 4, 0), Eigen::Vector3d(6, 4, 3)}) {
    EXPECT_LT((a.WorldFromIndex(ijk) - b.WorldFromIndex(ijk)).norm(), tol) << ijk.transpose();
  }
}

class VolumeRoundTrip : public ::testing::TestWithParam<std::string> {};

TEST_P(VolumeRoundTrip, KeepsSpacingOriginAndDirection) {
  TempDir dir;
  const LabelVolume v = Rotated(Space::kRAS);
  const auto path = dir / ("labels." + GetParam());
  WriteLabelVolume(path, v);
  LabelVolume back = ReadLabelVolume(path);
  back.ConvertTo(Space::kRAS);  // MetaImage is written in LPS
  // NIfTI stores float32 geometry: 1e-4 mm.
  ExpectSameWorld(v, back, 1e-4);
}
INSTANTIATE_TEST_SUITE_P(Formats, VolumeRoundTrip,
                         ::testing::Values("nii", "nii.gz", "nrrd", "mha"),
                         [](const auto& info) {
                           std::string n = info.param;
                           for (char& c : n) c = c == '.' ? '_' : c;
                           return n;
                         });

// VTK's NIfTI reader is an independent implementation of the header: its sform must agree with
// the world positions we read and write.
TEST(LabelVolume, NiftiGeometryAgreesWithVtk) {
  TempDir dir;
  const LabelVolume v = Rotated(Space::kRAS);
  WriteLabelVolume(dir / "v.nii", v);
  vtkNew<vtkNIFTIImageReader> reader;
  reader->SetFileName((dir / "v.nii").c_str());
  reader->Update();
  vtkMatrix4x4* s = reader->GetSFormMatrix();
  ASSERT_NE(s, nullptr);
  // VTK keeps spacing and origin in the image and maps its data coordinates with the sform.
  const double* spacing = reader->GetOutput()->GetSpacing();
  const double* origin = reader->GetOutput()->GetOrigin();
  const Eigen::Vector3d ijk(3, 2, 1);
  Eigen::Vector3d data, vtk_world;
  for (int a = 0; a < 3; ++a) data[a] = origin[a] + spacing[a] * ijk[a];
  for (int r = 0; r < 3; ++r) {
    vtk_world[r] = s->GetElement(r, 0) * data[0] + s->GetElement(r, 1) * data[1] +
                   s->GetElement(r, 2) * data[2] + s->GetElement(r, 3);
  }
  EXPECT_LT((vtk_world - v.WorldFromIndex(ijk)).norm(), 1e-4);
  ASSERT_NE(reader->GetQFormMatrix(), nullptr);
}

TEST(LabelVolume, HandWrittenNrrdHeader) {
  // Axis i along world y (2 mm), axis j along −x (0.5 mm), axis k along z (4 mm).
  std::string nrrd =
      "NRRD0004\ntype: uchar\ndimension: 3\nspace: left-posterior-superior\nsizes: 2 2 2\n"
      "space directions: (0,2,0) (-0.5,0,0) (0,0,4)\nspace origin: (10,20,30)\n"
      "encoding: raw\n\n";
  for (int i = 0; i < 8; ++i) nrrd.push_back(static_cast<char>(i));
  const LabelVolume v = ParseNrrd(nrrd, "h.nrrd");
  EXPECT_EQ(v.space, Space::kLPS);
  EXPECT_TRUE(v.spacing.isApprox(Eigen::Vector3d(2, 0.5, 4)));
  EXPECT_TRUE(v.WorldFromIndex({1, 1, 1}).isApprox(Eigen::Vector3d(9.5, 22, 34)));
  EXPECT_EQ(v.at(1, 1, 1), 7);
  EXPECT_EQ(v.at(1, 0, 0), 1);
}

TEST(LabelVolume, HandWrittenMetaImageHeader) {
  std::string mha =
      "ObjectType = Image\nNDims = 3\nDimSize = 2 1 1\nElementSpacing = 1.5 1 1\n"
      "Offset = 1 2 3\nTransformMatrix = 0 1 0 -1 0 0 0 0 1\nElementType = MET_SHORT\n"
      "ElementDataFile = LOCAL\n";
  const std::int16_t data[2] = {3, 4};
  mha.append(reinterpret_cast<const char*>(data), 4);
  const LabelVolume v = ParseMetaImage(mha, "h.mha");
  EXPECT_EQ(v.space, Space::kLPS);
  EXPECT_TRUE(v.WorldFromIndex({1, 0, 0}).isApprox(Eigen::Vector3d(1, 3.5, 3)));
  EXPECT_EQ(v.at(1, 0, 0), 4);
  const auto counts = v.LabelCounts();
  EXPECT_EQ(counts.at(3), 1);
}

TEST(LabelVolume, MalformedFilesGiveClearErrors) {
  TempDir dir;
  const LabelVolume v = Rotated(Space::kRAS);
  WriteLabelVolume(dir / "ok.nii", v);
  const std::string good = base::ReadFileBytes(dir / "ok.nii");
  auto expect_error = [&](const std::string& bytes, const std::string& name,
                          const std::string& phrase) {
    test::WriteBytes(dir / name, bytes);
    try {
      ReadLabelVolume(dir / name);
      ADD_FAILURE() << name << ": no error";
    } catch (const base::Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(name), std::string::npos) << msg;
      EXPECT_NE(msg.find(phrase), std::string::npos) << name << ": " << msg;
    }
  };
  expect_error(good.substr(0, good.size() - 10), "truncated.nii", "truncated");
  expect_error(good.substr(0, 100), "short.nii", "too short");
  expect_error("", "empty.nii", "empty");
  std::string bad_magic = good;
  std::memcpy(bad_magic.data() + 344, "xyz", 3);
  expect_error(bad_magic, "magic.nii", "magic");
  // A float image with fractional values is an intensity image, not labels.
  std::string floats = good.substr(0, 352);
  const std::int16_t f32 = 16, bits = 32;
  std::memcpy(floats.data() + 70, &f32, 2);
  std::memcpy(floats.data() + 72, &bits, 2);
  for (int i = 0; i < 7 * 5 * 4; ++i) {
    const float x = 0.5f * i;
    floats.append(reinterpret_cast<const char*>(&x), 4);
  }
  expect_error(floats, "intensity.nii", "not an integer label");
  expect_error(std::string("\x1f\x8b\x08\x00garbage", 11), "corrupt.nii.gz", "corrupt");
  expect_error("NRRD0004\ntype: uchar\ndimension: 3\nencoding: raw\n\n", "nosizes.nrrd",
               "lacks 'sizes'");
  expect_error("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\nabc",
               "short.nrrd", "truncated");
  expect_error("ObjectType = Image\nNDims = 3\nDimSize = 0 1 1\nElementType = MET_UCHAR\n"
               "ElementDataFile = LOCAL\n",
               "zero.mha", "positive integers");
  expect_error("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1 1 1\nspace directions: (1,0,0) "
               "(2,0,0) (0,0,1)\nencoding: raw\n\nx",
               "parallel.nrrd", "degenerate");
}

}  // namespace
}  // namespace resectar::io
