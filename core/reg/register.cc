#include "core/reg/register.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include "core/base/stats.h"
#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/fp_mode.h"
#include "core/base/options.h"
#include "core/base/resources.h"
#include "core/base/thread_pool.h"
#include "core/geometry/surface_repair.h"
#include "core/reg/correspondences.h"
#include "core/reg/gauss_newton.h"
#include "core/reg/normal_equations.h"
#include "core/reg/terms.h"

namespace resectar::reg {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

RegistrationPreset LoadRegistrationPreset(const std::string& name) {
  const auto path = base::FindResource("registration.json");
  const json j = json::parse(base::ReadFileBytes(path), nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("presets") || !j["presets"].is_object()) {
    throw base::FormatError(path.string(), "is not a registration preset file (an object with \"presets\")");
  }
  const json& presets = j["presets"];
  if (!presets.contains(name)) {
    std::string known;
    for (const auto& [k, v] : presets.items()) known += (known.empty() ? "" : ", ") + k;
    throw base::InputError("unknown registration preset '" + name + "' (" + path.string() + " has " + known + ")");
  }
  const json& p = presets[name];
  RegistrationPreset r;
  r.name = name;
  auto number = [&](const char* key, double* out) {
    if (!p.contains(key)) return;
    if (!p[key].is_number() || !(p[key].get<double>() > 0)) {
      throw base::FormatError(path.string(), std::string("must be a positive number"), "presets." + name + "." + key);
    }
    *out = p[key].get<double>();
  };
  number("lambda_contour", &r.lambda_contour);
  number("lambda_internal", &r.lambda_internal);
  number("point_epsilon_mm2", &r.point_epsilon_mm2);
  number("contour_epsilon_px", &r.contour_epsilon_px);
  return r;
}

const char* ToString(Terms t) {
  switch (t) {
    case Terms::kPoints: return "points";
    case Terms::kContours: return "contours";
    default: return "both";
  }
}

const char* ToString(ScaleMode m) {
  switch (m) {
    case ScaleMode::kFree: return "free";
    case ScaleMode::kFixed: return "fixed";
    default: return "auto";
  }
}

bool RegisterOptions::Check() const {
  RESECTAR_CHECK_OPTION(fixed_scale >= 0 && lambda_contour >= 0 && lambda_internal >= 0);
  RESECTAR_CHECK_OPTION(levels >= 1 && levels <= 12);
  RESECTAR_CHECK_OPTION(iterations_per_level >= 1 && final_iterations >= 1 && rigid_iterations >= 1);
  RESECTAR_CHECK_OPTION(max_points >= 0 && finish_points >= 0 && max_contour_distance_px > 0 && tolerance >= 0);
  RESECTAR_CHECK_OPTION(correspondence_interval >= 1 && start_iterations >= 1 && lambda_landmark >= 0);
  RESECTAR_CHECK_OPTION(start_keep >= 0 && rigid_contour_stride >= 1);
  RESECTAR_CHECK_OPTION(lambda_support >= 0 && contact_band_mm >= 0 && poisson_override >= 0 && poisson_override < 0.5);
  RESECTAR_CHECK_OPTION(max_normal_angle_deg > 0 && max_normal_angle_deg <= 180);
  RESECTAR_CHECK_OPTION(max_median_point_mm > 0 && max_median_contour_px > 0);
  RESECTAR_CHECK_OPTION(max_inverted_fraction >= 0 && max_scale_change > 1);
  return true;
}

json ResidualStats::ToJson() const {
  return {{"point_median_mm", point_median_mm},       {"point_p95_mm", point_p95_mm},
          {"point_inlier_fraction", point_inlier_fraction}, {"points", points}, {"points_rejected", points_rejected},
          {"contour_median_px", contour_median_px},   {"contour_p95_px", contour_p95_px},
          {"contour_pixels", contour_pixels},         {"contour_pixels_unmatched", contour_pixels_unmatched}};
}

Eigen::Isometry3d RigidFit(const Eigen::MatrixX3d& from, const Eigen::MatrixX3d& to) {
  const Eigen::RowVector3d a = from.colwise().mean(), b = to.colwise().mean();
  const Eigen::Matrix3d H = (from.rowwise() - a).transpose() * (to.rowwise() - b);
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = svd.matrixV() * D * svd.matrixU().transpose();
  T.translation() = b.transpose() - T.linear() * a.transpose();
  return T;
}

namespace {

double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

using base::Quantile;

geometry::TriMesh DeformedMesh(const EmbeddedSurface& s, const Eigen::MatrixX3d& X) {
  geometry::TriMesh m = s.rest;
  m.V = s.W * X;
  return m;
}

Eigen::Vector3d FaceNormal(const geometry::TriMesh& m, int f) {
  const Eigen::Vector3d a = m.V.row(m.F(f, 0)), b = m.V.row(m.F(f, 1)), c = m.V.row(m.F(f, 2));
  const Eigen::Vector3d n = (b - a).cross(c - a);
  const double len = n.norm();
  return len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::UnitZ();
}

Eigen::Vector3d Evaluate(const NodeCombination& c, const Eigen::MatrixX3d& X) {
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < c.nodes.size(); ++k) p += c.weights[k] * X.row(c.nodes[k]).transpose();
  return p;
}

struct PointMatch {
  int point = -1;  // cloud index
  int face = -1;
  Eigen::Vector3d bary, normal, surface;
  double distance = 0.0;  // |surface − s q| [mm]
};

struct ContourPoint {
  int view = -1;
  Eigen::Vector2d c_normalised;
  int face = -1;
  Eigen::Vector3d bary;
  double distance_px = 0.0;
};

struct Correspondences {
  std::vector<PointMatch> points;
  std::vector<ContourPoint> contours;
  int contour_pixels = 0;  // fragment pixels asked
  int points_rejected = 0;  // normal-incompatible
  double seconds = 0.0;
};

// Closest points on the deformed organ for the cloud points `ids` (scaled by s), and the
// contour correspondences in every view.
// Points whose normal (the dense cloud's, towards the camera that saw them) differs from the
// closest surface point's outward normal by more than max_normal_angle_deg are rejected (the
// normal-compatibility test of ICP): the tray or neighbouring tissue left inside a rough lasso
// has its closest points on the organ's sides, facing another way.
//
// `rigid`, when given, is the rest surface's query and the rigid motion with X = T · rest nodes
// (the start and rigid stages): the cloud points are then queried in the rest frame, and the
// closest-point tree is not rebuilt for every iteration (it was half of a rigid iteration's
// correspondence time).
struct RigidQuery {
  const geometry::SurfaceQuery* rest = nullptr;
  const geometry::TriMesh* rest_mesh = nullptr;
  Eigen::Isometry3d reference_from_rest = Eigen::Isometry3d::Identity();
};
Correspondences Match(const RegistrationModel& model, const Eigen::MatrixX3d& X, double s, const RegistrationInput& in,
                      const std::vector<int>& ids, bool contours, double max_px, double max_normal_angle_deg,
                      double orientation, base::ThreadPool& pool, const RigidQuery* rigid = nullptr, int contour_stride = 1) {
  const auto t0 = Clock::now();
  Correspondences c;
  const geometry::TriMesh organ = DeformedMesh(model.organ, X);
  if (!ids.empty()) {
    std::unique_ptr<geometry::SurfaceQuery> deformed;
    if (rigid == nullptr) deformed = std::make_unique<geometry::SurfaceQuery>(organ);
    const geometry::SurfaceQuery& query = rigid ? *rigid->rest : *deformed;
    const geometry::TriMesh& query_mesh = rigid ? *rigid->rest_mesh : organ;
    const Eigen::Isometry3d to_query = rigid ? rigid->reference_from_rest.inverse() : Eigen::Isometry3d::Identity();
    const Eigen::Matrix3d normal_back = rigid ? Eigen::Matrix3d(rigid->reference_from_rest.linear()) : Eigen::Matrix3d(Eigen::Matrix3d::Identity());
    std::vector<PointMatch> all(ids.size());
    const bool normals = in.cloud.has_normals();
    const double min_cos = std::cos(max_normal_angle_deg * M_PI / 180.0);
    pool.ParallelFor(0, static_cast<std::ptrdiff_t>(ids.size()), [&](std::ptrdiff_t i) {
      const Eigen::Vector3d q = s * Eigen::Vector3d(in.cloud.points.row(ids[i]).transpose());
      const auto hit = query.Closest(to_query * q);
      PointMatch& m = all[i];
      m.point = ids[i];
      m.face = hit.face;
      m.bary = hit.bary;
      m.surface = rigid ? Eigen::Vector3d(rigid->reference_from_rest * hit.point) : hit.point;
      m.normal = orientation * (normal_back * FaceNormal(query_mesh, hit.face));
      m.distance = (m.surface - q).norm();
      if (normals && m.normal.dot(Eigen::Vector3d(in.cloud.normals.row(ids[i]).transpose())) < min_cos) m.face = -1;
    });
    c.points.reserve(all.size());
    for (const PointMatch& m : all) {
      if (m.face >= 0) c.points.push_back(m);
    }
    c.points_rejected = static_cast<int>(all.size() - c.points.size());
  }
  if (contours) {
    const geometry::PinholeCamera cam = geometry::PinholeCamera::FromK(in.K, in.width, in.height);
    std::vector<std::vector<ContourMatch>> per_view(in.views.size());
    // Every contour_stride-th pixel of each fragment (its first one included).
    std::vector<std::vector<io::Polyline2d>> strided(contour_stride > 1 ? in.views.size() : 0);
    for (std::size_t v = 0; v < strided.size(); ++v) {
      for (const auto& f : in.views[v].fragments) {
        io::Polyline2d g;
        for (std::size_t k = 0; k < f.size(); k += contour_stride) g.push_back(f[k]);
        strided[v].push_back(std::move(g));
      }
    }
    auto fragments = [&](std::size_t v) -> const std::vector<io::Polyline2d>& {
      return strided.empty() ? in.views[v].fragments : strided[v];
    };
    pool.ParallelFor(0, static_cast<std::ptrdiff_t>(in.views.size()), [&](std::ptrdiff_t v) {
      Eigen::Isometry3d pose = in.views[v].camera_from_world;
      pose.translation() *= s;
      per_view[v] = MatchContours(organ, pose, cam, fragments(v), max_px);
    });
    for (std::size_t v = 0; v < in.views.size(); ++v) {
      for (const auto& f : fragments(v)) c.contour_pixels += static_cast<int>(f.size());
      for (const ContourMatch& m : per_view[v]) {
        if (m.face < 0) continue;
        ContourPoint p;
        p.view = static_cast<int>(v);
        p.c_normalised = Eigen::Vector2d((m.contour.x() - in.K(0, 2)) / in.K(0, 0), (m.contour.y() - in.K(1, 2)) / in.K(1, 1));
        p.face = m.face;
        p.bary = m.bary;
        p.distance_px = m.distance_px;
        c.contours.push_back(p);
      }
    }
  }
  c.seconds = Since(t0);
  return c;
}

int InvertedTets(const RegistrationModel& model, const Eigen::MatrixX3d& X) {
  int n = 0;
  for (Eigen::Index t = 0; t < model.tets.rows(); ++t) {
    auto vol = [&](const Eigen::MatrixX3d& P) {
      const Eigen::Vector3d a = P.row(model.tets(t, 0)), b = P.row(model.tets(t, 1)), c = P.row(model.tets(t, 2)),
                            d = P.row(model.tets(t, 3));
      return (b - a).dot((c - a).cross(d - a));
    };
    if (vol(X) * vol(model.rest_nodes) <= 0) ++n;
  }
  return n;
}

// ---- The rigid + scale stage: autodiff residuals in a local parameterisation (ω, t, s) about
// the current state, p = R(ω)(p₀ − c) + c + t.
// The point residual in the cloud's units as PointToPlaneCost: s₀ nᵀ(p / s − q).
struct RigidPointToPlane {
  Eigen::Vector3d p0, centre, n, q;
  double s0;
  template <typename T>
  bool operator()(const T* w, const T* t, const T* s, T* r) const {
    if (!(s[0] > T(0))) return false;
    const T d[3] = {T(p0.x() - centre.x()), T(p0.y() - centre.y()), T(p0.z() - centre.z())};
    T rp[3];
    ceres::AngleAxisRotatePoint(w, d, rp);
    r[0] = T(0);
    for (int k = 0; k < 3; ++k) r[0] += T(n[k]) * ((rp[k] + T(centre[k]) + t[k]) / s[0] - T(q[k]));
    r[0] *= T(s0);
    return true;
  }
};

struct RigidContour {
  Eigen::Vector3d p0, centre;
  Eigen::Matrix3d R;
  Eigen::Vector3d ti;
  Eigen::Vector2d c;
  template <typename T>
  bool operator()(const T* w, const T* t, const T* s, T* r) const {
    const T d[3] = {T(p0.x() - centre.x()), T(p0.y() - centre.y()), T(p0.z() - centre.z())};
    T rp[3];
    ceres::AngleAxisRotatePoint(w, d, rp);
    T p[3], v[3];
    for (int k = 0; k < 3; ++k) p[k] = rp[k] + T(centre[k]) + t[k];
    for (int a = 0; a < 3; ++a) v[a] = T(R(a, 0)) * p[0] + T(R(a, 1)) * p[1] + T(R(a, 2)) * p[2] + s[0] * T(ti[a]);
    if (v[2] <= T(1e-9)) return false;
    r[0] = v[0] / v[2] - T(c.x());
    r[1] = v[1] / v[2] - T(c.y());
    return true;
  }
};

// The weights of one iteration's data terms: w_point Σρ + w_contour Σρ.
struct Weights {
  double point = 0.0, contour = 0.0;
};

// A term's robust loss, handed to the problem (which then owns it) on first use, and freed
// here if no residual used it.
class TermLoss {
 public:
  TermLoss(double epsilon, double weight)
      : owned_(new ceres::ScaledLoss(PseudoL1Loss(epsilon).release(), weight, ceres::TAKE_OWNERSHIP)) {}
  ceres::LossFunction* Use() {
    if (owned_) raw_ = owned_.release();
    return raw_;
  }

