# Benchmarks (Google Benchmark). Run: build/tests/bench/resectar_bench --benchmark_format=json
find_package(benchmark REQUIRED)
add_executable(resectar_bench fem_bench.cc fem_truth_bench.cc io_bench.cc prepare_bench.cc recon_bench.cc register_bench.cc render_bench.cc roi_bench.cc safety_bench.cc stereo_bench.cc track_bench.cc bench_case.h)
target_include_directories(resectar_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_bench PRIVATE resectar_eval resectar_track resectar_guide resectar_reg resectar_recon resectar_phantom resectar_prep resectar_fem resectar_io resectar_geometry benchmark::benchmark
  benchmark::benchmark_main)
target_compile_definitions(resectar_bench PRIVATE RESECTAR_SHARED_DATA_DIR="${RESECTAR_SHARED_DATA_DIR}")
