// libFuzzer entry point for the hand-written binary and text readers. One source, built once
// per reader with RESECTAR_FUZZ_TARGET naming it. Any base::Error is an expected rejection;
// anything else (a crash, a sanitizer report, another exception type, a hang) is a finding.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "core/base/error.h"
#include "core/io/annotations.h"
#include "core/io/colmap_model.h"
#include "core/io/label_volume.h"
#include "core/io/mesh_io.h"
#include "core/io/ply.h"
#include "core/io/tet_mesh_io.h"

using namespace resectar;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  try {
#if RESECTAR_FUZZ_TARGET == 1
    io::ParseMesh(bytes, "fuzz.stl", "stl");
#elif RESECTAR_FUZZ_TARGET == 2
    io::ParseMesh(bytes, "fuzz.ply", "ply");
#elif RESECTAR_FUZZ_TARGET == 3
    io::ParseMesh(bytes, "fuzz.obj", "obj");
#elif RESECTAR_FUZZ_TARGET == 4
    io::ParseNifti(bytes, "fuzz.nii");
#elif RESECTAR_FUZZ_TARGET == 5
    io::ParseNrrd(bytes, "fuzz.nrrd");
#elif RESECTAR_FUZZ_TARGET == 6
    io::ParseMetaImage(bytes, "fuzz.mha");
#elif RESECTAR_FUZZ_TARGET == 7
    // The three COLMAP binary files, split by the first two bytes of the input.
    io::ColmapModel m;
    const std::size_t a = size > 2 ? data[0] % (size - 1) : 0;
    const std::size_t b = size > 2 ? a + data[1] % (size - a) : 0;
    io::ParseColmapCamerasBinary(bytes.substr(0, a), "cameras.bin", &m);
    io::ParseColmapImagesBinary(bytes.substr(a, b - a), "images.bin", &m);
    io::ParseColmapPointsBinary(bytes.substr(b), "points3D.bin", &m);
    io::ValidateColmapModel(m, "model");
#elif RESECTAR_FUZZ_TARGET == 8
    io::ParseGmsh(bytes, "fuzz.msh");
#elif RESECTAR_FUZZ_TARGET == 9
    // The operator's annotation files (contours, init pairs, crop lasso) as any JSON.
    const nlohmann::json j = nlohmann::json::parse(bytes, nullptr, /*allow_exceptions=*/false);
    if (!j.is_discarded()) {
      io::AnnotationContext c;
      c.width = 1280;
      c.height = 720;
      c.keyframes = {0, 5, 30};
      try { io::ParseContours(j, "contours.json", c); } catch (const base::Error&) {}
      try { io::ParseInit(j, "init.json", c); } catch (const base::Error&) {}
      io::ParseCrop(j, "crop.json", c);
    }
#else
#error "RESECTAR_FUZZ_TARGET must name a reader"
#endif
  } catch (const base::Error&) {
  }
  return 0;
}
