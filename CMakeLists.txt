# ResectAR — augmented-reality guided laparoscopic tumour resection.
# Layering (DESIGN.md §1): fem <- core/* <- ui <- app. Each module is one target whose
# PUBLIC/PRIVATE links state that layering; tests/layering checks the includes.
cmake_minimum_required(VERSION 3.22)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}" CACHE STRING "")
  set(CMAKE_C_COMPILER_LAUNCHER "${CCACHE_PROGRAM}" CACHE STRING "")
endif()

project(ResectAR VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(RESECTAR_BUILD_TESTS "Build unit tests and benchmarks" ON)
option(RESECTAR_FUZZ "Build libFuzzer targets (needs clang)" OFF)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(RESECTAR_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# --- Dependencies (Debian 12 packages only; scripts/setup.sh installs them) ---
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio calib3d features2d flann)
find_package(nlohmann_json 3 REQUIRED)
find_package(CGAL 5.5 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Ceres 2.1 REQUIRED)  # registration: residual blocks evaluated by ceres::Problem (DESIGN.md §4)
# CHOLMOD (SuiteSparse, which Ceres uses too): the registration's sparse Cholesky.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
add_library(cholmod_lib INTERFACE)
target_include_directories(cholmod_lib INTERFACE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(cholmod_lib INTERFACE ${CHOLMOD_LIBRARY})
# Debian's VTK 9.1 config needs MPI::MPI_C to exist before it is loaded (DESIGN.md §7).
find_package(MPI COMPONENTS C REQUIRED)
# The GUI's modules (GUISupportQt, RenderingOpenGL2, InteractionStyle) are linked by ui/ only; they
# are found here because VTK's imported targets and their dependencies (Qt, X11) are set up once.
find_package(Qt5 5.15 REQUIRED COMPONENTS Widgets Test)
find_package(VTK 9.1 REQUIRED COMPONENTS CommonCore CommonDataModel IOXML IOLegacy IOImage FiltersCore
             GUISupportQt RenderingOpenGL2 InteractionStyle InteractionWidgets RenderingAnnotation
             RenderingFreeType IOGeometry IOPLY)

configure_file(cmake/version.h.in ${CMAKE_BINARY_DIR}/generated/resectar_version.h @ONLY)

add_subdirectory(fem)
add_subdirectory(core)
add_subdirectory(ui)
add_subdirectory(app)

if(RESECTAR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(RESECTAR_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
