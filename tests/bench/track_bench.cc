// The live AR loop at 1280×720 on the default phantom (DESIGN.md §5 target: ≥ 60 fps sustained,
// p99 latency ≤ 25 ms, tracking + overlay): the whole `track` loop over the live video (decode
// thread + tracking + compositing) with fps, latency percentiles and the real-time factor as
// counters, and its parts on preloaded frames — ORB detection, Tracker::Track, the overlay.
// The case — phantom, prepare, reconstruct, simulated annotations, register — is made once per
// run (about 3 min, not timed); RESECTAR_BENCH_TRACK_CASE names an existing registered case to
// copy instead.
#include <benchmark/benchmark.h>

#include <filesystem>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/io/case_manifest.h"
#include "core/io/video.h"
#include "core/track/live.h"
#include "tests/bench/bench_case.h"

namespace resectar::track {
namespace {

namespace fs = std::filesystem;

// The registered default phantom and every 10th frame of its live video, decoded.
struct TrackCase {
  bench::BenchCase base{"track", "RESECTAR_BENCH_TRACK_CASE", true};
  const std::filesystem::path& dir = base.dir;
  bool ok = false;
  std::vector<cv::Mat> frames;
  TrackCase() {
    if (!base.ok) return;
    io::VideoReader v = io::VideoReader::OpenFile(dir / io::LoadCase(dir).live_video);
    cv::Mat f;
    for (int i = 0; v.Read(&f); ++i) {
      if (i % 10 == 0) frames.push_back(f.clone());
    }
    ok = !frames.empty();
  }
};

const TrackCase& Case() {
  static const TrackCase c;
  return c;
}

void BM_TrackLiveLoop(benchmark::State& state) {
  const TrackCase& c = Case();
  if (!c.ok) {
    state.SkipWithError("the benchmark case could not be made");
    return;
  }
  TrackCaseOptions o;
  o.composite = state.range(0) != 0;
  // range(1) > 0: frames offered in real time at that rate (dropped when processing is behind).
  o.realtime = state.range(1) > 0;
  o.realtime_fps = static_cast<double>(state.range(1));
  LiveResult r;
  for (auto _ : state) r = RunTrack(c.dir, o);
  for (const char* k : {"fps", "latency_ms_p50", "latency_ms_p99", "realtime_factor", "confident_fraction",
                        "database_seconds", "frames_dropped"}) {
    state.counters[k] = r.metrics[k].get<double>();
  }
  state.counters["detect_ms_median"] = r.metrics["detect_ms"]["median"].get<double>();
  state.counters["match_ms_median"] = r.metrics["match_ms"]["median"].get<double>();
  state.counters["overlay_ms_median"] = r.metrics["overlay_ms"]["median"].get<double>();
  state.counters["decode_ms_median"] = r.metrics["decode_ms"]["median"].get<double>();
}
BENCHMARK(BM_TrackLiveLoop)
    ->Args({1, 0})   // tracking + overlay, as fast as possible
    ->Args({0, 0})   // tracking only
    ->Args({1, 60})  // tracking + overlay with the frames offered at 60 fps
    ->Unit(benchmark::kSecond)
    ->Iterations(1);

struct Loaded {
  LiveCase live;
  std::unique_ptr<Tracker> tracker;
  std::unique_ptr<guide::OverlayRenderer> renderer;
  Loaded() {
    const TrackCase& c = Case();
    live = LoadLiveCase(c.dir);
    tracker = std::make_unique<Tracker>(BuildCaseDatabase(c.dir, live, {}), live.camera);
    renderer = std::make_unique<guide::OverlayRenderer>(live.scene, live.camera);
  }
};

const Loaded& Load() {
  static const Loaded l;
  return l;
}

void BM_OrbDetect1280x720(benchmark::State& state) {
  const TrackCase& c = Case();
  if (!c.ok) return state.SkipWithError("no case");
  cv::Ptr<cv::ORB> orb = cv::ORB::create(1500, 1.2f, 8, 19, 0, 2, cv::ORB::HARRIS_SCORE, 19, 8);
  std::size_t i = 0;
  for (auto _ : state) {
    cv::Mat g;
    cv::cvtColor(c.frames[i++ % c.frames.size()], g, cv::COLOR_BGR2GRAY);
    std::vector<cv::KeyPoint> k;
    cv::Mat d;
    orb->detectAndCompute(g, cv::noArray(), k, d);
    benchmark::DoNotOptimize(d.data);
  }
}
BENCHMARK(BM_OrbDetect1280x720)->Unit(benchmark::kMillisecond);

void BM_TrackerDetect1280x720(benchmark::State& state) {
  const TrackCase& c = Case();
  if (!c.ok) return state.SkipWithError("no case");
  const Tracker& t = *Load().tracker;
  std::size_t i = 0;
  for (auto _ : state) {
    const FrameFeatures f = t.Detect(c.frames[i++ % c.frames.size()]);
    benchmark::DoNotOptimize(f.keypoints.data());
  }
}
BENCHMARK(BM_TrackerDetect1280x720)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_TrackFrame1280x720(benchmark::State& state) {
  const TrackCase& c = Case();
  if (!c.ok) return state.SkipWithError("no case");
  Tracker& t = *const_cast<Loaded&>(Load()).tracker;
  std::size_t i = 0;
  int confident = 0, n = 0;
  for (auto _ : state) {
    const TrackResult r = t.Track(c.frames[i++ % c.frames.size()]);
    confident += r.status == TrackStatus::kTracking;
    ++n;
  }
  state.counters["confident_fraction"] = static_cast<double>(confident) / std::max(1, n);
}
BENCHMARK(BM_TrackFrame1280x720)->Unit(benchmark::kMillisecond);

void BM_OverlayDraw1280x720(benchmark::State& state) {
  const TrackCase& c = Case();
  if (!c.ok) return state.SkipWithError("no case");
  Loaded& l = const_cast<Loaded&>(Load());
  // A pose from a confidently tracked frame, drawn on every frame.
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  for (const cv::Mat& f : c.frames) {
    const TrackResult r = l.tracker->Track(f);
    if (r.status == TrackStatus::kTracking) {
      pose = r.camera_from_reference;
      break;
    }
  }
  guide::OverlayStatus st{true, "tracking"};
  cv::Mat frame;
  for (auto _ : state) {
    c.frames[0].copyTo(frame);
    l.renderer->Draw(&frame, pose, st);
    benchmark::DoNotOptimize(frame.data);
  }
}
BENCHMARK(BM_OverlayDraw1280x720)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace resectar::track
