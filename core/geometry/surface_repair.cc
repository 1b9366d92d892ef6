// The only translation unit that includes CGAL (keeps the build fast, DESIGN.md §7).
#include "core/geometry/surface_repair.h"

#include <CGAL/AABB_face_graph_triangle_primitive.h>
#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/border.h>
#include <CGAL/Polygon_mesh_processing/connected_components.h>
#include <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/orientation.h>
#include <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
#include <CGAL/Polygon_mesh_processing/repair_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/self_intersections.h>
#include <CGAL/Polygon_mesh_processing/triangulate_hole.h>
#include <CGAL/Side_of_triangle_mesh.h>
#include <CGAL/Surface_mesh.h>

#include <map>
#include <sstream>

#include "core/base/error.h"

namespace resectar::geometry {

namespace PMP = CGAL::Polygon_mesh_processing;
using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using Mesh = CGAL::Surface_mesh<Point>;
using Primitive = CGAL::AABB_face_graph_triangle_primitive<Mesh>;
using Tree = CGAL::AABB_tree<CGAL::AABB_traits<K, Primitive>>;

namespace {

Mesh ToCgal(const TriMesh& m) {
  Mesh out;
  std::vector<Mesh::Vertex_index> v(static_cast<std::size_t>(m.V.rows()));
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) v[i] = out.add_vertex(Point(m.V(i, 0), m.V(i, 1), m.V(i, 2)));
  for (Eigen::Index f = 0; f < m.F.rows(); ++f) out.add_face(v[m.F(f, 0)], v[m.F(f, 1)], v[m.F(f, 2)]);
  return out;
}

TriMesh FromCgal(Mesh& m) {
  m.collect_garbage();
  TriMesh out;
  out.V.resize(static_cast<Eigen::Index>(m.number_of_vertices()), 3);
  for (auto v : m.vertices()) {
    const Point& p = m.point(v);
    out.V.row(static_cast<Eigen::Index>(v.idx())) << p.x(), p.y(), p.z();
  }
  out.F.resize(static_cast<Eigen::Index>(m.number_of_faces()), 3);
  Eigen::Index f = 0;
  for (auto face : m.faces()) {
    int k = 0;
    for (auto v : CGAL::vertices_around_face(m.halfedge(face), m)) out.F(f, k++) = static_cast<int>(v.idx());
    ++f;
  }
  return out;
}

std::string Where(const Mesh& m, Mesh::Face_index f) {
  double c[3] = {0, 0, 0};
  for (auto v : CGAL::vertices_around_face(m.halfedge(f), m)) {
    c[0] += m.point(v).x() / 3;
    c[1] += m.point(v).y() / 3;
    c[2] += m.point(v).z() / 3;
  }
  std::ostringstream o;
  o.precision(4);
  o << "(" << c[0] << ", " << c[1] << ", " << c[2] << ") mm";
  return o.str();
}

}  // namespace

std::vector<std::string> RepairReport::Actions() const {
  std::vector<std::string> a;
  if (merged_vertices) a.push_back("merged " + std::to_string(merged_vertices) + " duplicate vertices");
  if (removed_triangles) a.push_back("removed " + std::to_string(removed_triangles) + " degenerate or duplicate triangles");
  if (orientation_fixed) a.push_back("made the triangle orientation consistent");
  if (removed_pieces) {
    a.push_back("removed " + std::to_string(removed_pieces) + " small disconnected piece(s) (" +
                std::to_string(removed_piece_triangles) + " triangles)");
  }
  if (duplicated_vertices) {
    a.push_back("split " + std::to_string(duplicated_vertices) + " non-manifold vertex occurrence(s) between sheets");
  }
  if (filled_holes) a.push_back("filled " + std::to_string(filled_holes) + " small hole(s)");
  if (reoriented) a.push_back("reversed the triangles to face outwards");
  return a;
}

