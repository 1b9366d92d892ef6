#include "core/reg/terms.h"

#include <cmath>
#include <stdexcept>

#include <ceres/ceres.h>

#include "fem/stvk.h"

namespace resectar::reg {

namespace {

void SetBlocks(std::vector<int32_t>* sizes, std::size_t nodes) {
  sizes->assign(nodes, 3);
  sizes->push_back(1);  // s
}

Eigen::Vector3d Combine(const NodeCombination& c, double const* const* parameters) {
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < c.nodes.size(); ++k) p += c.weights[k] * Eigen::Map<const Eigen::Vector3d>(parameters[k]);
  return p;
}

class PointToPlane : public ceres::CostFunction {
 public:
  PointToPlane(NodeCombination c, const Eigen::Vector3d& n, const Eigen::Vector3d& q, double s0)
      : c_(std::move(c)), n_(n), q_(q), s0_(s0) {
    SetBlocks(mutable_parameter_block_sizes(), c_.nodes.size());
    set_num_residuals(1);
  }
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const double s = parameters[c_.nodes.size()][0];
    if (!(s > 0)) return false;
    const Eigen::Vector3d p = Combine(c_, parameters);
    residuals[0] = s0_ * n_.dot(p / s - q_);
    if (!jacobians) return true;
    for (std::size_t k = 0; k < c_.nodes.size(); ++k) {
      if (!jacobians[k]) continue;
      Eigen::Map<Eigen::RowVector3d> jk(jacobians[k]);
      jk = (s0_ * c_.weights[k] / s) * n_.transpose();
    }
    if (jacobians[c_.nodes.size()]) jacobians[c_.nodes.size()][0] = -s0_ * n_.dot(p) / (s * s);
    return true;
  }

 private:
  NodeCombination c_;
  Eigen::Vector3d n_, q_;
  double s0_;
};

class PointToPoint : public ceres::CostFunction {
 public:
  PointToPoint(NodeCombination c, const Eigen::Vector3d& q, double s0) : c_(std::move(c)), q_(q), s0_(s0) {
    SetBlocks(mutable_parameter_block_sizes(), c_.nodes.size());
    set_num_residuals(3);
  }
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const double s = parameters[c_.nodes.size()][0];
    if (!(s > 0)) return false;
    const Eigen::Vector3d p = Combine(c_, parameters);
    Eigen::Map<Eigen::Vector3d> r(residuals);
    r = s0_ * (p / s - q_);
    if (!jacobians) return true;
    for (std::size_t k = 0; k < c_.nodes.size(); ++k) {
      if (!jacobians[k]) continue;
      Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> jk(jacobians[k]);
      jk = (s0_ * c_.weights[k] / s) * Eigen::Matrix3d::Identity();
    }
    if (jacobians[c_.nodes.size()]) {
      Eigen::Map<Eigen::Vector3d> js(jacobians[c_.nodes.size()]);
      js = -s0_ * p / (s * s);
    }
    return true;
  }

 private:
  NodeCombination c_;
  Eigen::Vector3d q_;
  double s0_;
};

class Contour : public ceres::CostFunction {
 public:
  Contour(NodeCombination c, const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const Eigen::Vector2d& px)
      : c_(std::move(c)), R_(R), t_(t), c2_(px) {
    SetBlocks(mutable_parameter_block_sizes(), c_.nodes.size());
    set_num_residuals(2);
  }
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const double s = parameters[c_.nodes.size()][0];
    const Eigen::Vector3d v = R_ * Combine(c_, parameters) + s * t_;
    if (v.z() <= 1e-9) return false;  // behind the camera: Ceres treats the point as invalid
    residuals[0] = v.x() / v.z() - c2_.x();
    residuals[1] = v.y() / v.z() - c2_.y();
    if (!jacobians) return true;
    Eigen::Matrix<double, 2, 3> dpi;
    dpi << 1.0 / v.z(), 0.0, -v.x() / (v.z() * v.z()), 0.0, 1.0 / v.z(), -v.y() / (v.z() * v.z());
    const Eigen::Matrix<double, 2, 3> dpR = dpi * R_;
    for (std::size_t k = 0; k < c_.nodes.size(); ++k) {
      if (!jacobians[k]) continue;
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> jk(jacobians[k]);
      jk = c_.weights[k] * dpR;
    }
    if (jacobians[c_.nodes.size()]) {
      Eigen::Map<Eigen::Vector2d> js(jacobians[c_.nodes.size()]);
      js = dpi * t_;
    }
    return true;
  }

 private:
  NodeCombination c_;
  Eigen::Matrix3d R_;
  Eigen::Vector3d t_;
  Eigen::Vector2d c2_;
};

