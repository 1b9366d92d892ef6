#!/usr/bin/env bash
# Installs the Debian 12 packages ResectAR needs (only those missing; `apt-get update` only when
# something is missing), then configures and builds a Release build in build/ with Ninja and
# ccache. Idempotent: a second run only rebuilds what changed.
#
#   scripts/setup.sh            install + configure + build
#   BUILD_DIR=dir scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}

# One line per package, with what it is for. Keep in step with CMakeLists.txt.
PACKAGES=(
  build-essential     # g++, make
  cmake               # build system (3.22+)
  ninja-build         # fast builds
  ccache              # compiler cache
  pkg-config
  libeigen3-dev       # linear algebra (fem/, core/)
  libopencv-dev       # calibration files, video, later features/PnP/stereo
  libvtk9-dev         # VTK XML/legacy IO (.vtp/.vtu/.vtk)
  mpi-default-dev     # Debian's VTK 9.1 CMake config needs MPI::MPI_C (DESIGN.md §7)
  zlib1g-dev          # gzip/zlib label volumes
  nlohmann-json3-dev  # case manifest, reports
  libcgal-dev         # mesh repair, AABB trees (core/geometry/surface_repair.cc only)
  colmap              # Structure-from-Motion (reconstruct; the executable, CPU only)
  libceres-dev        # least squares: the registration's residual blocks (core/reg)
  libsuitesparse-dev  # CHOLMOD: the registration's sparse Cholesky (core/reg)
  tetgen              # conforming tet meshes, run as a program (AGPL-3: never linked)
  calculix-ccx        # the phantoms' independent hyperelastic FEM (issue 11), run as a program; 2.20 (checked below)
  libcli11-dev        # command-line parsing
  libgtest-dev        # unit tests
  libgmock-dev
  libbenchmark-dev    # tests/bench
  python3-getfem      # independent StVK oracle for tests/fem (run with /usr/bin/python3)
  qtbase5-dev         # the desktop workstation (ui/: Qt 5 Widgets, QtTest)
  libvtk9-qt-dev      # VTK's Qt widgets (QVTKOpenGLNativeWidget) for the GUI's 3D views
  xvfb                # display-needing tests run under xvfb-run
  xauth
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${#missing[@]} missing package(s): ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then SUDO=sudo; else
      echo "setup: error: packages are missing and this is not root (and no sudo): ${missing[*]}" >&2
      exit 1
    fi
  fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq || { echo "setup: error: apt-get update failed (no package archive?)" >&2; exit 1; }
  unavailable=()
  for p in "${missing[@]}"; do
    if ! apt-cache show "$p" >/dev/null 2>&1; then unavailable+=("$p"); fi
  done
  if [ ${#unavailable[@]} -gt 0 ]; then
    echo "setup: error: these packages cannot be had from the configured archive: ${unavailable[*]}" >&2
    echo "setup: ResectAR needs Debian 12 (bookworm) with its main archive." >&2
    exit 1
  fi
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" \
    || { echo "setup: error: apt-get install failed for: ${missing[*]}" >&2; exit 1; }
else
  echo "setup: all ${#PACKAGES[@]} packages present"
fi

# The phantoms' FEM truth is reproducible byte for byte with one CalculiX version: Debian 12's.
# (ccx -v exits non-zero: its status is not ours.)
ccx_version=$( { ccx -v 2>/dev/null || true; } | sed -n 's/.*Version \([0-9.]*\).*/\1/p' | head -1)
if [ "$ccx_version" != "2.20" ]; then
  echo "setup: warning: ccx is version '${ccx_version:-none}', not 2.20: simulated phantoms may differ from the committed sample's" >&2
fi

jobs=$(nproc 2>/dev/null || echo 2)
if [ ! -f "$BUILD_DIR/build.ninja" ]; then
  cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release
fi
cmake --build "$BUILD_DIR" -j "$jobs"
echo "setup: built in $BUILD_DIR (resectar: $BUILD_DIR/app/resectar)"
