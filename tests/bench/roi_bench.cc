// ROI tracking (issue 19 item 3): one stereo frame of the thin-plate-spline ESM/SCV tracker
// (both eyes on two threads, the point of interest triangulated) on the stereo phantom moving
// along the heartbeat trajectory at 30 fps; 80 px / 4 control points (the default, target ≤ 3 ms)
// and 168 px / 16. Counters: mean ESM iterations at the finest level, per-eye time.
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include <Eigen/Geometry>

#include "core/phantom/stereo_scene.h"
#include "core/track/stereo_roi.h"

namespace resectar::track {
namespace {

struct Sequence {
  phantom::StereoScene reference;
  std::vector<phantom::StereoScene> frames;
};

const Sequence& Frames() {
  static const Sequence seq = [] {
    Sequence s;
    phantom::StereoSceneOptions o;
    o.specular = 0.2;
    s.reference = phantom::RenderStereoScene(o);
    const double w = 2 * M_PI * 72.0 / 60.0;
    for (int k = 1; k <= 25; ++k) {  // one beat
      const double t = k / 30.0;
      const Eigen::Vector3d p(5.2 * std::sin(w * t), 3.9 * (std::sin(w * t + 1.1) - std::sin(1.1)),
                              4.0 * (std::sin(w * t + 2.3) - std::sin(2.3)));
      phantom::StereoSceneOptions ok = o;
      ok.left_from_default = Eigen::Translation3d(p) * Eigen::Isometry3d::Identity();
      s.frames.push_back(phantom::RenderStereoScene(ok));
    }
    return s;
  }();
  return seq;
}

void BM_RoiTrackStereoFrame(benchmark::State& state) {
  const Sequence& seq = Frames();
  StereoRoiOptions o;
  o.eye.size = static_cast<int>(state.range(0));
  o.eye.control_points = static_cast<int>(state.range(1));
  StereoRoiTracker tracker(seq.reference.calibration, seq.reference.left, seq.reference.right, {300, 190}, o);
  size_t k = 0;
  double iters = 0, eye_ms = 0;
  int lost = 0;
  for (auto _ : state) {
    const phantom::StereoScene& f = seq.frames[k % seq.frames.size()];
    if (k > 0 && k % seq.frames.size() == 0) {  // the beat starts again from the reference
      state.PauseTiming();
      tracker = StereoRoiTracker(seq.reference.calibration, seq.reference.left, seq.reference.right, {300, 190}, o);
      state.ResumeTiming();
    }
    const StereoRoiFrame r = tracker.Track(f.left, f.right);
    benchmark::DoNotOptimize(r.poi_mm);
    iters += 0.5 * (r.left.iterations + r.right.iterations);
    eye_ms += 0.5 * (r.left.ms + r.right.ms);
    if (!r.poi_valid) ++lost;
    ++k;
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["iterations"] = iters / n;
  state.counters["eye_ms"] = eye_ms / n;
  state.counters["lost"] = lost;
}
BENCHMARK(BM_RoiTrackStereoFrame)->Args({80, 4})->Args({168, 16})->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace resectar::track
