# libFuzzer targets for the hand-written readers. Configure a separate build with clang:
#   CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DRESECTAR_FUZZ=ON \
#       -DRESECTAR_BUILD_TESTS=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo
# The top-level CMakeLists adds -fsanitize=fuzzer-no-link,address,undefined to every target.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "RESECTAR_FUZZ needs clang (CC=clang CXX=clang++)")
endif()
set(readers stl ply obj nifti nrrd metaimage colmap_bin gmsh annotations)
set(id 1)
foreach(reader ${readers})
  add_executable(fuzz_${reader} fuzz_readers.cc)
  target_compile_definitions(fuzz_${reader} PRIVATE RESECTAR_FUZZ_TARGET=${id})
  target_include_directories(fuzz_${reader} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(fuzz_${reader} PRIVATE resectar_io)
  target_link_options(fuzz_${reader} PRIVATE -fsanitize=fuzzer,address,undefined)
  math(EXPR id "${id} + 1")
endforeach()
