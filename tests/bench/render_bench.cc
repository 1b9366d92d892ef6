// CPU rasterizer: depth + face id + barycentrics of a 20k-triangle organ-sized mesh at
// 1280×720 (target ≥ 200 renders/s on one core), with the silhouette boundary extraction.
#include <benchmark/benchmark.h>

#include "core/geometry/rasterizer.h"
#include "core/geometry/shapes.h"

namespace resectar::geometry {
namespace {

PinholeCamera Laparoscope() {
  PinholeCamera c;
  c.width = 1280;
  c.height = 720;
  c.fx = c.fy = 914.0;  // ~70° horizontal field of view
  c.cx = 639.5;
  c.cy = 359.5;
  return c;
}

void BM_RasterizeKidney(benchmark::State& state) {
  const TriMesh kidney = MakeKidneyBean({55.0, 30.0, 22.5}, 5);  // 20480 triangles
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix();
  pose.translation() = Eigen::Vector3d(0, 0, static_cast<double>(state.range(0)));
  const PinholeCamera cam = Laparoscope();
  RenderBuffers b;
  RasterOptions options;
  options.cull_back_faces = state.range(1) == 1;
  for (auto _ : state) {
    Rasterize(kidney, pose, cam, &b, options);
    benchmark::DoNotOptimize(b.depth.data());
  }
  std::size_t covered = 0;
  for (auto f : b.face) covered += f >= 0;
  state.counters["triangles"] = kidney.num_faces();
  state.counters["covered_fraction"] = static_cast<double>(covered) / b.face.size();
  state.counters["renders_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
// Args: distance [mm], back-face culling (0/1).
BENCHMARK(BM_RasterizeKidney)->Args({100, 0})->Args({100, 1})->Args({150, 1})->Unit(benchmark::kMillisecond);

void BM_ClearBuffers(benchmark::State& state) {  // the fixed cost of a 1280×720 render
  const TriMesh empty;
  RenderBuffers b;
  for (auto _ : state) Rasterize(empty, Eigen::Isometry3d::Identity(), Laparoscope(), &b);
}
BENCHMARK(BM_ClearBuffers)->Unit(benchmark::kMillisecond);

void BM_SilhouetteBoundary(benchmark::State& state) {
  const TriMesh kidney = MakeKidneyBean({55.0, 30.0, 22.5}, 5);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(0, 0, 100);
  RenderBuffers b;
  Rasterize(kidney, pose, Laparoscope(), &b);
  for (auto _ : state) benchmark::DoNotOptimize(SilhouetteBoundary(b));
}
BENCHMARK(BM_SilhouetteBoundary)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace resectar::geometry
