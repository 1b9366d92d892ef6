#include "fem/grid_model.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace resectar::fem {

int GridModel::KeptCell(const Eigen::Vector3i& c) const {
  if ((c.array() < 0).any() || (c.array() >= num_cells.array()).any()) return -1;
  return cell_lookup[c.x() + num_cells.x() * (c.y() + num_cells.y() * c.z())];
}

GridModel BuildGridModel(const Eigen::Vector3d& bbox_min, const Eigen::Vector3d& bbox_max,
                         double spacing,
                         const std::function<bool(const Eigen::Vector3d&, const Eigen::Vector3d&)>& keep) {
  if (!(spacing > 0.0) || !std::isfinite(spacing)) {
    throw std::invalid_argument("grid model: spacing must be positive");
  }
  if (!bbox_min.allFinite() || !bbox_max.allFinite() || (bbox_max.array() < bbox_min.array()).any()) {
    throw std::invalid_argument("grid model: empty or non-finite box");
  }
  GridModel g;
  g.spacing = spacing;
  g.origin = bbox_min.array() - 0.5 * spacing;
  const Eigen::Vector3d span = (bbox_max - bbox_min).array() + spacing;
  double total = 1.0;
  for (int a = 0; a < 3; ++a) {
    g.num_cells[a] = std::max(1, static_cast<int>(std::ceil(span[a] / spacing - 1e-9)));
    total *= g.num_cells[a];
  }
  if (total > static_cast<double>(1 << 26)) {
    throw std::invalid_argument("grid model: more than 2^26 cells (spacing too small for the box)");
  }
  const Eigen::Vector3i nc = g.num_cells;
  g.cell_lookup.assign(static_cast<std::size_t>(total), -1);
  std::vector<Eigen::Vector3i> kept;
  for (int z = 0; z < nc.z(); ++z)
    for (int y = 0; y < nc.y(); ++y)
      for (int x = 0; x < nc.x(); ++x) {
        const Eigen::Vector3d lo = g.origin + spacing * Eigen::Vector3d(x, y, z);
        if (keep(lo, lo.array() + spacing)) {
          g.cell_lookup[x + nc.x() * (y + nc.y() * z)] = static_cast<int>(kept.size());
          kept.emplace_back(x, y, z);
        }
      }
  if (kept.empty()) throw std::invalid_argument("grid model: no cell touches the structure");
  // Nodes: corners of kept cells, numbered in order of first use.
  const Eigen::Vector3i nn = nc.array() + 1;
  std::vector<int> node_index(static_cast<std::size_t>(nn.x()) * nn.y() * nn.z(), -1);
  std::vector<Eigen::Vector3d> nodes;
  g.cell_coords.resize(static_cast<Eigen::Index>(kept.size()), 3);
  g.cell_nodes.resize(static_cast<Eigen::Index>(kept.size()), 8);
  for (std::size_t k = 0; k < kept.size(); ++k) {
    g.cell_coords.row(k) = kept[k].transpose();
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3i p = kept[k] + Eigen::Vector3i(c & 1, (c >> 1) & 1, (c >> 2) & 1);
      int& id = node_index[p.x() + nn.x() * (p.y() + nn.y() * p.z())];
      if (id < 0) {
        id = static_cast<int>(nodes.size());
        nodes.push_back(g.origin + spacing * p.cast<double>());
      }
      g.cell_nodes(k, c) = id;
    }
  }
  g.V.resize(static_cast<Eigen::Index>(nodes.size()), 3);
  for (std::size_t i = 0; i < nodes.size(); ++i) g.V.row(i) = nodes[i].transpose();
  // Kuhn split: 6 tets along the diagonal 0 -> 7, one per order of the axes.
  static const int kPaths[6][2] = {{1, 2}, {1, 4}, {2, 1}, {2, 4}, {4, 1}, {4, 2}};
  g.T.resize(6 * static_cast<Eigen::Index>(kept.size()), 4);
  for (std::size_t k = 0; k < kept.size(); ++k) {
    for (int p = 0; p < 6; ++p) {
      const int a = kPaths[p][0], b = a + kPaths[p][1];
      Eigen::Vector4i t(g.cell_nodes(k, 0), g.cell_nodes(k, a), g.cell_nodes(k, b), g.cell_nodes(k, 7));
      Eigen::Matrix3d D;
      for (int m = 0; m < 3; ++m) D.col(m) = (g.V.row(t[m + 1]) - g.V.row(t[0])).transpose();
      if (D.determinant() < 0) std::swap(t[1], t[2]);
      g.T.row(6 * k + p) = t.transpose();
    }
  }
  return g;
}