 private:
  std::unique_ptr<ceres::LossFunction> owned_;
  ceres::LossFunction* raw_ = nullptr;
};

struct Assembled {
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> point_ids, contour_ids, internal_ids, contact_ids;
};

ceres::Problem::Options ProblemOptions() {
  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  po.enable_fast_removal = false;
  return po;
}

double TermCost(ceres::Problem& problem, const std::vector<ceres::ResidualBlockId>& ids) {
  if (ids.empty()) return 0.0;
  ceres::Problem::EvaluateOptions o;
  o.residual_blocks = ids;
  o.apply_loss_function = true;
  double c = 0.0;
  problem.Evaluate(o, &c, nullptr, nullptr, nullptr);
  return c;
}

class Solver {
 public:
  Solver(const RegistrationModel& model, const RegistrationInput& in, const RegistrationPreset& preset,
         const RegisterOptions& options, RegisterResult* result)
      : model_(model), in_(in), preset_(preset), o_(options), result_(result), pool_(options.threads) {
    use_points_ = options.terms != Terms::kContours && in.cloud.size() > 0;
    use_contours_ = options.terms != Terms::kPoints && !in.views.empty();
    // An even subsample of the cloud (a fixed stride keeps it deterministic).
    const int n = in.cloud.size();
    const int m = options.max_points > 0 ? std::min(options.max_points, n) : n;
    for (int k = 0; k < m; ++k) sample_.push_back(static_cast<int>(static_cast<long long>(k) * n / m));
    // Seven unknowns need fewer points: the rigid stage uses a quarter of them.
    const int mr = std::min(m, std::max(500, m / 4));
    for (int k = 0; k < mr; ++k) rigid_sample_.push_back(static_cast<int>(static_cast<long long>(k) * n / mr));
    // The final residual statistics and the residual map: an even subsample of at most
    // options.finish_points (0: every point).
    const int mf = options.finish_points > 0 ? std::min(options.finish_points, n) : n;
    for (int k = 0; k < mf; ++k) all_.push_back(static_cast<int>(static_cast<long long>(k) * n / mf));
    // Outward face normals: the model's surfaces are oriented outward by prepare; a mesh with
    // negative volume is inward and its normals are flipped.
    double volume = 0.0;
    const geometry::TriMesh& m0 = model.organ.rest;
    for (Eigen::Index f = 0; f < m0.F.rows(); ++f) {
      volume += Eigen::Vector3d(m0.V.row(m0.F(f, 0))).dot(Eigen::Vector3d(m0.V.row(m0.F(f, 1))).cross(Eigen::Vector3d(m0.V.row(m0.F(f, 2)))));
    }
    orientation_ = volume < 0 ? -1.0 : 1.0;
    lambda_contour_ = options.lambda_contour > 0 ? options.lambda_contour : preset.lambda_contour;
    lambda_internal_ = options.lambda_internal > 0 ? options.lambda_internal : preset.lambda_internal;
    if (options.lambda_landmark > 0) {
      for (const auto& l : in.landmarks) {
        if (l.face < 0 || l.face >= model.organ.rest.F.rows()) continue;
        landmarks_.push_back({model.organ.Combination(l.face, l.bary), l.camera_from_world.linear(),
                              l.camera_from_world.translation(), l.c_normalised});
      }
    }
    use_support_ = options.support && in.support.found && options.lambda_support > 0;
    use_support_requested_ = use_support_;
    if (use_support_) {
      // Each surface vertex as its combination of nodes (a row of the embedding).
      const auto& W = model.organ.W;
      vertex_combination_.resize(W.rows());
      for (Eigen::Index v = 0; v < W.rows(); ++v) {
        for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(W, v); it; ++it) {
          if (it.value() == 0.0) continue;
          vertex_combination_[v].nodes.push_back(static_cast<int>(it.col()));
          vertex_combination_[v].weights.push_back(it.value());
        }
      }
    }
  }

