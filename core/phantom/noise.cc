#include "core/phantom/noise.h"

#include <cmath>

namespace resectar::phantom {

namespace {
inline std::uint32_t Hash(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
  std::uint32_t h = seed * 0x9E3779B9u;
  h ^= static_cast<std::uint32_t>(x) * 0x85EBCA6Bu;
  h = (h << 13) | (h >> 19);
  h ^= static_cast<std::uint32_t>(y) * 0xC2B2AE35u;
  h = (h << 11) | (h >> 21);
  h ^= static_cast<std::uint32_t>(z) * 0x27D4EB2Fu;
  h ^= h >> 15;
  h *= 0x2C1B3C6Du;
  h ^= h >> 12;
  h *= 0x297A2D39u;
  h ^= h >> 15;
  return h;
}
inline double Lattice(std::int32_t x, std::int32_t y, std::int32_t z, std::uint32_t seed) {
  return Hash(x, y, z, seed) / 2147483647.5 - 1.0;
}
inline double Fade(double t) { return t * t * t * (t * (t * 6 - 15) + 10); }
}  // namespace

double ValueNoise(const Eigen::Vector3d& p, std::uint32_t seed) {
  const double fx = std::floor(p.x()), fy = std::floor(p.y()), fz = std::floor(p.z());
  const auto x0 = static_cast<std::int32_t>(fx), y0 = static_cast<std::int32_t>(fy),
             z0 = static_cast<std::int32_t>(fz);
  const double tx = Fade(p.x() - fx), ty = Fade(p.y() - fy), tz = Fade(p.z() - fz);
  double c[2][2][2];
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) c[dz][dy][dx] = Lattice(x0 + dx, y0 + dy, z0 + dz, seed);
  auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
  const double y0v = lerp(lerp(c[0][0][0], c[0][0][1], tx), lerp(c[0][1][0], c[0][1][1], tx), ty);
  const double y1v = lerp(lerp(c[1][0][0], c[1][0][1], tx), lerp(c[1][1][0], c[1][1][1], tx), ty);
  return lerp(y0v, y1v, tz);
}

double FractalNoise(const Eigen::Vector3d& p, std::uint32_t seed, int octaves) {
  double sum = 0, amplitude = 1, norm = 0, frequency = 1;
  for (int o = 0; o < octaves; ++o) {
    sum += amplitude * ValueNoise(p * frequency, seed + 101u * o);
    norm += amplitude;
    amplitude *= 0.5;
    frequency *= 2.0;
  }
  return sum / norm;
}

Cell CellNoise(double x, double y, std::uint32_t seed) {
  const int cx = static_cast<int>(std::floor(x)), cy = static_cast<int>(std::floor(y));
  Cell c;
  c.f1 = c.f2 = 1e9;
  for (int j = -1; j <= 1; ++j)
    for (int i = -1; i <= 1; ++i) {
      const double px = cx + i + 0.5 + 0.45 * Lattice(cx + i, cy + j, 0, seed);
      const double py = cy + j + 0.5 + 0.45 * Lattice(cx + i, cy + j, 1, seed);
      const double d = std::hypot(px - x, py - y);
      if (d < c.f1) {
        c.f2 = c.f1;
        c.f1 = d;
        c.value = Lattice(cx + i, cy + j, 2, seed);
      } else if (d < c.f2) {
        c.f2 = d;
      }
    }
  return c;
}

}  // namespace resectar::phantom
