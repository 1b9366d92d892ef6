// Writes the bundled sample case: a kidney-like organ surface with one sub-surface tumour and
// a laparoscope calibration (1280×720, ~70° horizontal field of view, mild distortion).
// Deterministic: the same program writes the same bytes, which tests/app/sample_case_test.sh
// checks against the committed copy. The phantom issue replaces this with a full synthetic
// case (videos, ground truth).
//
// usage: resectar_make_sample_case OUT_DIR
#include <cmath>
#include <iostream>

#include "core/base/error.h"
#include "core/geometry/shapes.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/mesh_io.h"

int main(int argc, char** argv) {
  using namespace resectar;
  if (argc != 2) {
    std::cerr << "usage: resectar_make_sample_case OUT_DIR" << std::endl;
    return 2;
  }
  const std::filesystem::path out = argv[1];
  try {
    // About 110 × 60 × 45 mm (DESIGN.md, the phantom kidney's size).
    const geometry::TriMesh organ = geometry::MakeKidneyBean({55.0, 30.0, 22.5}, 4);
    // A 8 mm tumour about 6 mm under the convex (+y) surface, off-centre along the long axis.
    const geometry::TriMesh tumour = geometry::MakeIcosphere(3, 4.0, {18.0, 28.0, 4.0});
    io::WriteMesh(out / "preop" / "organ.stl", organ, io::Space::kRAS);
    io::WriteMesh(out / "preop" / "tumour_01.stl", tumour, io::Space::kRAS);

    io::Calibration calibration;
    calibration.left.width = 1280;
    calibration.left.height = 720;
    const double fx = 0.5 * 1280 / std::tan(0.5 * 70.0 * M_PI / 180.0);
    calibration.left.K << fx, 0, 639.5, 0, fx, 359.5, 0, 0, 1;
    calibration.left.distortion.resize(5);
    calibration.left.distortion << -0.12, 0.05, 0.0, 0.0, 0.0;
    io::WriteCalibration(out / "calibration" / "camera.yml", calibration);

    io::CaseManifest manifest;
    manifest.name = "sample-kidney";
    manifest.organ_type = "kidney";
    manifest.preop_space = "RAS";
    manifest.organ = "preop/organ.stl";
    manifest.tumours.push_back({"T1", "preop/tumour_01.stl", 5.0});
    manifest.calibration = "calibration/camera.yml";
    io::SaveCase(out, manifest);
  } catch (const base::Error& e) {
    std::cerr << "resectar_make_sample_case: " << e.what() << std::endl;
    return 1;
  }
  return 0;
}
