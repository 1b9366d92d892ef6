// Triangle surface meshes in plain Eigen types, and the topological facts users ask about a
// surface before trusting it: closed, manifold, consistently oriented, pieces, volume.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace resectar::geometry {

struct TriMesh {
  Eigen::MatrixX3d V;  // #V×3 vertex positions [mm]
  Eigen::MatrixX3i F;  // #F×3 vertex indices, counter-clockwise seen from outside

  int num_vertices() const { return static_cast<int>(V.rows()); }
  int num_faces() const { return static_cast<int>(F.rows()); }
};

struct MeshStats {
  int num_vertices = 0;
  int num_faces = 0;
  int num_components = 0;          // face-connected pieces (through shared edges)
  int num_boundary_edges = 0;      // edges with one incident face
  int num_nonmanifold_edges = 0;   // edges with three or more incident faces
  int num_misoriented_edges = 0;   // interior edges traversed the same way by both faces
  int num_degenerate_faces = 0;    // zero area or repeated vertices
  int num_unreferenced_vertices = 0;
  bool closed = false;             // no boundary and no non-manifold edges
  bool manifold = false;           // every edge has one or two faces
  bool oriented = false;           // every interior edge is traversed once each way
  Eigen::Vector3d bbox_min = Eigen::Vector3d::Zero();  // [mm]
  Eigen::Vector3d bbox_max = Eigen::Vector3d::Zero();  // [mm]
  double area = 0.0;               // [mm²]
  double signed_volume = 0.0;      // [mm³]; meaningful for closed, oriented surfaces; < 0
                                   // means the faces point inwards
  std::vector<int> component_faces;  // face count of each piece, largest first

  Eigen::Vector3d extent() const { return bbox_max - bbox_min; }
};

// Area-weighted unit vertex normals (#V×3), outward for an outward-oriented surface.
Eigen::MatrixX3d VertexNormals(const TriMesh& mesh);

// Computes the statistics. O(#F log #F).
MeshStats AnalyzeMesh(const TriMesh& mesh);

// A plain-language hint on whether a size in millimetres is plausible, e.g. "extent 0.11 mm is
// far too small for an organ or tumour: the file is probably in metres (multiply by 1000)".
// Returns "" when plausible: 1 .. 600 mm for any structure (a tumour can be a few mm), and
// 20 .. 600 mm when the structure is known to be a whole organ.
std::string UnitsHint(double largest_extent_mm, bool whole_organ = false);

}  // namespace resectar::geometry