TriMesh RepairSurface(const TriMesh& mesh, const std::string& name, const RepairOptions& options,
                      RepairReport* report) {
  RepairReport r;
  if (mesh.F.rows() == 0) throw base::InputError(name + ": the surface has no triangles");
  if (!mesh.V.allFinite()) throw base::InputError(name + ": a vertex has a non-finite coordinate");
  std::vector<Point> points;
  points.reserve(static_cast<std::size_t>(mesh.V.rows()));
  for (Eigen::Index i = 0; i < mesh.V.rows(); ++i) points.emplace_back(mesh.V(i, 0), mesh.V(i, 1), mesh.V(i, 2));
  std::vector<std::vector<std::size_t>> polygons(static_cast<std::size_t>(mesh.F.rows()));
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f) {
    polygons[f] = {static_cast<std::size_t>(mesh.F(f, 0)), static_cast<std::size_t>(mesh.F(f, 1)),
                   static_cast<std::size_t>(mesh.F(f, 2))};
  }
  const std::size_t points_before = points.size(), polygons_before = polygons.size();
  PMP::repair_polygon_soup(points, polygons);
  // repair_polygon_soup also drops unreferenced points; count only merges of shared positions.
  r.removed_triangles = static_cast<int>(polygons_before - polygons.size());
  std::vector<char> used(points_before, 0);
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) used[mesh.F(f, k)] = 1;
  const auto referenced = static_cast<std::size_t>(std::count(used.begin(), used.end(), 1));
  r.merged_vertices = static_cast<int>(referenced > points.size() ? referenced - points.size() : 0);
  if (polygons.empty()) throw base::InputError(name + ": every triangle is degenerate");
  // Orientation consistency. Where the soup is not a manifold (a vertex shared by separate
  // sheets, an edge with a fin of extra triangles), CGAL duplicates the points so that each sheet
  // stands alone; the steps below then drop the small sheets and fill the small holes, and the
  // final checks refuse what is left (two large pieces, an open or self-intersecting surface).
  const std::size_t before_orient = points.size();
  std::vector<std::vector<std::size_t>> original = polygons;
  PMP::orient_polygon_soup(points, polygons);
  r.orientation_fixed = polygons != original;
  r.duplicated_vertices = static_cast<int>(points.size() - before_orient);
  Mesh m;
  PMP::polygon_soup_to_polygon_mesh(points, polygons, m);
  // Pieces: keep those with at least min_piece_fraction of the largest one's faces.
  auto fccmap = m.add_property_map<Mesh::Face_index, std::size_t>("f:cc").first;
  const std::size_t pieces = PMP::connected_components(m, fccmap);
  if (pieces > 1) {
    std::vector<std::size_t> faces(pieces, 0);
    for (auto f : m.faces()) ++faces[fccmap[f]];
    const std::size_t largest = *std::max_element(faces.begin(), faces.end());
    std::vector<std::size_t> keep;
    for (std::size_t c = 0; c < pieces; ++c) {
      if (static_cast<double>(faces[c]) >= options.min_piece_fraction * static_cast<double>(largest)) {
        keep.push_back(c);
      } else {
        ++r.removed_pieces;
        r.removed_piece_triangles += static_cast<int>(faces[c]);
      }
    }
    if (keep.size() > 1) {
      std::string where;
      for (auto f : m.faces()) {
        if (fccmap[f] == keep[1]) {
          where = Where(m, f);
          break;
        }
      }
      throw base::InputError(name + ": " + std::to_string(keep.size()) + " large separate pieces" +
                             (r.duplicated_vertices > 0 ? " (joined only at non-manifold vertices)" : "") +
                             ", the second near " + where +
                             "; one structure per surface file is expected (split it, or give each piece its own entry)");
    }
    PMP::keep_connected_components(m, keep, fccmap);
    m.collect_garbage();
  }
  m.remove_property_map(fccmap);
  // Holes.
  std::vector<Mesh::Halfedge_index> cycles;
  PMP::extract_boundary_cycles(m, std::back_inserter(cycles));
  for (auto h : cycles) {
    int edges = 0;
    for (auto hh : CGAL::halfedges_around_face(h, m)) {
      (void)hh;
      ++edges;
    }
    if (edges > options.max_hole_edges) {
      throw base::InputError(name + ": the surface is open (a hole bounded by " + std::to_string(edges) +
                             " edges, more than the " + std::to_string(options.max_hole_edges) +
                             " that are filled automatically)");
    }
    std::vector<Mesh::Face_index> new_faces;
    PMP::triangulate_hole(m, h, std::back_inserter(new_faces));
    ++r.filled_holes;
  }
  if (!CGAL::is_closed(m)) {
    std::vector<Mesh::Halfedge_index> left;
    PMP::extract_boundary_cycles(m, std::back_inserter(left));
    throw base::InputError(name + ": the surface is not closed after repair" +
                           (left.empty() ? std::string() : " (a boundary near " + Where(m, m.face(m.opposite(left.front()))) + ")"));
  }
  std::vector<std::pair<Mesh::Face_index, Mesh::Face_index>> pairs;
  PMP::self_intersections(m.faces(), m, std::back_inserter(pairs));
  if (!pairs.empty()) {
    throw base::InputError(name + ": the surface intersects itself (" + std::to_string(pairs.size()) +
                           " pairs of triangles, e.g. near " + Where(m, pairs.front().first) +
                           "); fix it in the segmentation tool");
  }
  if (!PMP::is_outward_oriented(m)) {
    PMP::reverse_face_orientations(m);
    r.reoriented = true;
  }
  if (report) *report = r;
  return FromCgal(m);
}

