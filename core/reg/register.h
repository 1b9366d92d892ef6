// The initial deformable registration (core paper §2.3 "The energy function" and
// "Optimisation", DESIGN.md §4): the FEM node positions x and the SfM scale s that minimise
//   E(x, s) = E_point + λ_contour · E_contour + λ_internal · E_internal,
// E_point = 1/M Σ ρ(point-to-plane distance of s·q_j to the deformed organ surface),
// E_contour = 1/C Σ ρ(‖π(R_i f(r_k; x) + s t_i) − c_k‖) in normalised image coordinates,
// E_internal the StVK strain energy, ρ pseudo-L1 with ε in each term's unit.
//
// The solve (stiff to flexible): a rigid + scale stage first (the same data terms with the
// model rigid: the rigid baseline, and the deformable stage's start), then `levels` levels with
// λ_internal = 2^(levels−1−l) · λ_final; each level alternates recomputing the correspondences
// (closest points on the deformed surface through CGAL's AABB tree; contour correspondences
// from the CPU renderer's silhouette) and one Gauss-Newton step with backtracking (at most
// `iterations_per_level`); the last level iterates to convergence with point-to-point
// distances. Divergence (energy rising, inverted tetrahedra, s leaving its range, data left
// unexplained) gives a failed result, never a silently wrong model.
//
// Everything happens in the reference frame: the SfM world scaled by s [mm]; keyframe i sees
// it through (R_i, s·t_i).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "core/base/progress.h"
#include "core/io/annotations.h"
#include "core/io/point_cloud.h"
#include "core/reg/support.h"
#include "core/reg/model.h"

