// Deterministic 3D value noise and fractal sums for procedural tissue textures. Hash-based:
// the same seed and point give the same value on every machine (no library noise tables).
#pragma once

#include <cstdint>

#include <Eigen/Core>

namespace resectar::phantom {

// Smooth noise in [-1, 1], feature size ~1 unit.
double ValueNoise(const Eigen::Vector3d& p, std::uint32_t seed);

// Sum of `octaves` noises, each at twice the frequency and half the amplitude; in ≈ [-1, 1].
double FractalNoise(const Eigen::Vector3d& p, std::uint32_t seed, int octaves);

// Cellular (Worley) noise in the plane, cells of size ~1 unit with one jittered feature point
// each: the distances to the nearest and second-nearest points, and a value in [-1, 1] of the
// nearest point's cell. Lobules (F2 − F1 small at their borders) and spots (F1 small).
struct Cell {
  double f1 = 0.0, f2 = 0.0, value = 0.0;
};
Cell CellNoise(double x, double y, std::uint32_t seed);

}  // namespace resectar::phantom
