// Foundation benchmarks: surface IO and analysis at organ-model sizes, hashing for reports.
#include <benchmark/benchmark.h>

#include "core/base/sha256.h"
#include "core/geometry/shapes.h"
#include "core/io/mesh_io.h"
#include "core/io/ply.h"

namespace resectar {
namespace {

// subdivisions 5: 20480 triangles; 6: 81920 (a detailed segmentation surface).
void BM_ParseBinaryStl(benchmark::State& state) {
  const auto mesh = geometry::MakeIcosphere(static_cast<int>(state.range(0)), 50.0);
  const std::string bytes = io::SerializeStl(mesh, io::Space::kRAS);
  for (auto _ : state) benchmark::DoNotOptimize(io::ParseMesh(bytes, "b.stl", "stl"));
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(bytes.size()));
  state.counters["triangles"] = mesh.num_faces();
}
BENCHMARK(BM_ParseBinaryStl)->Arg(5)->Arg(6)->Unit(benchmark::kMillisecond);

void BM_ParseBinaryPly(benchmark::State& state) {
  const auto mesh = geometry::MakeIcosphere(static_cast<int>(state.range(0)), 50.0);
  io::PlyData d;
  d.vertices = mesh.V;
  d.faces = mesh.F;
  const std::string bytes = io::SerializePly(d);
  for (auto _ : state) benchmark::DoNotOptimize(io::ParsePly(bytes, "b.ply"));
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(bytes.size()));
}
BENCHMARK(BM_ParseBinaryPly)->Arg(5)->Arg(6)->Unit(benchmark::kMillisecond);

void BM_AnalyzeMesh(benchmark::State& state) {
  const auto mesh = geometry::MakeIcosphere(static_cast<int>(state.range(0)), 50.0);
  for (auto _ : state) benchmark::DoNotOptimize(geometry::AnalyzeMesh(mesh));
  state.counters["triangles"] = mesh.num_faces();
}
BENCHMARK(BM_AnalyzeMesh)->Arg(5)->Arg(6)->Unit(benchmark::kMillisecond);

void BM_Sha256(benchmark::State& state) {
  const std::string bytes(static_cast<std::size_t>(state.range(0)), 'x');
  for (auto _ : state) benchmark::DoNotOptimize(base::Sha256Hex(bytes));
  state.SetBytesProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_Sha256)->Arg(16 << 20)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace resectar
