// The registration energy's residual blocks (core paper §2.3 "The energy function", DESIGN.md
// §4) as ceres::CostFunction objects with analytic Jacobians, for ceres::Problem::Evaluate and
// our Gauss-Newton loop. Unknowns: the FEM node positions x_k [mm] (3 each) and the scale s.
// A point of the deformed organ surface is a fixed linear combination of nodes,
// p(x) = Σ c_k x_k (its face's barycentrics times the vertices' embedding weights).
// Ceres types stay out of this header (the factories return owning pointers).
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Geometry>

namespace ceres {
class CostFunction;
class LossFunction;
}  // namespace ceres

namespace resectar::fem {
class StvkModel;
}

namespace resectar::reg {

struct NodeCombination {
  std::vector<int> nodes;        // FEM node indices, distinct
  std::vector<double> weights;   // c_k, same length
};

// E_point: e = s₀ · nᵀ (p(x) / s − q), n the deformed surface's unit normal at p (held fixed
// within a Gauss-Newton step), q the cloud point [SfM units], s₀ a fixed reference scale [mm
// per SfM unit] (the initialisation's). At s = s₀ this is the paper's nᵀ(p(x) − s q) in mm; it
// is measured in the cloud's own units because the paper's form has a trivial minimiser: as
// s → 0 the scaled cloud s q collapses onto one surface point and every distance vanishes. In
// the cloud's units a smaller s makes the model larger against the cloud, which the model's
// fixed size and its internal energy resist. (On the default phantom s did shrink by 30 %, but
// the measured cause was the tray points left in the lasso, which the normal-compatibility
// test in register.cc removed; the paper's form was not measured again after that fix.) Parameter blocks: the nodes (3 each, in `combination` order),
// then s (1). One residual [mm].
std::unique_ptr<ceres::CostFunction> PointToPlaneCost(const NodeCombination& combination,
                                                      const Eigen::Vector3d& normal, const Eigen::Vector3d& q,
                                                      double reference_scale);

// The last level's point term (DESIGN.md §4: point-to-point, guaranteed descent):
// e = s₀ (p(x) / s − q). Parameter blocks as PointToPlaneCost. Three residuals [mm].
std::unique_ptr<ceres::CostFunction> PointToPointCost(const NodeCombination& combination, const Eigen::Vector3d& q,
                                                      double reference_scale);

// E_contour: e = π(R p(x) + s t) − c, π(v) = (v_x / v_z, v_y / v_z) in normalised image
// coordinates, (R, t) the keyframe's camera_from_world [SfM units], c the contour pixel in
// normalised coordinates (K⁻¹). Parameter blocks: nodes (3 each), then s (1). Two residuals.
std::unique_ptr<ceres::CostFunction> ContourCost(const NodeCombination& combination, const Eigen::Matrix3d& R,
                                                 const Eigen::Vector3d& t, const Eigen::Vector2d& c);

// E_internal of tet `t`: its 6 StVK residuals (|r|² = its strain energy). Parameter blocks: its
// 4 nodes in the model's tets() order. `model` must outlive the cost function.
std::unique_ptr<ceres::CostFunction> StvkTetCost(const fem::StvkModel& model, int t);

// ρ(x) = √(x² + ε) − √ε (pseudo-L1) as a Ceres loss on s = x²: Ceres' ½ ρ_ceres(s) equals it.
std::unique_ptr<ceres::LossFunction> PseudoL1Loss(double epsilon);

}  // namespace resectar::reg