namespace {
// Trilinear weights of local coordinates u (any value: extrapolation outside [0, 1]).
Eigen::Matrix<double, 8, 1> TrilinearWeights(const Eigen::Vector3d& u) {
  Eigen::Matrix<double, 8, 1> w;
  for (int c = 0; c < 8; ++c) {
    const double wx = (c & 1) ? u.x() : 1.0 - u.x();
    const double wy = (c & 2) ? u.y() : 1.0 - u.y();
    const double wz = (c & 4) ? u.z() : 1.0 - u.z();
    w[c] = wx * wy * wz;
  }
  return w;
}

template <int N>
void SetRows(Eigen::SparseMatrix<double, Eigen::RowMajor>* W, int cols,
             const std::vector<std::array<int, N>>& ids, const std::vector<std::array<double, N>>& w) {
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(ids.size() * N);
  for (std::size_t r = 0; r < ids.size(); ++r) {
    for (int k = 0; k < N; ++k) t.emplace_back(static_cast<int>(r), ids[r][k], w[r][k]);
  }
  W->resize(static_cast<Eigen::Index>(ids.size()), cols);
  W->setFromTriplets(t.begin(), t.end());  // duplicates (shared nodes) are summed
}
}  // namespace

Embedding EmbedTrilinear(const GridModel& g, const Eigen::MatrixX3d& points) {
  if (!points.allFinite()) throw std::invalid_argument("trilinear embedding: non-finite point");
  Embedding e;
  std::vector<std::array<int, 8>> ids(static_cast<std::size_t>(points.rows()));
  std::vector<std::array<double, 8>> weights(ids.size());
  for (Eigen::Index i = 0; i < points.rows(); ++i) {
    const Eigen::Vector3d p = points.row(i).transpose();
    const Eigen::Vector3d q = (p - g.origin) / g.spacing;
    Eigen::Vector3i c(static_cast<int>(std::floor(q.x())), static_cast<int>(std::floor(q.y())),
                      static_cast<int>(std::floor(q.z())));
    int cell = g.KeptCell(c);
    if (cell < 0) {
      // Nearest kept cell (distance from p to the cell's box); kept cells are few.
      double best = std::numeric_limits<double>::infinity();
      for (int k = 0; k < g.num_kept_cells(); ++k) {
        const Eigen::Vector3d lo = g.cell_coords.row(k).cast<double>().transpose();
        const Eigen::Vector3d d = (lo - q).cwiseMax(Eigen::Vector3d::Zero()).cwiseMax(q - lo - Eigen::Vector3d::Ones());
        const double dist = d.squaredNorm();
        if (dist < best) {
          best = dist;
          cell = k;
        }
      }
      c = g.cell_coords.row(cell).transpose();
      e.extrapolated.push_back(static_cast<int>(i));
    }
    const Eigen::Matrix<double, 8, 1> w = TrilinearWeights(q - c.cast<double>());
    for (int k = 0; k < 8; ++k) {
      ids[i][k] = g.cell_nodes(cell, k);
      weights[i][k] = w[k];
    }
  }
  SetRows<8>(&e.W, static_cast<int>(g.V.rows()), ids, weights);
  return e;
}

