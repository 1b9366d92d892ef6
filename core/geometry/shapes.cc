#include "core/geometry/shapes.h"

#include <cmath>
#include <map>
#include <vector>

namespace resectar::geometry {

TriMesh MakeIcosphere(int subdivisions, double radius, const Eigen::Vector3d& center) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Eigen::Vector3d> v = {{-1, t, 0}, {1, t, 0},   {-1, -t, 0}, {1, -t, 0},
                                    {0, -1, t}, {0, 1, t},   {0, -1, -t}, {0, 1, -t},
                                    {t, 0, -1}, {t, 0, 1},   {-t, 0, -1}, {-t, 0, 1}};
  for (auto& p : v) p.normalize();
  std::vector<Eigen::Vector3i> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                    {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                    {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                    {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (int s = 0; s < subdivisions; ++s) {
    std::map<std::pair<int, int>, int> midpoint;
    auto mid = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      const auto it = midpoint.find(key);
      if (it != midpoint.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      const int id = static_cast<int>(v.size()) - 1;
      midpoint[key] = id;
      return id;
    };
    std::vector<Eigen::Vector3i> next;
    next.reserve(f.size() * 4);
    for (const auto& tri : f) {
      const int a = mid(tri[0], tri[1]), b = mid(tri[1], tri[2]), c = mid(tri[2], tri[0]);
      next.emplace_back(tri[0], a, c);
      next.emplace_back(tri[1], b, a);
      next.emplace_back(tri[2], c, b);
      next.emplace_back(a, b, c);
    }
    f.swap(next);
  }
  TriMesh m;
  m.V.resize(static_cast<Eigen::Index>(v.size()), 3);
  for (std::size_t i = 0; i < v.size(); ++i) m.V.row(i) = (center + radius * v[i]).transpose();
  m.F.resize(static_cast<Eigen::Index>(f.size()), 3);
  for (std::size_t i = 0; i < f.size(); ++i) m.F.row(i) = f[i].transpose();
  return m;
}

TriMesh MakeKidneyBean(const Eigen::Vector3d& semi_axes, int subdivisions) {
  TriMesh m = MakeIcosphere(subdivisions);
  const double a = semi_axes.x();
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::Vector3d u = m.V.row(i);  // on the unit sphere
    Eigen::Vector3d p = u.cwiseProduct(semi_axes);
    // Bend: the long axis follows an arc, pushing the poles towards −y (hilum side concave).
    const double s = p.x() / a;  // -1 .. 1
    p.y() += 0.30 * semi_axes.y() * (1.0 - s * s);
    p.y() += 0.10 * semi_axes.y() * s * s;
    // Hilum notch: a smooth inward dent on the −y side around the middle.
    const double notch = std::exp(-(s * s) / 0.08 - (u.z() * u.z()) / 0.15);
    if (u.y() < 0) p.y() += 0.35 * semi_axes.y() * notch * (-u.y());
    m.V.row(i) = p.transpose();
  }
  return m;
}

}  // namespace resectar::geometry