namespace resectar::reg {

// resources/registration.json: the term weights per organ type.
struct RegistrationPreset {
  std::string name;
  double lambda_contour = 100.0;      // [mm per normalised image unit]
  double lambda_internal = 1e-3;      // final level [1 / (kPa·mm³)]
  double point_epsilon_mm2 = 1e-3;    // ε of ρ in the point term [mm²]
  double contour_epsilon_px = 0.5;    // √ε of ρ in the contour term, in pixels (ε = (px / f)²)
};
// Throws base::InputError for an unknown preset (naming the known ones), base::FormatError
// for a malformed file.
RegistrationPreset LoadRegistrationPreset(const std::string& name);

// The data terms (the paper's three modes).
enum class Terms { kBoth, kPoints, kContours };
// How s is treated: fixed when the reconstruction is stereo (auto), estimated, or given.
enum class ScaleMode { kAuto, kFree, kFixed };
const char* ToString(Terms t);
const char* ToString(ScaleMode m);

struct IterationRecord;

struct RegisterOptions {
  Terms terms = Terms::kBoth;
  ScaleMode scale = ScaleMode::kAuto;
  double fixed_scale = 0.0;       // mm per SfM unit when scale = fixed (0: the stereo reconstruction's)
  std::string preset;             // organ preset; empty: the model's organ type
  double lambda_contour = 0.0;    // > 0 overrides the preset
  double lambda_internal = 0.0;   // > 0 overrides the preset (final level)
  // Stiff-to-flexible levels, λ_internal halving to its final value. Four (8× down to 1×):
  // against six (32×) on eight phantoms of issue 17's table the tumour error moved by at most
  // 0.04 mm either way, with 10-20 % fewer iterations.
  int levels = 4;
  int iterations_per_level = 10;
  int final_iterations = 20;      // the last level's cap
  int rigid_iterations = 30;
  bool deformable = true;         // false: the rigid + scale baseline only
  bool ceres_lm = false;          // Ceres' Levenberg-Marquardt instead of our Gauss-Newton (comparison)
  // The deformable stage's normal equations assembled directly on a fixed pattern
  // (normal_equations.h); false: the generic path through a ceres::Problem per iteration
  // (slower; kept for the benchmark's side-by-side comparison and with ceres_lm).
  bool direct_assembly = true;
  // Deformable iterations per correspondence search: the matches (face, barycentrics) move with
  // the surface in between, as ICP's inner loop. 1: every iteration.
  int correspondence_interval = 1;
  // Direct path: within a level, the level's first factorisation preconditions conjugate
  // gradients for the later iterations (false: a new factorisation every iteration).
  bool reuse_factor = true;
  // With reuse_factor: a new factorisation at each level's first iteration too (false: only at
  // the deformable stage's first, or when conjugate gradients do not converge).
  bool refactor_each_level = false;
  // The support plane (support.h) as a contact term, when the input has one: the organ's
  // surface within `contact_band_mm` of its lowest point held on the plane (two-sided), none
  // below it; weight λ_support on the mean contact distance [mm] (the cloud term's scale).
  bool support = true;
  double lambda_support = 1.0;
  double contact_band_mm = 0.25;
  double max_support_gap_mm = 12.0;  // the chosen start's lowest organ point farther from the plane: no support
  // With a support in use, s stays at the rigid stage's value through the deformable levels:
  // there the thickness between the seen top and the plane sets it, while a soft FEM can trade
  // a uniform dilation for s (issue 17's note, tumour error median held vs free: 0.63 vs 0.98 mm
  // on the default phantom, lower too on the uterus and kidney s5, about equal on s3 and s6,
  // higher on s2, 1.38 vs 0.35 mm). false: s stays free.
  bool hold_scale_after_rigid = true;
  // > 0: the registration's Poisson ratio for every tet instead of the model's (the
  // near-incompressibility experiment of issue 17, step 3; linear tets lock as ν → 0.5).
  double poisson_override = 0.0;
  // Multi-start (issue 17, step 4): the input's alternative starts (flips about the organ's
  // principal axes, PnP on subsets of the pairs) each get `start_iterations` rigid iterations;
  // the lowest robust score (fixed denominators: unmatched points and contour pixels count at
  // the term's cap) goes on to the full rigid stage and the deformable one.
  bool multi_start = true;
  int start_iterations = 3;
  // Successive halving of the multi-start: after the first iteration only the `start_keep`
  // best-scoring starts run their remaining iterations (0: all of them).
  int start_keep = 3;
  // The start and rigid stages take every k-th pixel of each contour fragment: a fragment is a
  // 1-px path, and seven unknowns do not need each of its thousands of pixels.
  int rigid_contour_stride = 3;
  // The initialisation pairs as a reprojection term (pseudo-L1 in normalised coordinates, as
  // the contours), weight λ_landmark on their mean; 0: off.
  double lambda_landmark = 1.0;
  int max_points = 8000;          // cloud points used (an even subsample; 0 = all)
  // Cloud points of the final residual statistics and the per-vertex residual map (an even
  // subsample; 0 = all): the whole cropped cloud (137k points on the default phantom) took
  // 0.9 s per state for figures a 30k sample gives within 1 % (issue 17's note).
  int finish_points = 30000;
  double max_contour_distance_px = 60.0;  // contour pixels farther from the silhouette are outliers
  double max_normal_angle_deg = 60.0;     // cloud points whose normal differs more from the surface's are outliers
  double tolerance = 2e-3;        // a level ends when an iteration improves the energy by less than this (relative)
  // Failure thresholds.
  double max_median_point_mm = 3.0;     // median distance of cloud points to the result
  double max_median_contour_px = 12.0;  // median contour-fragment distance to the result's silhouette
  double max_inverted_fraction = 0.01;  // inverted tetrahedra
  double max_scale_change = 3.0;        // s may change by at most this factor from its initial value
  int threads = 0;                      // 0: all cores
  // Called after every iteration, on the solver's thread (the GUI's live convergence plot); not
  // an option.
  std::function<void(const IterationRecord&)> on_iteration;
  bool Check() const;
};

// What the optimisation works on.
struct ContourView {
  int frame = -1;
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();  // (R_i, t_i) [SfM units]
  std::vector<io::Polyline2d> fragments;                                // [px, undistorted]
};

struct RegistrationInput {
  io::PointCloud cloud;  // cropped organ points [SfM units] (may be empty in contour-only mode)
  std::vector<ContourView> views;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // undistorted keyframe camera
  int width = 0, height = 0;
  double initial_scale = 0.0;                                            // s₀
  Eigen::Isometry3d reference_from_model = Eigen::Isometry3d::Identity();  // M (from the initialisation)
  bool scale_fixed = false;
  SupportPlane support;  // found = false: no contact term
  // The initialisation pairs: a point of the organ's rest surface and where the operator saw it.
  struct Landmark {
    int face = -1;
    Eigen::Vector3d bary = Eigen::Vector3d::Zero();
    Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();  // its keyframe [SfM units]
    Eigen::Vector2d c_normalised = Eigen::Vector2d::Zero();
  };
  std::vector<Landmark> landmarks;
  // Alternatives to reference_from_model for the multi-start (same initial scale).
  struct Start {
    std::string name;
    Eigen::Isometry3d reference_from_model = Eigen::Isometry3d::Identity();
    double scale_factor = 1.0;  // its s = factor · initial_scale (the model scaled about the camera)
  };
  std::vector<Start> starts;
};

struct IterationRecord {
  std::string stage;      // rigid | deformable | final
  int level = 0, iteration = 0;
  double lambda_internal = 0.0;
  // After the step: E_point [mm], E_contour [normalised], E_internal [kPa·mm³], and
  // total = E_point + λ_contour E_contour + λ_internal E_internal at this level's λ.
  double e_point = 0.0, e_contour = 0.0, e_internal = 0.0, total = 0.0;
  double step = 0.0;      // accepted step length α
  double scale = 0.0;
  int points = 0, contour_pixels = 0;
  double seconds_correspondences = 0.0, seconds_assembly = 0.0, seconds_solve = 0.0;
};

struct ResidualStats {
  double point_median_mm = 0.0, point_p95_mm = 0.0;  // all cropped cloud points, unsigned
  double point_inlier_fraction = 0.0;                 // within 3 mm
  double contour_median_px = 0.0, contour_p95_px = 0.0;
  int points = 0, points_rejected = 0, contour_pixels = 0, contour_pixels_unmatched = 0;
  nlohmann::json ToJson() const;
};

struct RegistrationState {
  Eigen::MatrixX3d nodes;  // FEM nodes in the reference frame [mm]
  double scale = 0.0;      // s
  // The rigid part: the least-squares rigid fit of the rest nodes to `nodes` (the transform
  // itself for a rigid result).
  Eigen::Isometry3d reference_from_model = Eigen::Isometry3d::Identity();
  ResidualStats residuals;
  double e_point = 0.0, e_contour = 0.0, e_internal = 0.0;  // unweighted, as IterationRecord's
  int inverted_tets = 0;
  // With a support: the lowest organ point's height above the plane [mm] (negative: inside it)
  // and how many surface vertices are in contact (within the band).
  double support_gap_mm = 0.0;
  int contact_vertices = 0;
  // The Gauss-Newton curvature of the energy along s with the other unknowns re-optimised
  // (the Schur complement, normal_equations.h), at the final state: d²E/d(Δs/s)² / 2, and the
  // energy rise of a 1 % scale change relative to the energy. 0 when s is fixed or unknown.
  double scale_curvature = 0.0;
  double scale_energy_rise_1pct = 0.0;
};

struct RegisterResult {
  bool ok = false;
  std::string message;
  RegistrationState rigid;       // the rigid + scale baseline
  RegistrationState deformable;  // unset (no nodes) with deformable == false or a failed rigid stage
  bool rigid_ok = false;
  std::vector<IterationRecord> log;
  std::vector<double> seconds_per_level;  // [rigid, level 1..levels]
  double seconds_correspondences = 0.0, seconds_assembly = 0.0, seconds_solve = 0.0, seconds_total = 0.0;
  // Per vertex of the organ: the mean unsigned distance of the cloud points whose closest
  // point lies on its faces [mm], −1 where none does (VTK readers reject NaN).
  Eigen::VectorXd organ_residual_mm;
  // The multi-start: every start's name and score after its short rigid run, and the chosen
  // one ("pnp" when there was no alternative).
  std::vector<std::pair<std::string, double>> start_scores;
  std::string chosen_start = "pnp";
  // With a support: its gap at the chosen start [mm] and whether it was kept (within
  // max_support_gap_mm).
  double support_initial_gap_mm = 0.0;
  bool support_used = false;
};

RegisterResult Register(const RegistrationModel& model, const RegistrationInput& input, const RegistrationPreset& preset,
                        const RegisterOptions& options, const base::Progress& progress = base::Progress());

// Best rigid fit (Kabsch, no scale) of rows of `from` onto rows of `to`.
Eigen::Isometry3d RigidFit(const Eigen::MatrixX3d& from, const Eigen::MatrixX3d& to);

}  // namespace resectar::reg