Embedding EmbedBarycentric(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T,
                           const Eigen::MatrixX3d& points) {
  if (T.rows() == 0) throw std::invalid_argument("barycentric embedding: no tetrahedra");
  if (!points.allFinite()) throw std::invalid_argument("barycentric embedding: non-finite point");
  // Inverse of [b-a, c-a, d-a] per tet, for barycentric coordinates.
  std::vector<Eigen::Matrix3d> inv(static_cast<std::size_t>(T.rows()));
  Eigen::MatrixX3d lo(T.rows(), 3), hi(T.rows(), 3);
  for (Eigen::Index t = 0; t < T.rows(); ++t) {
    Eigen::Matrix3d D;
    for (int m = 0; m < 3; ++m) D.col(m) = (V.row(T(t, m + 1)) - V.row(T(t, 0))).transpose();
    inv[t] = D.inverse();
    lo.row(t) = V.row(T(t, 0));
    hi.row(t) = V.row(T(t, 0));
    for (int m = 1; m < 4; ++m) {
      lo.row(t) = lo.row(t).cwiseMin(V.row(T(t, m)));
      hi.row(t) = hi.row(t).cwiseMax(V.row(T(t, m)));
    }
  }
  // Uniform bins over the mesh's box, ~1 tet per bin, each listing the tets overlapping it.
  const Eigen::Vector3d box_lo = lo.colwise().minCoeff().transpose();
  const Eigen::Vector3d box_hi = hi.colwise().maxCoeff().transpose();
  const Eigen::Vector3d extent = (box_hi - box_lo).cwiseMax(Eigen::Vector3d::Constant(1e-9));
  const double cell = std::cbrt(extent.prod() / static_cast<double>(T.rows())) + 1e-12;
  Eigen::Vector3i nb;
  for (int a = 0; a < 3; ++a) nb[a] = std::clamp(static_cast<int>(std::ceil(extent[a] / cell)), 1, 256);
  auto bin_of = [&](const Eigen::Vector3d& p) {
    Eigen::Vector3i b;
    for (int a = 0; a < 3; ++a) {
      b[a] = std::clamp(static_cast<int>((p[a] - box_lo[a]) / extent[a] * nb[a]), 0, nb[a] - 1);
    }
    return b;
  };
  std::vector<std::vector<int>> bins(static_cast<std::size_t>(nb.x()) * nb.y() * nb.z());
  for (Eigen::Index t = 0; t < T.rows(); ++t) {
    const Eigen::Vector3i b0 = bin_of(lo.row(t).transpose()), b1 = bin_of(hi.row(t).transpose());
    for (int z = b0.z(); z <= b1.z(); ++z)
      for (int y = b0.y(); y <= b1.y(); ++y)
        for (int x = b0.x(); x <= b1.x(); ++x) bins[x + nb.x() * (y + nb.y() * z)].push_back(static_cast<int>(t));
  }
  auto barycentric = [&](Eigen::Index t, const Eigen::Vector3d& p) {
    const Eigen::Vector3d l = inv[t] * (p - V.row(T(t, 0)).transpose());
    return Eigen::Vector4d(1.0 - l.sum(), l.x(), l.y(), l.z());
  };
  Embedding e;
  std::vector<std::array<int, 4>> ids(static_cast<std::size_t>(points.rows()));
  std::vector<std::array<double, 4>> weights(ids.size());
  constexpr double kInside = -1e-9;
  for (Eigen::Index i = 0; i < points.rows(); ++i) {
    const Eigen::Vector3d p = points.row(i).transpose();
    Eigen::Index best = -1;
    double best_min = -std::numeric_limits<double>::infinity();
    if ((p.array() >= box_lo.array()).all() && (p.array() <= box_hi.array()).all()) {
      const Eigen::Vector3i b = bin_of(p);
      for (int t : bins[b.x() + nb.x() * (b.y() + nb.y() * b.z())]) {
        const double m = barycentric(t, p).minCoeff();
        if (m > best_min) {
          best_min = m;
          best = t;
        }
      }
    }
    if (best_min < kInside) {
      // Outside every tet: search rings of bins around the (clamped) point, outwards, and take
      // the tet whose smallest barycentric coordinate is largest among the first rings that
      // hold any tet (one ring more than the first hit, as the nearest may sit just beyond).
      const Eigen::Vector3d clamped = p.cwiseMax(box_lo).cwiseMin(box_hi);
      const Eigen::Vector3i b = bin_of(clamped);
      int found_ring = -1;
      const int max_ring = nb.maxCoeff();
      for (int ring = 0; ring <= max_ring && (found_ring < 0 || ring <= found_ring + 1); ++ring) {
        for (int z = b.z() - ring; z <= b.z() + ring; ++z)
          for (int y = b.y() - ring; y <= b.y() + ring; ++y)
            for (int x = b.x() - ring; x <= b.x() + ring; ++x) {
              if (std::max({std::abs(x - b.x()), std::abs(y - b.y()), std::abs(z - b.z())}) != ring) continue;
              if (x < 0 || y < 0 || z < 0 || x >= nb.x() || y >= nb.y() || z >= nb.z()) continue;
              for (int t : bins[x + nb.x() * (y + nb.y() * z)]) {
                if (found_ring < 0) found_ring = ring;
                const double m = barycentric(t, p).minCoeff();
                if (m > best_min) {
                  best_min = m;
                  best = t;
                }
              }
            }
      }
      if (best_min < kInside) e.extrapolated.push_back(static_cast<int>(i));
    }
    const Eigen::Vector4d w = barycentric(best, p);
    for (int k = 0; k < 4; ++k) {
      ids[i][k] = T(best, k);
      weights[i][k] = w[k];
    }
  }
  SetRows<4>(&e.W, static_cast<int>(V.rows()), ids, weights);
  return e;
}

}  // namespace resectar::fem
