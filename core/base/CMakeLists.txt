# core/base: errors, options, progress + cancellation, logging, atomic files, hashing, reports,
# thread pool, external programs. Depends on the standard library, nlohmann-json and threads.
add_library(resectar_base STATIC
  error.h
  file_util.cc file_util.h
  log.cc log.h
  options.cc options.h
  option_set.cc option_set.h
  process.cc process.h
  progress.cc progress.h
  report.cc report.h
  resources.cc resources.h
  sha256.cc sha256.h
  stats.cc stats.h
  staged_dir.cc staged_dir.h
  fp_mode.h
  thread_pool.cc thread_pool.h
)
target_include_directories(resectar_base
  PUBLIC ${PROJECT_SOURCE_DIR}
  PRIVATE ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(resectar_base PUBLIC nlohmann_json::nlohmann_json Threads::Threads)
target_compile_definitions(resectar_base PRIVATE RESECTAR_RESOURCES_DIR="${PROJECT_SOURCE_DIR}/resources")
