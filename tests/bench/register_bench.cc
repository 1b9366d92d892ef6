// The initial registration of the default phantom (about 1.5k FEM nodes, 8k of the cropped
// cloud's points, 4 contour keyframes; DESIGN.md §5 target ≤ 3 s on this machine), with the time
// per part (correspondences, assembly, solve) and per level as counters. The case — phantom,
// prepare, reconstruct, simulated annotations — is made once per run (about 2.5 min, not
// timed); RESECTAR_BENCH_REGISTER_CASE names an existing such case to copy instead.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>

#include "core/reg/register_case.h"
#include "tests/bench/bench_case.h"

namespace resectar::reg {
namespace {

namespace fs = std::filesystem;

// state.range(0), side by side in the same run:
//   0 the defaults;
//   1 the older generic path (a ceres::Problem per deformable iteration);
//   2 the schedule before issue 17's speed work: every start of the multi-start runs all its
//     iterations, every contour pixel in the rigid stages, a new factorisation at each level,
//     six levels (the exact-equivalent savings — cropped renders, the rest-frame tree for
//     rigid stages, the per-piece snapping — stay in).
void BM_RegisterDefaultPhantom(benchmark::State& state) {
  static const bench::BenchCase c("register", "RESECTAR_BENCH_REGISTER_CASE", false);
  CaseRegisterOptions options;
  options.solver.direct_assembly = state.range(0) != 1;
  if (state.range(0) == 2) {
    options.solver.start_keep = 0;
    options.solver.rigid_contour_stride = 1;
    options.solver.refactor_each_level = true;
    options.solver.levels = 6;
  }
  state.SetLabel(state.range(0) == 0   ? "defaults"
                 : state.range(0) == 1 ? "generic ceres::Problem path"
                                       : "the schedule before issue 17's speed work");
  CaseRegisterResult r;
  for (auto _ : state) {
    r = RunRegister(c.dir, options);
    if (!r.ok) state.SkipWithError(r.message.c_str());
  }
  for (const char* k : {"seconds_correspondences", "seconds_assembly", "seconds_solve", "seconds_optimisation",
                        "seconds_total", "iterations", "cloud_points"}) {
    if (r.metrics.contains(k)) state.counters[k] = r.metrics[k].get<double>();
  }
  if (r.metrics.contains("seconds_phases")) {
    for (const auto& [k, v] : r.metrics["seconds_phases"].items()) state.counters["phase_" + k] = v.get<double>();
  }
  if (r.metrics.contains("seconds_per_level")) {
    int level = 0;
    for (const auto& s : r.metrics["seconds_per_level"]) state.counters["seconds_level_" + std::to_string(level++)] = s.get<double>();
  }
}
BENCHMARK(BM_RegisterDefaultPhantom)->Arg(0)->Arg(2)->Arg(1)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

}  // namespace
}  // namespace resectar::reg
