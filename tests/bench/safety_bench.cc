// The EnViSoRS safety-volume loop (issue 19 item 2; target ≥ 15 fps at 288 px high on two cores,
// reconstruction in its own thread never delaying a frame): `safety-volume` over a 512×288 stereo
// phantom's 8 s live video (two 3D instruments, the organ out of view, the blackout), the
// simulated area of frame 0. Arg 1: paced at the video's 15 fps as a live scope delivers it;
// arg 0: flat out. Counters: the loop's time per frame (decode of both eyes, area tracking,
// carrying the cloud, distances, both eyes' overlay, the video written; the worker's
// reconstruction excluded), its p95 and max against the 66.7 ms frame interval, the
// reconstruction's time and how many landed.
#include <benchmark/benchmark.h>

#include <filesystem>

#include <unistd.h>

#include "core/eval/safety_truth.h"
#include "core/io/calibration.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/phantom/phantom.h"
#include "core/track/safety_case.h"
#include "tests/core/track/live_stereo_phantom.h"

namespace resectar::track {
namespace {

namespace fs = std::filesystem;

const fs::path& Case() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / ("resectar-bench-safety-" + std::to_string(::getpid()));
    fs::remove_all(d);
    phantom::GeneratePhantom(d, test::LiveStereoPhantom(512, 288));
    return d;
  }();
  return dir;
}

void BM_SafetyVolumeLoop(benchmark::State& state) {
  const fs::path& dir = Case();
  const io::Calibration cal = io::ReadCalibration(dir / "calibration" / "camera.yml");
  const geometry::TriMesh organ = io::ReadMesh(dir / "ground_truth" / "organ.vtp").mesh;
  const auto live = io::ReadPoseCsv(dir / "ground_truth" / "live_camera_from_scene.csv");
  eval::SafetyTruth truth(organ, cal);
  SafetyArea area;
  area.polygon = truth.SimulateArea(live[0].camera_from_scene, 8.0);
  SafetyCaseOptions o;
  o.area = "area.json";
  o.tool_tips = (dir / "ground_truth" / "tool_tips.csv").string();
  o.realtime = state.range(0) != 0;
  LiveResult r;
  for (auto _ : state) r = RunSafetyVolume(dir, area, o);
  const auto& m = r.metrics;
  state.counters["loop_ms"] = m["loop_ms"]["median"].get<double>();
  state.counters["loop_p95_ms"] = m["loop_ms"]["p95"].get<double>();
  state.counters["loop_max_ms"] = m["loop_ms"]["max"].get<double>();
  state.counters["loop_fps"] = m["loop_fps"].get<double>();
  state.counters["recon_ms"] = m["reconstruction_ms"]["median"].get<double>();
  state.counters["reconstructions"] = m["reconstructions"].get<int>();
  state.counters["frames"] = m["frames"].get<int>();
}
BENCHMARK(BM_SafetyVolumeLoop)->Arg(1)->Arg(0)->Iterations(1)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace resectar::track