class StvkTet : public ceres::SizedCostFunction<6, 3, 3, 3, 3> {
 public:
  StvkTet(const fem::StvkModel& model, int t) : model_(model), t_(t) {}
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    Eigen::Matrix<double, 4, 3> x;
    for (int m = 0; m < 4; ++m) x.row(m) = Eigen::Map<const Eigen::RowVector3d>(parameters[m]);
    Eigen::Matrix<double, 6, 1> r;
    Eigen::Matrix<double, 6, 12> J;
    model_.TetResiduals(t_, x, &r, jacobians ? &J : nullptr);
    Eigen::Map<Eigen::Matrix<double, 6, 1>> out(residuals);
    out = r;
    if (!jacobians) return true;
    for (int m = 0; m < 4; ++m) {
      if (!jacobians[m]) continue;
      Eigen::Map<Eigen::Matrix<double, 6, 3, Eigen::RowMajor>> jm(jacobians[m]);
      jm = J.middleCols<3>(3 * m);
    }
    return true;
  }

 private:
  const fem::StvkModel& model_;
  int t_;
};

class PseudoL1 : public ceres::LossFunction {
 public:
  explicit PseudoL1(double epsilon) : eps_(epsilon), sqrt_eps_(std::sqrt(epsilon)) {}
  void Evaluate(double s, double rho[3]) const override {
    const double r = std::sqrt(s + eps_);
    rho[0] = 2.0 * (r - sqrt_eps_);
    rho[1] = 1.0 / r;
    rho[2] = -0.5 / (r * r * r);
  }

 private:
  double eps_, sqrt_eps_;
};

}  // namespace

namespace {
void CheckPointTerm(const NodeCombination& combination, double reference_scale) {
  if (combination.nodes.size() != combination.weights.size() || combination.nodes.empty()) {
    throw std::invalid_argument("point term: a surface point needs matching nodes and weights");
  }
  if (!(reference_scale > 0)) throw std::invalid_argument("point term: the reference scale must be positive");
}
}  // namespace

std::unique_ptr<ceres::CostFunction> PointToPlaneCost(const NodeCombination& combination, const Eigen::Vector3d& normal,
                                                      const Eigen::Vector3d& q, double reference_scale) {
  CheckPointTerm(combination, reference_scale);
  return std::make_unique<PointToPlane>(combination, normal, q, reference_scale);
}

std::unique_ptr<ceres::CostFunction> PointToPointCost(const NodeCombination& combination, const Eigen::Vector3d& q,
                                                      double reference_scale) {
  CheckPointTerm(combination, reference_scale);
  return std::make_unique<PointToPoint>(combination, q, reference_scale);
}

std::unique_ptr<ceres::CostFunction> ContourCost(const NodeCombination& combination, const Eigen::Matrix3d& R,
                                                 const Eigen::Vector3d& t, const Eigen::Vector2d& c) {
  if (combination.nodes.size() != combination.weights.size() || combination.nodes.empty()) {
    throw std::invalid_argument("contour term: a surface point needs matching nodes and weights");
  }
  return std::make_unique<Contour>(combination, R, t, c);
}

std::unique_ptr<ceres::CostFunction> StvkTetCost(const fem::StvkModel& model, int t) {
  if (t < 0 || t >= model.num_tets()) throw std::invalid_argument("internal term: tet index out of range");
  return std::make_unique<StvkTet>(model, t);
}

std::unique_ptr<ceres::LossFunction> PseudoL1Loss(double epsilon) {
  if (!(epsilon > 0)) throw std::invalid_argument("pseudo-L1 loss: epsilon must be positive");
  return std::make_unique<PseudoL1>(epsilon);
}

}  // namespace resectar::reg