struct SurfaceQuery::Impl {
  Mesh mesh;
  std::unique_ptr<Tree> tree;
  std::unique_ptr<CGAL::Side_of_triangle_mesh<Mesh, K>> side;
  TriMesh input;                // for barycentrics in the input's face numbering
  std::vector<int> input_face;  // CGAL face index -> input face index
};

SurfaceQuery::SurfaceQuery(const TriMesh& closed) : impl_(std::make_unique<Impl>()) {
  // As ToCgal, remembering which input face each CGAL face is (a face CGAL refuses to add,
  // e.g. a non-manifold one, would otherwise shift the numbering).
  impl_->input = closed;
  {
    std::vector<Mesh::Vertex_index> v(static_cast<std::size_t>(closed.V.rows()));
    for (Eigen::Index i = 0; i < closed.V.rows(); ++i) {
      v[i] = impl_->mesh.add_vertex(Point(closed.V(i, 0), closed.V(i, 1), closed.V(i, 2)));
    }
    for (Eigen::Index f = 0; f < closed.F.rows(); ++f) {
      if (impl_->mesh.add_face(v[closed.F(f, 0)], v[closed.F(f, 1)], v[closed.F(f, 2)]) != Mesh::null_face()) {
        impl_->input_face.push_back(static_cast<int>(f));
      }
    }
  }
  impl_->tree = std::make_unique<Tree>(faces(impl_->mesh).first, faces(impl_->mesh).second, impl_->mesh);
  impl_->tree->accelerate_distance_queries();
  impl_->side = std::make_unique<CGAL::Side_of_triangle_mesh<Mesh, K>>(*impl_->tree);
}

SurfaceQuery::~SurfaceQuery() = default;

bool SurfaceQuery::Inside(const Eigen::Vector3d& p) const {
  return (*impl_->side)(Point(p.x(), p.y(), p.z())) != CGAL::ON_UNBOUNDED_SIDE;
}

double SurfaceQuery::Distance(const Eigen::Vector3d& p) const {
  return std::sqrt(impl_->tree->squared_distance(Point(p.x(), p.y(), p.z())));
}

SurfaceQuery::ClosestHit SurfaceQuery::Closest(const Eigen::Vector3d& p) const {
  const auto [q, fd] = impl_->tree->closest_point_and_primitive(Point(p.x(), p.y(), p.z()));
  ClosestHit hit;
  hit.point = Eigen::Vector3d(q.x(), q.y(), q.z());
  hit.face = impl_->input_face[static_cast<std::size_t>(fd.idx())];
  const auto& V = impl_->input.V;
  const auto& F = impl_->input.F;
  const Eigen::Vector3d a = V.row(F(hit.face, 0)).transpose(), b = V.row(F(hit.face, 1)).transpose(),
                        c = V.row(F(hit.face, 2)).transpose();
  // Barycentrics of the (in-plane) closest point.
  const Eigen::Vector3d v0 = b - a, v1 = c - a, v2 = hit.point - a;
  const double d00 = v0.dot(v0), d01 = v0.dot(v1), d11 = v1.dot(v1), d20 = v2.dot(v0), d21 = v2.dot(v1);
  const double den = d00 * d11 - d01 * d01;
  if (den > 0) {
    const double w1 = (d11 * d20 - d01 * d21) / den, w2 = (d00 * d21 - d01 * d20) / den;
    hit.bary = Eigen::Vector3d(1.0 - w1 - w2, w1, w2);
  } else {
    hit.bary = Eigen::Vector3d(1.0, 0.0, 0.0);  // degenerate face: its first vertex
  }
  return hit;
}

double SurfaceQuery::SignedDistance(const Eigen::Vector3d& p) const {
  const double d = Distance(p);
  return Inside(p) ? -d : d;
}

std::vector<double> SurfaceQuery::CrossingsAlongX(double y, double z) const {
  const CGAL::Bbox_3 box = impl_->tree->bbox();
  const double size = std::max({box.xmax() - box.xmin(), box.ymax() - box.ymin(), box.zmax() - box.zmin(), 1e-9});
  y += 1.234567e-7 * size;
  z += 2.345678e-7 * size;
  const K::Line_3 line(Point(0, y, z), K::Vector_3(1, 0, 0));
  std::vector<Tree::Intersection_and_primitive_id<K::Line_3>::Type> hits;
  impl_->tree->all_intersections(line, std::back_inserter(hits));
  std::vector<double> xs;
  xs.reserve(hits.size());
  for (const auto& h : hits) {
    if (const Point* p = boost::get<Point>(&h.first)) xs.push_back(p->x());
  }
  std::sort(xs.begin(), xs.end());
  return xs;
}

bool SurfaceQuery::BoxTouchesSurface(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) const {
  return impl_->tree->do_intersect(CGAL::Bbox_3(lo.x(), lo.y(), lo.z(), hi.x(), hi.y(), hi.z()));
}

}  // namespace resectar::geometry
