#include "core/geometry/tri_mesh.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <sstream>

#include <Eigen/Geometry>

namespace resectar::geometry {
namespace {

struct UnionFind {
  explicit UnionFind(int n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void Unite(int a, int b) { parent[Find(a)] = Find(b); }
  std::vector<int> parent;
};

}  // namespace

Eigen::MatrixX3d VertexNormals(const TriMesh& mesh) {
  Eigen::MatrixX3d normals = Eigen::MatrixX3d::Zero(mesh.V.rows(), 3);
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f) {
    const Eigen::RowVector3d n = (mesh.V.row(mesh.F(f, 1)) - mesh.V.row(mesh.F(f, 0)))
                                     .cross(mesh.V.row(mesh.F(f, 2)) - mesh.V.row(mesh.F(f, 0)));
    for (int k = 0; k < 3; ++k) normals.row(mesh.F(f, k)) += n;
  }
  normals.rowwise().normalize();
  return normals;
}

MeshStats AnalyzeMesh(const TriMesh& mesh) {
  MeshStats s;
  s.num_vertices = mesh.num_vertices();
  s.num_faces = mesh.num_faces();
  if (s.num_vertices > 0) {
    s.bbox_min = mesh.V.colwise().minCoeff().transpose();
    s.bbox_max = mesh.V.colwise().maxCoeff().transpose();
  }
  std::vector<char> used(s.num_vertices, 0);
  // Directed half-edges (a, b, face) sorted by undirected key.
  struct HalfEdge {
    std::uint64_t key;
    bool forward;  // a < b
    int face;
  };
  std::vector<HalfEdge> edges;
  edges.reserve(3 * static_cast<std::size_t>(s.num_faces));
  for (int f = 0; f < s.num_faces; ++f) {
    const Eigen::Vector3i t = mesh.F.row(f);
    for (int k = 0; k < 3; ++k) used[t[k]] = 1;
    const Eigen::Vector3d a = mesh.V.row(t[0]), b = mesh.V.row(t[1]), c = mesh.V.row(t[2]);
    const Eigen::Vector3d n = (b - a).cross(c - a);
    const double area2 = n.norm();
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || area2 == 0.0) ++s.num_degenerate_faces;
    s.area += 0.5 * area2;
    s.signed_volume += a.dot(b.cross(c)) / 6.0;
    for (int k = 0; k < 3; ++k) {
      const int u = t[k], v = t[(k + 1) % 3];
      if (u == v) continue;
      const auto lo = static_cast<std::uint64_t>(std::min(u, v));
      const auto hi = static_cast<std::uint64_t>(std::max(u, v));
      edges.push_back({(lo << 32) | hi, u < v, f});
    }
  }
  s.num_unreferenced_vertices =
      static_cast<int>(std::count(used.begin(), used.end(), 0));
  std::sort(edges.begin(), edges.end(),
            [](const HalfEdge& x, const HalfEdge& y) { return x.key < y.key; });
  UnionFind uf(std::max(1, s.num_faces));
  for (std::size_t i = 0; i < edges.size();) {
    std::size_t j = i;
    while (j < edges.size() && edges[j].key == edges[i].key) ++j;
    const std::size_t count = j - i;
    if (count == 1) {
      ++s.num_boundary_edges;
    } else if (count == 2) {
      if (edges[i].forward == edges[i + 1].forward) ++s.num_misoriented_edges;
    } else {
      ++s.num_nonmanifold_edges;
    }
    for (std::size_t k = i + 1; k < j; ++k) uf.Unite(edges[i].face, edges[k].face);
    i = j;
  }
  std::vector<int> sizes(std::max(1, s.num_faces), 0);
  for (int f = 0; f < s.num_faces; ++f) ++sizes[uf.Find(f)];
  for (int c : sizes) {
    if (c > 0) s.component_faces.push_back(c);
  }
  std::sort(s.component_faces.rbegin(), s.component_faces.rend());
  s.num_components = static_cast<int>(s.component_faces.size());
  s.manifold = s.num_nonmanifold_edges == 0;
  s.closed = s.num_faces > 0 && s.num_boundary_edges == 0 && s.manifold;
  s.oriented = s.manifold && s.num_misoriented_edges == 0;
  return s;
}

std::string UnitsHint(double e, bool whole_organ) {
  std::ostringstream o;
  o.precision(3);
  if (!std::isfinite(e) || e <= 0.0) return "the surface has no extent";
  if (whole_organ && e >= 1.0 && e < 20.0) {
    o << "extent " << e << " mm is too small for a whole organ: the file is probably in "
      << "centimetres (multiply by 10) or decimetres";
  } else if (e < 0.6) {
    o << "extent " << e << " mm is far too small for an organ or tumour: the file is "
      << "probably in metres (multiply by 1000)";
  } else if (e < 1.0) {
    o << "extent " << e << " mm is too small for an organ or tumour: check the units";
  } else if (e > 6000.0) {
    o << "extent " << e << " mm is far too large for an organ: the file is probably in "
      << "micrometres (divide by 1000)";
  } else if (e > 600.0) {
    o << "extent " << e << " mm is too large for an organ: check the units";
  } else {
    return "";
  }
  return o.str();
}

}  // namespace resectar::geometry