  bool use_support() const { return use_support_; }
  // The support stays only when the organ at (X, s) rests near it; returns the gap [mm].
  double ValidateSupport(const Eigen::MatrixX3d& X, double s) {
    if (!use_support_requested_) return 0.0;
    use_support_ = true;
    const double gap = ContactSet(X, s).gap_mm;
    use_support_ = std::abs(gap) <= o_.max_support_gap_mm;
    return gap;
  }
  void set_rigid_stage_name(const std::string& name) { rigid_stage_ = name; }
  void DisableSupport() { use_support_ = false; }
  double LandmarkWeight() const { return landmarks_.empty() ? 0.0 : o_.lambda_landmark / landmarks_.size(); }

  // A start's robust score at (X, s), comparable between starts: every sampled cloud point and
  // every contour pixel counts, the unmatched (or rejected) at the term's cap (3 mm, the contour
  // distance limit), plus the contact and landmark terms as in the energy.
  double Score(const Eigen::MatrixX3d& X, double s) {
    const Correspondences c = Correspond(X, s, Points::kRigid);
    auto rho = [](double v, double eps) { return std::sqrt(v * v + eps) - std::sqrt(eps); };
    double score = 0.0;
    if (use_points_ && !rigid_sample_.empty()) {
      const double cap = rho(3.0, preset_.point_epsilon_mm2);
      double e = cap * (static_cast<double>(rigid_sample_.size()) - static_cast<double>(c.points.size()));
      for (const PointMatch& m : c.points) e += std::min(cap, rho(m.distance, preset_.point_epsilon_mm2));
      score += e / rigid_sample_.size();
    }
    if (use_contours_ && c.contour_pixels > 0) {
      const double f = in_.K(0, 0), cap = rho(o_.max_contour_distance_px / f, ContourEpsilon());
      double e = cap * (c.contour_pixels - static_cast<double>(c.contours.size()));
      for (const ContourPoint& p : c.contours) e += rho(p.distance_px / f, ContourEpsilon());
      score += lambda_contour_ * e / c.contour_pixels;
    }
    const Contact contact = ContactSet(X, s);
    const double wc = ContactWeight(contact);
    for (int v : contact.vertices) {
      const Eigen::Vector3d p = reg::Evaluate(vertex_combination_[v], X);
      score += wc * rho(in_.initial_scale * in_.support.normal.dot(p / s - PlanePoint()), preset_.point_epsilon_mm2);
    }
    const double wl = LandmarkWeight();
    for (const auto& l : landmarks_) {
      const Eigen::Vector3d q = l.R * reg::Evaluate(l.comb, X) + s * l.t;
      score += wl * (q.z() > 1e-9 ? rho((q.head<2>() / q.z() - l.c).norm(), ContourEpsilon()) : 1.0);
    }
    return score;
  }

  // The contact set: the organ's surface vertices within the band of the lowest one (heights
  // above the plane in mm at scale s: n·y − s·offset), and the lowest height.
  struct Contact {
    std::vector<int> vertices;
    double gap_mm = 0.0;
  };
  // Once frozen (FreezeContact, after the rigid stage) the set is the rigid stage's, plus any
  // vertex below the plane: a deformable organ could otherwise flatten its bottom onto the
  // plane, each vertex pulled into the band joining it, and the thickness would no longer hold
  // the scale.
  Contact ContactSet(const Eigen::MatrixX3d& X, double s) const {
    Contact c;
    if (!use_support_) return c;
    const Eigen::VectorXd h = model_.organ.Deformed(X) * in_.support.normal - Eigen::VectorXd::Constant(model_.organ.W.rows(), s * in_.support.offset);
    c.gap_mm = h.minCoeff();
    if (frozen_contact_.empty()) {
      for (Eigen::Index v = 0; v < h.size(); ++v)
        if (h[v] <= c.gap_mm + o_.contact_band_mm) c.vertices.push_back(static_cast<int>(v));
    } else {
      std::vector<char> in(h.size(), 0);
      for (int v : frozen_contact_) in[v] = 1;
      for (Eigen::Index v = 0; v < h.size(); ++v)
        if (in[v] || h[v] < 0) c.vertices.push_back(static_cast<int>(v));
    }
    return c;
  }
  void FreezeContact(const Eigen::MatrixX3d& X, double s) {
    frozen_contact_.clear();
    frozen_contact_ = ContactSet(X, s).vertices;
  }
  // A point of the plane [SfM units] for the point-to-plane residual s₀ (n·p/s − n·q).
  Eigen::Vector3d PlanePoint() const { return in_.support.offset * in_.support.normal; }
  double ContactWeight(const Contact& c) const {
    return c.vertices.empty() ? 0.0 : o_.lambda_support / static_cast<double>(c.vertices.size());
  }

  bool use_points() const { return use_points_; }
  bool use_contours() const { return use_contours_; }

  enum class Points { kRigid, kSample, kAll };
  Correspondences Correspond(const Eigen::MatrixX3d& X, double s, Points which) {
    const std::vector<int>& ids = which == Points::kAll ? all_ : which == Points::kRigid ? rigid_sample_ : sample_;
    // The start and rigid stages move the rest nodes rigidly: their points (and the rigid
    // result's final statistics) are queried against the rest surface (checked: X within 1e-6
    // of the model's size of a rigid motion of it).
    RigidQuery rigid;
    bool is_rigid = false;
    if (which != Points::kSample && use_points_) {
      rigid.reference_from_rest = RigidFit(model_.rest_nodes, X);
      const double tol = 1e-6 * std::max(1.0, (model_.rest_nodes.colwise().maxCoeff() - model_.rest_nodes.colwise().minCoeff()).norm());
      const Eigen::MatrixX3d fitted = (rigid.reference_from_rest * model_.rest_nodes.transpose()).transpose();
      is_rigid = (fitted - X).rowwise().norm().maxCoeff() <= tol;
      if (is_rigid && !rest_query_) {
        rest_mesh_ = DeformedMesh(model_.organ, model_.rest_nodes);
        rest_query_ = std::make_unique<geometry::SurfaceQuery>(rest_mesh_);
      }
      rigid.rest = rest_query_.get();
      rigid.rest_mesh = &rest_mesh_;
    }
    return Match(model_, X, s, in_, use_points_ ? ids : std::vector<int>{}, use_contours_,
                 o_.max_contour_distance_px, o_.max_normal_angle_deg, orientation_, pool_, is_rigid ? &rigid : nullptr,
                 which == Points::kRigid ? o_.rigid_contour_stride : 1);
  }

