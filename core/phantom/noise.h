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

}  // namespace resectar::phantom
