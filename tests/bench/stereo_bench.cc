// Stereo depth (issue 19 item 1): one pair of the stereo phantom (640×360, the central ellipse
// as the region, like a drawn safety area) and of a 1280×720 view of it, matched at 288 px as
// seed 000 §2.3 does; census alone, census + refinement, SGBM, and the time per part as
// counters (ms). The seed's anchor: 227 µs per reconstructed pixel on a GPU machine.
#include <benchmark/benchmark.h>

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/phantom/stereo_scene.h"
#include "core/recon/stereo_depth.h"

namespace resectar::recon {
namespace {

const phantom::StereoScene& Scene(int width) {
  static const phantom::StereoScene small = phantom::RenderStereoScene({});
  static const phantom::StereoScene large = [] {
    phantom::StereoSceneOptions o;
    o.width = 1280;
    o.height = 720;
    o.fx = 1120;
    return phantom::RenderStereoScene(o);
  }();
  return width > 640 ? large : small;
}

void BM_StereoDepth(benchmark::State& state) {
  const phantom::StereoScene& scene = Scene(static_cast<int>(state.range(0)));
  StereoDepthOptions o;
  o.matcher = state.range(1) == 2 ? StereoMatcher::kSgbm : StereoMatcher::kCensus;
  o.refine = state.range(1) == 1;
  o.height = 288;
  const StereoRectifier rig(scene.calibration, scene.left.size(), o.height);
  cv::Mat mask = cv::Mat::zeros(scene.left.size(), CV_8U);
  cv::ellipse(mask, cv::Point(mask.cols / 2, mask.rows / 2), cv::Size(mask.cols * 3 / 10, mask.rows * 3 / 10), 0, 0, 360,
              cv::Scalar(255), cv::FILLED);
  StereoDepthResult r;
  double rect = 0, match = 0, refine = 0, out = 0;
  for (auto _ : state) {
    r = ComputeStereoDepth(scene.left, scene.right, rig, mask, o);
    rect += r.ms_rectify;
    match += r.ms_match;
    refine += r.ms_refine;
    out += r.ms_output;
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["rectify_ms"] = rect / n;
  state.counters["match_ms"] = match / n;
  state.counters["refine_ms"] = refine / n;
  state.counters["output_ms"] = out / n;
  state.counters["valid"] = r.valid_fraction();
  // Per reconstructed pixel at the matching resolution (the seed's µs/px).
  const double px = r.valid_fraction_before_refinement > 0 ? cv::countNonZero(r.disparity == r.disparity) : 1;
  state.counters["us_per_px"] = 1000.0 * (rect + match + refine) / n / std::max(1.0, px);
  state.SetLabel(o.matcher == StereoMatcher::kSgbm ? "sgbm" : (o.refine ? "census+refine" : "census"));
}
BENCHMARK(BM_StereoDepth)
    ->ArgsProduct({{640, 1280}, {0, 1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace resectar::recon

#include "core/recon/direct_odometry.h"

namespace resectar::recon {
namespace {

// Binocular direct odometry (issue 18 item 4) over a rendered 36-frame sweep at 640×360 (the
// frames rendered once, not timed): time per frame with the keyframes' stereo depth included,
// and the APE against the rendered truth (counters). Arg: 1 with the feature start (the
// default, with the Lucas–Kanade feature tracks), 2 the feature start from ORB alone (no
// tracks, as before issue 18's seed 5/6 fix), 0 the photometric starts alone.
void BM_DirectOdometrySweep(benchmark::State& state) {
  static const std::vector<phantom::StereoScene> frames = [] {
    std::vector<phantom::StereoScene> v;
    const int n = 36;
    auto pose = [n](int i) {
      const double s = static_cast<double>(i) / (n - 1);
      Eigen::Isometry3d d = Eigen::Isometry3d::Identity();
      d.translation() = Eigen::Vector3d(30.0 * s - 15.0, 6.0 * std::sin(M_PI * s), -8.0 * std::sin(M_PI * s));
      d.linear() = (Eigen::AngleAxisd(0.15 * (s - 0.5), Eigen::Vector3d::UnitY()) *
                    Eigen::AngleAxisd(0.08 * std::sin(2 * M_PI * s), Eigen::Vector3d::UnitX()))
                       .toRotationMatrix();
      return Eigen::Isometry3d(d.inverse());
    };
    for (int i = 0; i < n; ++i) {
      phantom::StereoSceneOptions o;
      o.left_from_default = pose(i);
      v.push_back(phantom::RenderStereoScene(o));
    }
    return v;
  }();
  int keyframes = 0;
  DirectOdometryOptions options;
  options.feature_start = state.range(0) != 0;
  options.feature_tracks = state.range(0) == 1;
  for (auto _ : state) {
    DirectOdometry odometry(frames[0].calibration, frames[0].left.size(), options);
    keyframes = 0;
    for (const auto& f : frames) keyframes += odometry.Track(f.left, f.right).keyframe;
    state.counters["feature_starts"] = odometry.feature_starts();
    state.counters["overrides"] = odometry.feature_overrides();
  }
  state.counters["fps"] = benchmark::Counter(static_cast<double>(frames.size()) * state.iterations(), benchmark::Counter::kIsRate);
  state.counters["keyframes"] = keyframes;
}
BENCHMARK(BM_DirectOdometrySweep)->Arg(1)->Arg(2)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

}  // namespace
}  // namespace resectar::recon