  Weights DataWeights(const Correspondences& c) const {
    Weights w;
    if (!c.points.empty()) w.point = 1.0 / c.points.size();
    if (!c.contours.empty()) w.contour = lambda_contour_ / c.contours.size();
    return w;
  }

  double ContourEpsilon() const {
    const double e = preset_.contour_epsilon_px / in_.K(0, 0);
    return e * e;
  }

  // One rigid iteration: correspondences, GN step over (ω, t, s), X and s updated in place.
  bool RigidIteration(Eigen::MatrixX3d* X, double* s, int iteration) {
    IterationRecord rec;
    rec.stage = rigid_stage_;
    rec.iteration = iteration;
    const Correspondences c = Correspond(*X, *s, Points::kRigid);
    rec.seconds_correspondences = c.seconds;
    const auto t0 = Clock::now();
    const Weights w = DataWeights(c);
    if (w.point == 0 && w.contour == 0) {
      result_->message = "no data term has correspondences (the model is out of view of the cloud and the contours)";
      return false;
    }
    const Eigen::Vector3d centre = X->colwise().mean();
    double omega[3] = {0, 0, 0}, trans[3] = {0, 0, 0};
    Assembled a;
    a.problem = std::make_unique<ceres::Problem>(ProblemOptions());
    TermLoss point_loss(preset_.point_epsilon_mm2, w.point), contour_loss(ContourEpsilon(), w.contour);
    for (const PointMatch& m : c.points) {
      auto* f = new ceres::AutoDiffCostFunction<RigidPointToPlane, 1, 3, 3, 1>(
          new RigidPointToPlane{m.surface, centre, m.normal, Eigen::Vector3d(in_.cloud.points.row(m.point).transpose()), in_.initial_scale});
      a.point_ids.push_back(a.problem->AddResidualBlock(f, point_loss.Use(), omega, trans, s));
    }
    for (const ContourPoint& p : c.contours) {
      const NodeCombination comb = model_.organ.Combination(p.face, p.bary);
      const ContourView& v = in_.views[p.view];
      auto* f = new ceres::AutoDiffCostFunction<RigidContour, 2, 3, 3, 1>(new RigidContour{
          Evaluate(comb, *X), centre, v.camera_from_world.linear(), v.camera_from_world.translation(), p.c_normalised});
      a.contour_ids.push_back(a.problem->AddResidualBlock(f, contour_loss.Use(), omega, trans, s));
    }
    TermLoss landmark_loss(ContourEpsilon(), LandmarkWeight());
    for (const auto& l : landmarks_) {
      auto* f = new ceres::AutoDiffCostFunction<RigidContour, 2, 3, 3, 1>(new RigidContour{Evaluate(l.comb, *X), centre, l.R, l.t, l.c});
      a.contact_ids.push_back(a.problem->AddResidualBlock(f, landmark_loss.Use(), omega, trans, s));
    }
    const Contact contact = ContactSet(*X, *s);
    TermLoss contact_loss(preset_.point_epsilon_mm2, ContactWeight(contact));
    if (!contact.vertices.empty()) {
      const Eigen::MatrixX3d Y = model_.organ.Deformed(*X);
      for (int v : contact.vertices) {
        auto* f = new ceres::AutoDiffCostFunction<RigidPointToPlane, 1, 3, 3, 1>(
            new RigidPointToPlane{Y.row(v).transpose(), centre, in_.support.normal, PlanePoint(), in_.initial_scale});
        a.contact_ids.push_back(a.problem->AddResidualBlock(f, contact_loss.Use(), omega, trans, s));
      }
    }
    if (in_.scale_fixed) a.problem->SetParameterBlockConstant(s);
    rec.seconds_assembly = Since(t0);
    const auto t1 = Clock::now();
    // Rigid solves are cheap: each correspondence set is solved to convergence (as ICP does),
    // which lets the points slide along their tangent planes.
    if (!Step(a.problem.get(), 5)) return false;
    rec.seconds_solve = Since(t1);
    RecordDataTerms(a, c, &rec);
    // Apply the rigid update to the nodes.
    const Eigen::Vector3d tv(trans[0], trans[1], trans[2]);
    for (Eigen::Index k = 0; k < X->rows(); ++k) {
      const double d[3] = {(*X)(k, 0) - centre.x(), (*X)(k, 1) - centre.y(), (*X)(k, 2) - centre.z()};
      double r[3];
      ceres::AngleAxisRotatePoint(omega, d, r);
      for (int j = 0; j < 3; ++j) (*X)(k, j) = r[j] + centre[j] + tv[j];
    }
    rec.scale = *s;
    Account(rec);
    return true;
  }

  // One deformable iteration at λ_internal = lambda.
  bool DeformableIteration(Eigen::MatrixX3d* X, double* s, const std::string& stage, int level, int iteration,
                           double lambda, bool point_to_point) {
    IterationRecord rec;
    rec.stage = stage;
    rec.level = level;
    rec.iteration = iteration;
    rec.lambda_internal = lambda;
    const Correspondences c = Correspond(*X, *s, Points::kSample);
    rec.seconds_correspondences = c.seconds;
    const auto t0 = Clock::now();
    const Weights w = DataWeights(c);
    if (w.point == 0 && w.contour == 0) {
      result_->message = "no data term has correspondences left (level " + std::to_string(level) + ")";
      return false;
    }
    // Unknowns in one contiguous buffer: node k at 3k, then s.
    std::vector<double> x(3 * X->rows());
    for (Eigen::Index k = 0; k < X->rows(); ++k)
      for (int j = 0; j < 3; ++j) x[3 * k + j] = (*X)(k, j);
    Assembled a;
    a.problem = std::make_unique<ceres::Problem>(ProblemOptions());
    for (Eigen::Index k = 0; k < X->rows(); ++k) a.problem->AddParameterBlock(&x[3 * k], 3);
    a.problem->AddParameterBlock(s, 1);
    std::vector<double*> blocks;
    auto blocks_of = [&](const NodeCombination& comb) {
      blocks.clear();
      for (int n : comb.nodes) blocks.push_back(&x[3 * n]);
      blocks.push_back(s);
      return blocks;
    };
    TermLoss point_loss(preset_.point_epsilon_mm2, w.point), contour_loss(ContourEpsilon(), w.contour);
    for (const PointMatch& m : c.points) {
      const NodeCombination comb = model_.organ.Combination(m.face, m.bary);
      const Eigen::Vector3d q = in_.cloud.points.row(m.point).transpose();
      auto f = point_to_point ? PointToPointCost(comb, q, in_.initial_scale) : PointToPlaneCost(comb, m.normal, q, in_.initial_scale);
      a.point_ids.push_back(a.problem->AddResidualBlock(f.release(), point_loss.Use(), blocks_of(comb)));
    }
    for (const ContourPoint& p : c.contours) {
      const NodeCombination comb = model_.organ.Combination(p.face, p.bary);
      const ContourView& v = in_.views[p.view];
      auto f = ContourCost(comb, v.camera_from_world.linear(), v.camera_from_world.translation(), p.c_normalised);
      a.contour_ids.push_back(a.problem->AddResidualBlock(f.release(), contour_loss.Use(), blocks_of(comb)));
    }
    TermLoss landmark_loss(ContourEpsilon(), LandmarkWeight());
    for (const auto& l : landmarks_) {
      auto f = ContourCost(l.comb, l.R, l.t, l.c);
      a.contact_ids.push_back(a.problem->AddResidualBlock(f.release(), landmark_loss.Use(), blocks_of(l.comb)));
    }
    const Contact contact = ContactSet(*X, *s);
    TermLoss contact_loss(preset_.point_epsilon_mm2, ContactWeight(contact));
    for (int v : contact.vertices) {
      auto f = PointToPlaneCost(vertex_combination_[v], in_.support.normal, PlanePoint(), in_.initial_scale);
      a.contact_ids.push_back(a.problem->AddResidualBlock(f.release(), contact_loss.Use(), blocks_of(vertex_combination_[v])));
    }
    // E_internal: Ceres' cost is ½ Σ|r|², so the weight 2λ gives λ · (strain energy).
    ceres::LossFunction* internal_loss = new ceres::ScaledLoss(nullptr, 2.0 * lambda, ceres::TAKE_OWNERSHIP);
    std::vector<double*> tb(4);
    for (Eigen::Index t = 0; t < model_.tets.rows(); ++t) {
      for (int m = 0; m < 4; ++m) tb[m] = &x[3 * model_.tets(t, m)];
      a.internal_ids.push_back(a.problem->AddResidualBlock(StvkTetCost(*model_.stvk, static_cast<int>(t)).release(), internal_loss, tb));
    }
    if (in_.scale_fixed || (o_.hold_scale_after_rigid && use_support_)) a.problem->SetParameterBlockConstant(s);
    rec.seconds_assembly = Since(t0);
    const auto t1 = Clock::now();
    if (!Step(a.problem.get())) return false;
    rec.seconds_solve = Since(t1);
    RecordDataTerms(a, c, &rec);
    rec.e_internal = TermCost(*a.problem, a.internal_ids) / lambda;
    rec.total += lambda * rec.e_internal;
    for (Eigen::Index k = 0; k < X->rows(); ++k)
      for (int j = 0; j < 3; ++j) (*X)(k, j) = x[3 * k + j];
    rec.scale = *s;
    Account(rec);
    return true;
  }

