// `prepare` end to end on the OpenHELP kidney with its exophytic tumour (target ≤ 5 s, DESIGN.md
// §5), grid and TetGen meshers. Skipped when ../shared/data/openhelp-kidney is absent.
#include <unistd.h>

#include <filesystem>

#include <benchmark/benchmark.h>

#include "core/base/process.h"
#include "core/io/case_manifest.h"
#include "core/prep/prepare.h"

namespace resectar::prep {
namespace {

namespace fs = std::filesystem;

void BM_PrepareOpenHelp(benchmark::State& state) {
  const fs::path data = fs::path(RESECTAR_SHARED_DATA_DIR) / "openhelp-kidney";
  if (!fs::exists(data / "kidney.stl")) {
    state.SkipWithError("../shared/data/openhelp-kidney is absent");
    return;
  }
  const bool tetgen = state.range(0) == 1;
  if (tetgen && base::FindProgram("tetgen").empty()) {
    state.SkipWithError("tetgen is not installed");
    return;
  }
  const fs::path dir = fs::temp_directory_path() / ("resectar-bench-prepare-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "preop");
  fs::copy(data / "kidney.stl", dir / "preop" / "kidney.stl");
  fs::copy(data / "tumor.stl", dir / "preop" / "tumor.stl");
  io::CaseManifest m;
  m.preop_space = "RAS";
  m.organ = "preop/kidney.stl";
  m.tumours.push_back({"T1", "preop/tumor.stl", 5.0});
  m.calibration = "calibration/camera.yml";
  io::SaveCase(dir, m);
  PrepareOptions o;
  o.mesher = tetgen ? resectar::prep::Mesher::kTetgen : resectar::prep::Mesher::kGrid;
  PrepareResult r;
  for (auto _ : state) r = RunPrepare(dir, o);
  state.counters["tets"] = r.metrics["tets"].get<double>();
  state.counters["margins_s"] = r.metrics["time_margins_s"].get<double>();
  fs::remove_all(dir);
}
BENCHMARK(BM_PrepareOpenHelp)->Arg(0)->Arg(1)->Unit(benchmark::kSecond)->Iterations(2);

}  // namespace
}  // namespace resectar::prep
