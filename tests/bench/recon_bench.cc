// Reconstruction: keyframes + COLMAP SfM + dense cloud of the default phantom (12 keyframe
// intervals at 1280×720; target ≤ 60 s on this machine), and one depth map from a keyframe pair.
// The phantom is generated once per run (about 90 s, not timed) in a temporary folder.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>

#include <unistd.h>

#include "core/phantom/phantom.h"
#include "core/recon/reconstruct.h"

namespace resectar::recon {
namespace {

namespace fs = std::filesystem;

// Generated on first use, removed at exit.
struct PhantomDir {
  fs::path dir = fs::temp_directory_path() / ("resectar-bench-phantom-" + std::to_string(::getpid()));
  PhantomDir() {
    fs::remove_all(dir);
    phantom::GeneratePhantom(dir, {});
  }
  ~PhantomDir() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

const fs::path& DefaultPhantom() {
  static const PhantomDir phantom;
  return phantom.dir;
}

void BM_ReconstructDefaultPhantom(benchmark::State& state) {
  const fs::path dir = DefaultPhantom();
  ReconstructResult r;
  for (auto _ : state) {
    r = RunReconstruct(dir, {});
    if (!r.ok) state.SkipWithError(r.message.c_str());
  }
  for (const char* k : {"seconds_keyframes", "seconds_colmap_feature_extractor", "seconds_colmap_exhaustive_matcher",
                        "seconds_colmap_mapper", "seconds_dense"}) {
    if (r.metrics.contains(k)) state.counters[k] = r.metrics[k].get<double>();
  }
  if (r.ok) {
    state.counters["keyframes_posed"] = r.metrics["keyframes_posed"].get<int>();
    state.counters["dense_points"] = r.metrics["dense_points"].get<int>();
  }
}
BENCHMARK(BM_ReconstructDefaultPhantom)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
}  // namespace resectar::recon