  // ---- The direct path (normal_equations.h): the same energy as DeformableIteration's
  // problem, its Gauss-Newton system assembled on the fixed pattern. The robust losses enter
  // as iteratively reweighted least squares: ρ(u) = √(u + ε) − √ε of a residual's squared norm
  // u gives the weight ω = w ρ'(u) on its JᵀJ and Jᵀf (Ceres' corrector adds a second-order
  // term; both descend, measured side by side in the benchmark).
  struct Linearised {
    struct Point {
      NodeCombination comb;
      Eigen::Vector3d n, q;
    };
    struct Pixel {
      NodeCombination comb;
      int view = 0;
      Eigen::Vector2d c;
    };
    std::vector<Point> points;
    std::vector<Pixel> pixels;
    std::vector<Point> contacts;  // point-to-plane on the support (n, q: the plane's)
    double contact_weight = 0.0;
    Weights w;
    bool point_to_point = false;
    int contour_pixels = 0;
  };
  struct Energies {
    double total = 0.0, point = 0.0, contour = 0.0, contact = 0.0, internal = 0.0;  // data terms weighted; internal unweighted
  };

  Linearised Linearise(const Correspondences& c, bool point_to_point, const Contact& contact) const {
    Linearised l;
    l.w = DataWeights(c);
    l.point_to_point = point_to_point;
    l.points.reserve(c.points.size());
    for (const PointMatch& m : c.points) {
      l.points.push_back({model_.organ.Combination(m.face, m.bary), m.normal, in_.cloud.points.row(m.point).transpose()});
    }
    for (const ContourPoint& p : c.contours) l.pixels.push_back({model_.organ.Combination(p.face, p.bary), p.view, p.c_normalised});
    l.contour_pixels = static_cast<int>(c.contours.size());
    l.contact_weight = ContactWeight(contact);
    for (int v : contact.vertices) l.contacts.push_back({vertex_combination_[v], in_.support.normal, PlanePoint()});
    return l;
  }

  NodeNormalEquations& Equations() {
    if (!equations_) {
      std::vector<std::vector<int>> cliques;
      cliques.reserve(model_.tets.rows() + model_.organ.rest.F.rows());
      for (Eigen::Index t = 0; t < model_.tets.rows(); ++t) {
        cliques.push_back({model_.tets(t, 0), model_.tets(t, 1), model_.tets(t, 2), model_.tets(t, 3)});
      }
      for (Eigen::Index f = 0; f < model_.organ.rest.F.rows(); ++f) {
        cliques.push_back(model_.organ.Combination(static_cast<int>(f), Eigen::Vector3d(1, 1, 1) / 3.0).nodes);
      }
      equations_ = std::make_unique<NodeNormalEquations>(static_cast<int>(model_.rest_nodes.rows()), cliques);
    }
    return *equations_;
  }

  // One residual group of m rows whose Jacobian with respect to node k is w_k G (G: m × 3) and
  // with respect to s is js, at weight ω, into the normal equations.
  template <int M>
  static void Accumulate(NodeNormalEquations* ne, const NodeCombination& comb, const Eigen::Matrix<double, M, 3>& G,
                         const Eigen::Matrix<double, M, 1>& f, const Eigen::Matrix<double, M, 1>& js, double omega) {
    const Eigen::Matrix3d GG = omega * G.transpose() * G;
    const Eigen::Vector3d Gf = omega * G.transpose() * f, Gs = omega * G.transpose() * js;
    auto g = ne->gradient();
    auto b = ne->coupling();
    for (std::size_t a = 0; a < comb.nodes.size(); ++a) {
      const int na = comb.nodes[a];
      const double wa = comb.weights[a];
      g.segment<3>(3 * na) += wa * Gf;
      b.segment<3>(3 * na) += wa * Gs;
      for (std::size_t c = a; c < comb.nodes.size(); ++c) ne->AddBlock(na, comb.nodes[c], (wa * comb.weights[c]) * GG);
    }
    ne->scale_gradient() += omega * js.dot(f);
    ne->scale_diagonal() += omega * js.squaredNorm();
  }

