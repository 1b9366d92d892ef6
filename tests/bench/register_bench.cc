// The initial registration of the default phantom (about 1.5k FEM nodes, 8k of the cropped
// cloud's points, 4 contour keyframes; DESIGN.md §5 target ≤ 3 s on this machine), with the time
// per part (correspondences, assembly, solve) and per level as counters. The case — phantom,
// prepare, reconstruct, simulated annotations — is made once per run (about 2.5 min, not
// timed); RESECTAR_BENCH_REGISTER_CASE names an existing such case to copy instead.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>

#include <unistd.h>

#include "core/io/annotations.h"
#include "core/phantom/annotate_sim.h"
#include "core/phantom/phantom.h"
#include "core/prep/prepare.h"
#include "core/recon/reconstruct.h"
#include "core/reg/register_case.h"

namespace resectar::reg {
namespace {

namespace fs = std::filesystem;

struct CaseDir {
  fs::path dir = fs::temp_directory_path() / ("resectar-bench-register-" + std::to_string(::getpid()));
  CaseDir() {
    fs::remove_all(dir);
    if (const char* given = std::getenv("RESECTAR_BENCH_REGISTER_CASE")) {
      fs::copy(given, dir, fs::copy_options::recursive);
      return;
    }
    phantom::GeneratePhantom(dir, {});
    prep::RunPrepare(dir, {});
    if (!recon::RunReconstruct(dir, {}).ok) return;
    const phantom::SimulatedAnnotations a = phantom::SimulateAnnotations(dir, {});
    io::WriteAnnotation(dir / "annotations" / "contours.json", io::ToJson(a.contours));
    io::WriteAnnotation(dir / "annotations" / "init.json", io::ToJson(a.init));
    io::WriteAnnotation(dir / "annotations" / "crop.json", io::ToJson(a.crop));
  }
  ~CaseDir() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

void BM_RegisterDefaultPhantom(benchmark::State& state) {
  static const CaseDir c;
  CaseRegisterResult r;
  for (auto _ : state) {
    r = RunRegister(c.dir, {});
    if (!r.ok) state.SkipWithError(r.message.c_str());
  }
  for (const char* k : {"seconds_correspondences", "seconds_assembly", "seconds_solve", "seconds_optimisation",
                        "seconds_total", "iterations", "cloud_points"}) {
    if (r.metrics.contains(k)) state.counters[k] = r.metrics[k].get<double>();
  }
  if (r.metrics.contains("seconds_per_level")) {
    int level = 0;
    for (const auto& s : r.metrics["seconds_per_level"]) state.counters["seconds_level_" + std::to_string(level++)] = s.get<double>();
  }
}
BENCHMARK(BM_RegisterDefaultPhantom)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
}  // namespace resectar::reg
