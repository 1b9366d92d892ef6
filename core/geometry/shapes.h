// Closed, consistently oriented reference surfaces made from scratch: the building blocks of
// the bundled sample case and of synthetic phantoms.
#pragma once

#include <Eigen/Core>

#include "core/geometry/tri_mesh.h"

namespace resectar::geometry {

// Unit-sphere icosphere: 20·4^subdivisions triangles, outward orientation, then scaled by
// `radius` [mm] and moved to `center` [mm].
TriMesh MakeIcosphere(int subdivisions, double radius = 1.0,
                      const Eigen::Vector3d& center = Eigen::Vector3d::Zero());

// A kidney-like bean: an ellipsoid of semi-axes `semi_axes` [mm] (x the long axis), bent
// around z so that the hilum side (−y) is concave, with a shallow hilum notch. Closed and
// outward oriented; deterministic.
TriMesh MakeKidneyBean(const Eigen::Vector3d& semi_axes, int subdivisions = 4);

}  // namespace resectar::geometry