  // The energy at (X, s) for fixed correspondences; with `ne`, its Gauss-Newton system too.
  // +∞ where it is not defined (s ≤ 0, a contour point behind its camera).
  Energies EnergyAt(const Linearised& l, const Eigen::MatrixX3d& X, double s, double lambda, NodeNormalEquations* ne) const {
    Energies e;
    if (!(s > 0)) {
      e.total = std::numeric_limits<double>::infinity();
      return e;
    }
    const double s0 = in_.initial_scale;
    const double eps_p = preset_.point_epsilon_mm2, eps_c = ContourEpsilon();
    for (const auto& pt : l.points) {
      const Eigen::Vector3d p = reg::Evaluate(pt.comb, X);
      if (l.point_to_point) {
        const Eigen::Vector3d f = s0 * (p / s - pt.q);
        const double u = f.squaredNorm();
        e.point += l.w.point * (std::sqrt(u + eps_p) - std::sqrt(eps_p));
        if (ne) {
          const Eigen::Matrix3d G = (s0 / s) * Eigen::Matrix3d::Identity();
          const Eigen::Vector3d js = -s0 * p / (s * s);
          Accumulate<3>(ne, pt.comb, G, f, js, l.w.point * 0.5 / std::sqrt(u + eps_p));
        }
      } else {
        const double f = s0 * pt.n.dot(p / s - pt.q);
        const double u = f * f;
        e.point += l.w.point * (std::sqrt(u + eps_p) - std::sqrt(eps_p));
        if (ne) {
          const Eigen::Matrix<double, 1, 3> G = (s0 / s) * pt.n.transpose();
          Accumulate<1>(ne, pt.comb, G, Eigen::Matrix<double, 1, 1>(f), Eigen::Matrix<double, 1, 1>(-s0 * pt.n.dot(p) / (s * s)),
                        l.w.point * 0.5 / std::sqrt(u + eps_p));
        }
      }
    }
    for (const auto& pt : l.contacts) {
      const Eigen::Vector3d p = reg::Evaluate(pt.comb, X);
      const double f = s0 * pt.n.dot(p / s - pt.q);
      const double u = f * f;
      e.contact += l.contact_weight * (std::sqrt(u + eps_p) - std::sqrt(eps_p));
      if (ne) {
        const Eigen::Matrix<double, 1, 3> G = (s0 / s) * pt.n.transpose();
        Accumulate<1>(ne, pt.comb, G, Eigen::Matrix<double, 1, 1>(f), Eigen::Matrix<double, 1, 1>(-s0 * pt.n.dot(p) / (s * s)),
                      l.contact_weight * 0.5 / std::sqrt(u + eps_p));
      }
    }
    const double wl = LandmarkWeight();
    for (const auto& mk : landmarks_) {
      const Eigen::Vector3d c = mk.R * reg::Evaluate(mk.comb, X) + s * mk.t;
      if (c.z() <= 1e-9) {
        e.total = std::numeric_limits<double>::infinity();
        return e;
      }
      const Eigen::Vector2d f(c.x() / c.z() - mk.c.x(), c.y() / c.z() - mk.c.y());
      const double u = f.squaredNorm();
      e.contact += wl * (std::sqrt(u + eps_c) - std::sqrt(eps_c));
      if (ne) {
        Eigen::Matrix<double, 2, 3> dpi;
        dpi << 1.0 / c.z(), 0.0, -c.x() / (c.z() * c.z()), 0.0, 1.0 / c.z(), -c.y() / (c.z() * c.z());
        Accumulate<2>(ne, mk.comb, Eigen::Matrix<double, 2, 3>(dpi * mk.R), f, Eigen::Vector2d(dpi * mk.t), wl * 0.5 / std::sqrt(u + eps_c));
      }
    }
    for (const auto& px : l.pixels) {
      const ContourView& v = in_.views[px.view];
      const Eigen::Matrix3d& R = v.camera_from_world.linear();
      const Eigen::Vector3d& t = v.camera_from_world.translation();
      const Eigen::Vector3d c = R * reg::Evaluate(px.comb, X) + s * t;
      if (c.z() <= 1e-9) {
        e.total = std::numeric_limits<double>::infinity();
        return e;
      }
      const Eigen::Vector2d f(c.x() / c.z() - px.c.x(), c.y() / c.z() - px.c.y());
      const double u = f.squaredNorm();
      e.contour += l.w.contour * (std::sqrt(u + eps_c) - std::sqrt(eps_c));
      if (ne) {
        Eigen::Matrix<double, 2, 3> dpi;
        dpi << 1.0 / c.z(), 0.0, -c.x() / (c.z() * c.z()), 0.0, 1.0 / c.z(), -c.y() / (c.z() * c.z());
        const Eigen::Matrix<double, 2, 3> G = dpi * R;
        const Eigen::Vector2d js = dpi * t;
        Accumulate<2>(ne, px.comb, G, f, js, l.w.contour * 0.5 / std::sqrt(u + eps_c));
      }
    }
    if (ne) {
      Eigen::Matrix<double, 4, 3> xt;
      Eigen::Matrix<double, 6, 1> r;
      Eigen::Matrix<double, 6, 12> J;
      auto g = ne->gradient();
      for (Eigen::Index t = 0; t < model_.tets.rows(); ++t) {
        for (int m = 0; m < 4; ++m) xt.row(m) = X.row(model_.tets(t, m));
        model_.stvk->TetResiduals(static_cast<int>(t), xt, &r, &J);
        e.internal += r.squaredNorm();
        for (int m = 0; m < 4; ++m) {
          const int nm = model_.tets(t, m);
          g.segment<3>(3 * nm) += lambda * J.middleCols<3>(3 * m).transpose() * r;
          for (int k = m; k < 4; ++k) {
            ne->AddBlock(nm, model_.tets(t, k), lambda * J.middleCols<3>(3 * m).transpose() * J.middleCols<3>(3 * k));
          }
        }
      }
    } else {
      e.internal = model_.stvk->Energy(X);
    }
    e.total = e.point + e.contour + e.contact + lambda * e.internal;
    return e;
  }

  // One deformable iteration on the direct path; correspondences searched again when `refresh`
  // (else the previous iteration's, carried by the surface).
  bool DirectIteration(Eigen::MatrixX3d* X, double* s, const std::string& stage, int level, int iteration,
                       double lambda, bool point_to_point, bool refresh) {
    IterationRecord rec;
    rec.stage = stage;
    rec.level = level;
    rec.iteration = iteration;
    rec.lambda_internal = lambda;
    if (refresh || !linearised_) {
      const Correspondences c = Correspond(*X, *s, Points::kSample);
      rec.seconds_correspondences = c.seconds;
      linearised_ = std::make_unique<Linearised>(Linearise(c, point_to_point, ContactSet(*X, *s)));
    }
    const Linearised& l = *linearised_;
    if (l.w.point == 0 && l.w.contour == 0) {
      result_->message = "no data term has correspondences left (level " + std::to_string(level) + ")";
      return false;
    }
    const auto t0 = Clock::now();
    NodeNormalEquations& ne = Equations();
    ne.SetZero();
    ne.set_scale_free(!in_.scale_fixed && !(o_.hold_scale_after_rigid && use_support_));
    const Energies e0 = EnergyAt(l, *X, *s, lambda, &ne);
    rec.seconds_assembly = Since(t0);
    const auto t1 = Clock::now();
    if (!std::isfinite(e0.total)) {
      result_->message = "the energy is not defined at the current state (level " + std::to_string(level) + ")";
      return false;
    }
    // A new factorisation at the deformable stage's first iteration (or each level's, with
    // refactor_each_level); later ones reuse it as the preconditioner of conjugate gradients,
    // which factorise again when they do not converge (normal_equations.h). λ_internal halves
    // from level to level, so an earlier level's factor stays a good preconditioner.
    const bool refactor = !o_.reuse_factor || (iteration == 0 && (level == 1 || o_.refactor_each_level));
    const NodeNormalEquations::Solution sol = ne.Solve(1e-9, refactor);
    if (!sol.ok) {
      result_->message = "the Gauss-Newton system is singular (level " + std::to_string(level) + ")";
      return false;
    }
    scale_curvature_ = sol.scale_curvature;
    const Eigen::Map<const Eigen::VectorXd> g(ne.gradient().data(), ne.gradient().size());
    const double slope = 2.0 * (g.dot(sol.dx) + ne.scale_gradient() * sol.ds);
    Energies accepted = e0;
    double alpha = 0.0;
    if (slope < 0) {
      Eigen::MatrixX3d trial(X->rows(), 3);
      double a = 1.0;
      for (int h = 0; h < 20; ++h, a *= 0.5) {
        for (Eigen::Index k = 0; k < X->rows(); ++k) trial.row(k) = X->row(k) + a * sol.dx.segment<3>(3 * k).transpose();
        const double ts = *s + a * sol.ds;
        const Energies e = EnergyAt(l, trial, ts, lambda, nullptr);
        if (std::isfinite(e.total) && e.total <= e0.total + 1e-4 * a * slope) {
          *X = trial;
          *s = ts;
          accepted = e;
          alpha = a;
          break;
        }
      }
    }
    rec.seconds_solve = Since(t1);
    last_step_ = alpha;
    rec.e_point = accepted.point;
    rec.e_contour = accepted.contour / lambda_contour_;
    rec.e_internal = accepted.internal;
    rec.total = accepted.total;
    rec.points = static_cast<int>(l.points.size());
    rec.contour_pixels = l.contour_pixels;
    rec.step = alpha;
    rec.scale = *s;
    Account(rec);
    return true;
  }
  double scale_curvature() const { return scale_curvature_; }

  // The final state's residual statistics, energies at the final weights, per-vertex residual.
  void Finish(const Eigen::MatrixX3d& X, double s, RegistrationState* st, bool rigid) {
    const Correspondences c = Correspond(X, s, Points::kAll);
    ResidualStats& r = st->residuals;
    std::vector<double> d, px;
    for (const PointMatch& m : c.points) d.push_back(m.distance);
    for (const ContourPoint& p : c.contours) px.push_back(p.distance_px);
    r.points = static_cast<int>(d.size());
    r.points_rejected = c.points_rejected;
    r.point_median_mm = Quantile(d, 0.5);
    r.point_p95_mm = Quantile(d, 0.95);
    r.point_inlier_fraction = d.empty() ? 0.0 : static_cast<double>(std::count_if(d.begin(), d.end(), [](double v) { return v <= 3.0; })) / d.size();
    r.contour_pixels = c.contour_pixels;
    r.contour_pixels_unmatched = c.contour_pixels - static_cast<int>(px.size());
    r.contour_median_px = Quantile(px, 0.5);
    r.contour_p95_px = Quantile(px, 0.95);
    auto rho = [](double v, double eps) { return std::sqrt(v * v + eps) - std::sqrt(eps); };
    double ep = 0.0, ec = 0.0;
    for (double v : d) ep += rho(v, preset_.point_epsilon_mm2);
    for (double v : px) ec += rho(v / in_.K(0, 0), ContourEpsilon());
    st->e_point = d.empty() ? 0.0 : ep / d.size();
    st->e_contour = px.empty() ? 0.0 : ec / px.size();
    st->e_internal = rigid ? 0.0 : model_.stvk->Energy(X);
    st->nodes = X;
    st->scale = s;
    st->inverted_tets = InvertedTets(model_, X);
    st->reference_from_model = RigidFit(model_.rest_nodes, X);
    if (use_support_) {
      const Contact contact = ContactSet(X, s);
      st->support_gap_mm = contact.gap_mm;
      st->contact_vertices = static_cast<int>(contact.vertices.size());
    }
    if (!rigid || result_->organ_residual_mm.size() == 0) {
      const Eigen::Index nv = model_.organ.rest.V.rows();
      Eigen::VectorXd sum = Eigen::VectorXd::Zero(nv), weight = Eigen::VectorXd::Zero(nv);
      for (const PointMatch& m : c.points) {
        for (int k = 0; k < 3; ++k) {
          sum[model_.organ.rest.F(m.face, k)] += m.bary[k] * m.distance;
          weight[model_.organ.rest.F(m.face, k)] += m.bary[k];
        }
      }
      result_->organ_residual_mm.resize(nv);
      for (Eigen::Index v = 0; v < nv; ++v) {
        result_->organ_residual_mm[v] = weight[v] > 1e-6 ? sum[v] / weight[v] : -1.0;
      }
    }
  }

  // The data left unexplained, or a broken state: the reason, empty when acceptable.
  std::string Acceptable(const RegistrationState& st, double s0) const {
    const ResidualStats& r = st.residuals;
    if (!std::isfinite(st.scale) || !st.nodes.allFinite()) return "the solution is not finite";
    if (st.scale > s0 * o_.max_scale_change || st.scale < s0 / o_.max_scale_change) {
      return "the scale left its range (s = " + std::to_string(st.scale) + " from " + std::to_string(s0) + ")";
    }
    if (st.inverted_tets > o_.max_inverted_fraction * model_.tets.rows()) {
      return std::to_string(st.inverted_tets) + " of " + std::to_string(model_.tets.rows()) + " tetrahedra are inverted";
    }
    if (use_points_ && r.point_median_mm > o_.max_median_point_mm) {
      return "the model does not meet the cloud: median point distance " + std::to_string(r.point_median_mm) +
             " mm (limit " + std::to_string(o_.max_median_point_mm) + ")";
    }
    if (use_contours_ && (r.contour_pixels_unmatched * 2 > r.contour_pixels || r.contour_median_px > o_.max_median_contour_px)) {
      return "the silhouette does not meet the contours: median " + std::to_string(r.contour_median_px) + " px, " +
             std::to_string(r.contour_pixels_unmatched) + " of " + std::to_string(r.contour_pixels) +
             " contour pixels unmatched (limit " + std::to_string(o_.max_median_contour_px) + " px)";
    }
    return {};
  }

  double lambda_internal() const { return lambda_internal_; }
  double lambda_contour() const { return lambda_contour_; }

 private:
  bool Step(ceres::Problem* problem, int iterations = 1) {
    if (o_.ceres_lm) {
      ceres::Solver::Options so;
      so.minimizer_type = ceres::TRUST_REGION;
      so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
      so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
      so.max_num_iterations = 1;
      so.num_threads = pool_.num_threads();
      so.logging_type = ceres::SILENT;
      ceres::Solver::Summary summary;
      ceres::Solve(so, problem, &summary);
      last_step_ = summary.num_successful_steps > 0 ? 1.0 : 0.0;
      if (!std::isfinite(summary.final_cost)) {
        result_->message = "Ceres: " + summary.message;
        return false;
      }
      return true;
    }
    GaussNewtonOptions g;
    g.max_iterations = iterations;
    const GaussNewtonResult r = MinimiseGaussNewton(problem, g);
    if (!r.converged && r.iterations.empty()) {  // not evaluable, or a singular system
      result_->message = "Gauss-Newton: " + r.message;
      return false;
    }
    last_step_ = r.iterations.empty() ? 0.0 : r.iterations.back().step_length;
    return true;
  }

  // After a step: the data terms' energies (total without the internal term), the counts and
  // the step length.
  void RecordDataTerms(Assembled& a, const Correspondences& c, IterationRecord* rec) const {
    rec->e_point = TermCost(*a.problem, a.point_ids);
    rec->e_contour = TermCost(*a.problem, a.contour_ids) / lambda_contour_;
    rec->total = rec->e_point + lambda_contour_ * rec->e_contour + TermCost(*a.problem, a.contact_ids);
    rec->points = static_cast<int>(c.points.size());
    rec->contour_pixels = static_cast<int>(c.contours.size());
    rec->step = last_step_;
  }

  void Account(const IterationRecord& rec) {
    result_->seconds_correspondences += rec.seconds_correspondences;
    result_->seconds_assembly += rec.seconds_assembly;
    result_->seconds_solve += rec.seconds_solve;
    result_->log.push_back(rec);
    if (o_.on_iteration) o_.on_iteration(rec);
  }

  const RegistrationModel& model_;
  const RegistrationInput& in_;
  const RegistrationPreset& preset_;
  const RegisterOptions& o_;
  RegisterResult* result_;
  base::ThreadPool pool_;
  bool use_points_ = false, use_contours_ = false;
  std::vector<int> sample_, rigid_sample_, all_;
  double lambda_contour_ = 0.0, lambda_internal_ = 0.0;
  double last_step_ = 0.0;
  double orientation_ = 1.0;
  bool use_support_ = false, use_support_requested_ = false;
  struct LandmarkTerm {
    NodeCombination comb;
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    Eigen::Vector2d c;
  };
  std::vector<LandmarkTerm> landmarks_;
  std::string rigid_stage_ = "rigid";
  std::vector<NodeCombination> vertex_combination_;  // per organ surface vertex (with a support)
  std::vector<int> frozen_contact_;
  std::unique_ptr<NodeNormalEquations> equations_;
  geometry::TriMesh rest_mesh_;  // the organ surface at the rest nodes, and its query (rigid stages)
  std::unique_ptr<geometry::SurfaceQuery> rest_query_;
  std::unique_ptr<Linearised> linearised_;
  double scale_curvature_ = 0.0;
};

}  // namespace

RegisterResult Register(const RegistrationModel& model, const RegistrationInput& in, const RegistrationPreset& preset,
                        const RegisterOptions& options, const base::Progress& progress) {
  base::CheckOptions(options, "register");
  // Before the solver's thread pool exists: its workers inherit this mode.
  const base::DefaultFloatingPointMode fp_mode;
  const auto t_start = Clock::now();
  RegisterResult result;
  if (!(in.initial_scale > 0) || !std::isfinite(in.initial_scale)) throw base::InputError("register: the initial scale must be positive");
  Solver solver(model, in, preset, options, &result);
  if (!solver.use_points() && !solver.use_contours()) {
    result.message = options.terms == Terms::kContours ? "contours only, but no keyframe has contour fragments"
                                                 : "no data: the cropped cloud is empty and no keyframe has contour fragments";
    return result;
  }
  // Start: the initialisation's rigid pose.
  Eigen::MatrixX3d X = (in.reference_from_model * model.rest_nodes.transpose()).transpose();
  double s = in.initial_scale;
  const int total_steps = options.rigid_iterations + (options.deformable ? options.levels * options.iterations_per_level : 0);
  int step = 0;
  auto report = [&](const std::string& what) {  // once per iteration: also where a cancel stops it
    progress.ThrowIfCancelled();
    progress.Report(std::min(0.99, static_cast<double>(++step) / std::max(1, total_steps)), what);
  };
  // ---- Rigid + scale (the baseline, and the deformable stage's start).
  auto t_level = Clock::now();
  // Each iteration re-computes the correspondences, so the energy after a step is compared with
  // the previous one: a level ends when it improves by less than `tolerance` (relative).
  auto settled = [&](double previous, double now) { return !(now < previous * (1.0 - options.tolerance)); };
  double previous = std::numeric_limits<double>::infinity();
  // ---- Multi-start: each alternative gets a short rigid run; the best score goes on.
  if (options.multi_start && !in.starts.empty()) {
    std::vector<RegistrationInput::Start> starts = {{"pnp", in.reference_from_model, 1.0}};
    for (const auto& st : in.starts) {
      if (in.scale_fixed && st.scale_factor != 1.0) continue;  // a known s is not a start's to change
      starts.push_back(st);
    }
    double best = std::numeric_limits<double>::infinity();
    Eigen::MatrixX3d best_X = X;
    double best_s = s;
    solver.set_rigid_stage_name("start");
    solver.DisableSupport();
    // Successive halving: every start gets one iteration and a score; the start_keep best run
    // their remaining iterations and are scored again. A start left behind keeps its first
    // score in the report.
    struct Run {
      Eigen::MatrixX3d X;
      double s = 0.0, score = std::numeric_limits<double>::infinity();
      bool ok = true;
    };
    std::vector<Run> runs(starts.size());
    auto score_of = [&](Run& r) {
      r.score = r.ok && r.X.allFinite() && std::isfinite(r.s) && r.s > 0 ? solver.Score(r.X, r.s) : std::numeric_limits<double>::infinity();
    };
    for (std::size_t k = 0; k < starts.size(); ++k) {
      progress.ThrowIfCancelled();
      runs[k].X = (starts[k].reference_from_model * model.rest_nodes.transpose()).transpose();
      runs[k].s = starts[k].scale_factor * in.initial_scale;
      runs[k].ok = solver.RigidIteration(&runs[k].X, &runs[k].s, 0);
      if (options.start_iterations == 1 || options.start_keep > 0) score_of(runs[k]);
    }
    std::vector<std::size_t> order(starts.size());
    for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
    if (options.start_keep > 0) {
      std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return runs[a].score < runs[b].score; });
      order.resize(std::min<std::size_t>(order.size(), static_cast<std::size_t>(options.start_keep)));
    }
    if (options.start_iterations > 1) {
      for (std::size_t k : order) {
        progress.ThrowIfCancelled();
        Run& r = runs[k];
        for (int it = 1; it < options.start_iterations && r.ok; ++it) r.ok = solver.RigidIteration(&r.X, &r.s, it);
        score_of(r);
      }
    }
    for (std::size_t k = 0; k < starts.size(); ++k) {
      result.start_scores.emplace_back(starts[k].name, runs[k].score);
    }
    for (std::size_t k : order) {
      if (runs[k].score < best) {
        best = runs[k].score;
        best_X = runs[k].X;
        best_s = runs[k].s;
        result.chosen_start = starts[k].name;
      }
    }
    solver.set_rigid_stage_name("rigid");
    result.message.clear();
    if (!std::isfinite(best)) {
      result.message = "no start of the multi-start reached a finite score";
      return result;
    }
    X = best_X;
    s = best_s;
  }
  if (in.support.found && options.support) {
    result.support_initial_gap_mm = solver.ValidateSupport(X, s);
    result.support_used = solver.use_support();
  }
  for (int it = 0; it < options.rigid_iterations; ++it) {
    report("rigid alignment");
    if (!solver.RigidIteration(&X, &s, it)) return result;
    const double total = result.log.back().total;
    if (settled(previous, total)) break;
    previous = total;
  }
  solver.Finish(X, s, &result.rigid, true);
  const std::string rigid_problem = solver.Acceptable(result.rigid, in.initial_scale);
  result.rigid_ok = rigid_problem.empty();
  result.seconds_per_level.push_back(Since(t_level));
  if (!options.deformable) {
    result.ok = result.rigid_ok;
    result.message = result.ok ? "rigid registration: median point distance " + std::to_string(result.rigid.residuals.point_median_mm) + " mm"
                               : "rigid registration failed: " + rigid_problem;
    result.seconds_total = Since(t_start);
    return result;
  }
  if (!X.allFinite() || !std::isfinite(s)) {
    result.message = "the rigid stage diverged (non-finite state)";
    return result;
  }
  // ---- Stiff to flexible.
  solver.FreezeContact(X, s);
  const double lc = solver.lambda_contour();
  const double reference_data = result.rigid.e_point + lc * result.rigid.e_contour;
  const double s_rigid = s;
  for (int level = 0; level < options.levels; ++level) {
    t_level = Clock::now();
    const bool last = level + 1 == options.levels;
    const double lambda = solver.lambda_internal() * std::ldexp(1.0, options.levels - 1 - level);
    const int iterations = last ? options.final_iterations : options.iterations_per_level;
    previous = std::numeric_limits<double>::infinity();
    for (int it = 0; it < iterations; ++it) {
      report("level " + std::to_string(level + 1) + " of " + std::to_string(options.levels) + ", λ_internal " + std::to_string(lambda));
      const std::string stage = last ? "final" : "deformable";
      const bool p2p = last && solver.use_points();
      const bool ok = options.direct_assembly && !options.ceres_lm
                          ? solver.DirectIteration(&X, &s, stage, level + 1, it, lambda, p2p, it % options.correspondence_interval == 0)
                          : solver.DeformableIteration(&X, &s, stage, level + 1, it, lambda, p2p);
      if (!ok) return result;
      const double total = result.log.back().total;
      if (!std::isfinite(total) || !X.allFinite()) {
        result.message = "diverged at level " + std::to_string(level + 1) + ": the energy is not finite";
        return result;
      }
      if (settled(previous, total)) break;
      previous = total;
    }
    result.seconds_per_level.push_back(Since(t_level));
    const int inverted = InvertedTets(model, X);
    if (inverted > options.max_inverted_fraction * model.tets.rows()) {
      result.message = "diverged at level " + std::to_string(level + 1) + ": " + std::to_string(inverted) + " of " +
                       std::to_string(model.tets.rows()) + " tetrahedra inverted";
      return result;
    }
    if (s > in.initial_scale * options.max_scale_change || s < in.initial_scale / options.max_scale_change) {
      result.message = "diverged at level " + std::to_string(level + 1) + ": the scale went from " + std::to_string(s_rigid) +
                       " to " + std::to_string(s);
      return result;
    }
  }
  solver.Finish(X, s, &result.deformable, false);
  if (options.direct_assembly && !options.ceres_lm && !in.scale_fixed && !result.log.empty()) {
    // The scale confidence: the energy's curvature along s with x re-optimised (Schur
    // complement of the last Gauss-Newton system; the assembled system is half the GN Hessian,
    // so a change Δs raises E by κ Δs²), as the rise of a 1 % change relative to the energy.
    const double kappa = solver.scale_curvature();
    result.deformable.scale_curvature = kappa;
    const double e = result.log.back().total;
    result.deformable.scale_energy_rise_1pct = e > 0 ? kappa * std::pow(0.01 * s, 2) / e : 0.0;
  }
  const double data = result.deformable.e_point + lc * result.deformable.e_contour;
  std::string problem = solver.Acceptable(result.deformable, in.initial_scale);
  if (problem.empty() && data > 2.0 * reference_data + 1e-12) {
    problem = "the energy rose: the data terms end at " + std::to_string(data) + " against " +
              std::to_string(reference_data) + " after the rigid stage";
  }
  result.seconds_total = Since(t_start);
  if (!problem.empty()) {
    result.message = "registration failed: " + problem;
    return result;
  }
  result.ok = true;
  result.message = "registered: median point distance " + std::to_string(result.deformable.residuals.point_median_mm) +
                   " mm, contour median " + std::to_string(result.deformable.residuals.contour_median_px) + " px, s " +
                   std::to_string(s);
  progress.Report(1.0, "registered");
  return result;
}

}  // namespace resectar::reg
