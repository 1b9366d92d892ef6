#include "fem/stvk.h"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <string>
#include <thread>

namespace resectar::fem {

namespace {

// Below this many tets one thread is faster than starting threads.
constexpr int kMinTetsPerThread = 4000;

inline Eigen::Matrix3d DeformationGradient(const Eigen::MatrixX3d& X, const Eigen::Vector4i& t,
                                           const Eigen::Matrix3d& Dm_inv) {
  Eigen::Matrix3d Ds;
  const Eigen::RowVector3d x0 = X.row(t[0]);
  Ds.col(0) = (X.row(t[1]) - x0).transpose();
  Ds.col(1) = (X.row(t[2]) - x0).transpose();
  Ds.col(2) = (X.row(t[3]) - x0).transpose();
  return Ds * Dm_inv;
}

inline Eigen::Matrix3d GreenStrain(const Eigen::Matrix3d& F) {
  return 0.5 * (F.transpose() * F - Eigen::Matrix3d::Identity());
}

inline double Density(const Eigen::Matrix3d& E, double lambda, double mu) {
  const double tr = E.trace();
  return mu * E.squaredNorm() + 0.5 * lambda * tr * tr;
}

inline Eigen::Matrix<double, 6, 1> StrainVector(const Eigen::Matrix3d& E) {
  Eigen::Matrix<double, 6, 1> e;
  e << E(0, 0), E(1, 1), E(2, 2), E(0, 1), E(0, 2), E(1, 2);
  return e;
}

}  // namespace

StvkModel::StvkModel(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T,
                     const Eigen::VectorXd& young, const Eigen::VectorXd& poisson)
    : num_nodes_(static_cast<int>(V.rows())), T_(T) {
  const auto nt = T.rows();
  if (nt == 0) throw std::invalid_argument("StVK model: no tetrahedra");
  if (!V.allFinite()) throw std::invalid_argument("StVK model: non-finite rest positions");
  if ((T.array() < 0).any() || (T.array() >= V.rows()).any()) {
    throw std::invalid_argument("StVK model: a tetrahedron refers to a node that does not exist");
  }
  auto material = [&](const Eigen::VectorXd& v, Eigen::Index t, const char* what) {
    if (v.size() == 1) return v[0];
    if (v.size() != nt) {
      throw std::invalid_argument(std::string("StVK model: ") + what + " needs 1 or #T values");
    }
    return v[t];
  };
  volume_.resize(nt);
  data_.resize(static_cast<std::size_t>(nt));
  for (Eigen::Index t = 0; t < nt; ++t) {
    const double E = material(young, t, "young"), nu = material(poisson, t, "poisson");
    if (!(E > 0.0) || !(nu > -1.0 && nu < 0.5)) {
      throw std::invalid_argument("StVK model: tet " + std::to_string(t) +
                                  " has an invalid material (E must be > 0, -1 < nu < 0.5)");
    }
    Eigen::Matrix3d Dm;
    const Eigen::RowVector3d x0 = V.row(T(t, 0));
    for (int k = 0; k < 3; ++k) Dm.col(k) = (V.row(T(t, k + 1)) - x0).transpose();
    const double vol = std::abs(Dm.determinant()) / 6.0;
    if (!(vol > 1e-12)) {
      throw std::invalid_argument("StVK model: tet " + std::to_string(t) +
                                  " has zero rest volume");
    }
    TetData& d = data_[t];
    d.lambda = LameLambda(E, nu);
    d.mu = LameMu(E, nu);
    d.Dm_inv = Dm.inverse();
    for (int k = 0; k < 3; ++k) d.grad.row(k + 1) = d.Dm_inv.row(k);
    d.grad.row(0) = -(d.grad.row(1) + d.grad.row(2) + d.grad.row(3));
    Eigen::Matrix<double, 6, 6> Q = Eigen::Matrix<double, 6, 6>::Zero();
    Q.topLeftCorner<3, 3>().setConstant(0.5 * d.lambda);
    Q.topLeftCorner<3, 3>().diagonal().array() += d.mu;
    Q.bottomRightCorner<3, 3>().diagonal().setConstant(2.0 * d.mu);
    const Eigen::LLT<Eigen::Matrix<double, 6, 6>> llt(Q);
    d.Lt = std::sqrt(vol) * Eigen::Matrix<double, 6, 6>(llt.matrixU());
    volume_[t] = vol;
  }
  // Hessian pattern: a 3×3 block for every pair of nodes sharing a tet.
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<std::size_t>(nt) * 144);
  for (Eigen::Index t = 0; t < nt; ++t) {
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b)
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) triplets.emplace_back(3 * T(t, a) + i, 3 * T(t, b) + j, 0.0);
  }
  hessian_pattern_.resize(num_dofs(), num_dofs());
  hessian_pattern_.setFromTriplets(triplets.begin(), triplets.end());
  hessian_pattern_.makeCompressed();
  hessian_slots_.resize(static_cast<std::size_t>(nt) * 144);
  const int* outer = hessian_pattern_.outerIndexPtr();
  const int* inner = hessian_pattern_.innerIndexPtr();
  for (Eigen::Index t = 0; t < nt; ++t) {
    for (int a = 0; a < 4; ++a)
      for (int j = 0; j < 3; ++j)
        for (int b = 0; b < 4; ++b)
          for (int i = 0; i < 3; ++i) {
            const int row = 3 * T(t, a) + j, col = 3 * T(t, b) + i;
            const int* begin = inner + outer[col];
            const int* end = inner + outer[col + 1];
            const int* pos = std::lower_bound(begin, end, row);
            hessian_slots_[t * 144 + (3 * a + j) * 12 + (3 * b + i)] = static_cast<int>(pos - inner);
          }
  }
}

template <typename Fn>
void StvkModel::ForEachTetChunk(const Fn& fn) const {
  const int nt = num_tets();
  int threads = num_threads_ > 0 ? num_threads_
                                 : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::max(1, std::min(threads, nt / kMinTetsPerThread));
  if (threads == 1) {
    fn(0, nt, 0);
    return;
  }
  std::vector<std::thread> pool;
  for (int k = 1; k < threads; ++k) {
    pool.emplace_back([&, k] { fn(nt * k / threads, nt * (k + 1) / threads, k); });
  }
  fn(0, nt / threads, 0);
  for (auto& th : pool) th.join();
}

double StvkModel::Energy(const Eigen::MatrixX3d& X, StvkStats* stats) const {
  return EnergyAndGradient(X, nullptr, stats);
}

Eigen::VectorXd StvkModel::TetEnergies(const Eigen::MatrixX3d& X) const {
  Eigen::VectorXd e(num_tets());
  ForEachTetChunk([&](int begin, int end, int) {
    for (int t = begin; t < end; ++t) {
      const TetData& d = data_[t];
      const Eigen::Matrix3d F = DeformationGradient(X, T_.row(t), d.Dm_inv);
      e[t] = volume_[t] * Density(GreenStrain(F), d.lambda, d.mu);
    }
  });
  return e;
}

double StvkModel::EnergyAndGradient(const Eigen::MatrixX3d& X, Eigen::VectorXd* gradient,
                                    StvkStats* stats) const {
  if (X.rows() != num_nodes_) throw std::invalid_argument("StVK model: X has the wrong node count");
  const int max_threads = std::max(1u, std::thread::hardware_concurrency()) + 1;
  std::vector<double> energy(max_threads + num_threads_, 0.0);
  std::vector<int> inverted(energy.size(), 0);
  std::vector<Eigen::VectorXd> grads(gradient ? energy.size() : 0);
  ForEachTetChunk([&](int begin, int end, int k) {
    Eigen::VectorXd* g = nullptr;
    if (gradient) {
      grads[k] = Eigen::VectorXd::Zero(num_dofs());
      g = &grads[k];
    }
    double sum = 0.0;
    for (int t = begin; t < end; ++t) {
      const TetData& d = data_[t];
      const Eigen::Matrix3d F = DeformationGradient(X, T_.row(t), d.Dm_inv);
      if (F.determinant() <= 0.0) ++inverted[k];
      const Eigen::Matrix3d E = GreenStrain(F);
      sum += volume_[t] * Density(E, d.lambda, d.mu);
      if (g) {
        const Eigen::Matrix3d S = 2.0 * d.mu * E + d.lambda * E.trace() * Eigen::Matrix3d::Identity();
        const Eigen::Matrix3d P = F * S;
        for (int a = 0; a < 4; ++a) {
          g->segment<3>(3 * T_(t, a)) += volume_[t] * P * d.grad.row(a).transpose();
        }
      }
    }
    energy[k] = sum;
  });
  double total = 0.0;
  int total_inverted = 0;
  for (std::size_t k = 0; k < energy.size(); ++k) {
    total += energy[k];
    total_inverted += inverted[k];
  }
  if (gradient) {
    *gradient = Eigen::VectorXd::Zero(num_dofs());
    for (const auto& g : grads) {
      if (g.size()) *gradient += g;
    }
  }
  if (stats) stats->num_inverted = total_inverted;
  return total;
}

void StvkModel::Hessian(const Eigen::MatrixX3d& X, Eigen::SparseMatrix<double>* hessian) const {
  if (X.rows() != num_nodes_) throw std::invalid_argument("StVK model: X has the wrong node count");
  *hessian = hessian_pattern_;
  double* values = hessian->valuePtr();
  std::fill(values, values + hessian->nonZeros(), 0.0);
  // Per-tet blocks are computed in parallel into a buffer, then scattered serially (tets share
  // entries).
  std::vector<double> blocks(static_cast<std::size_t>(num_tets()) * 144);
  ForEachTetChunk([&](int begin, int end, int) {
    for (int t = begin; t < end; ++t) {
      const TetData& d = data_[t];
      const Eigen::Matrix3d F = DeformationGradient(X, T_.row(t), d.Dm_inv);
      const Eigen::Matrix3d E = GreenStrain(F);
      const Eigen::Matrix3d S = 2.0 * d.mu * E + d.lambda * E.trace() * Eigen::Matrix3d::Identity();
      double* block = blocks.data() + static_cast<std::size_t>(t) * 144;
      // Closed form of d(P g_a)/dx_b for P = F S:
      //   H_ab = V [ (g_aᵀ S g_b) I + μ (g_a·g_b) F Fᵀ + μ (F g_b)(F g_a)ᵀ + λ (F g_a)(F g_b)ᵀ ].
      Eigen::Matrix<double, 3, 4> Fg;
      Eigen::Matrix<double, 3, 4> Sg;
      for (int a = 0; a < 4; ++a) {
        Fg.col(a) = F * d.grad.row(a).transpose();
        Sg.col(a) = S * d.grad.row(a).transpose();
      }
      const Eigen::Matrix3d FFt = F * F.transpose();
      const double vol = volume_[t];
      for (int a = 0; a < 4; ++a) {
        for (int b = 0; b < 4; ++b) {
          const double gSg = d.grad.row(a).dot(Sg.col(b));
          const double gg = d.grad.row(a).dot(d.grad.row(b));
          Eigen::Matrix3d Hab = d.mu * gg * FFt + d.mu * Fg.col(b) * Fg.col(a).transpose() +
                                d.lambda * Fg.col(a) * Fg.col(b).transpose();
          Hab.diagonal().array() += gSg;
          Hab *= vol;
          for (int j = 0; j < 3; ++j)
            for (int i = 0; i < 3; ++i) block[(3 * a + j) * 12 + (3 * b + i)] = Hab(j, i);
        }
      }
    }
  });
  const std::size_t n = blocks.size();
  for (std::size_t k = 0; k < n; ++k) values[hessian_slots_[k]] += blocks[k];
}

void StvkModel::TetResiduals(int t, const Eigen::Matrix<double, 4, 3>& x, Eigen::Matrix<double, 6, 1>* r,
                             Eigen::Matrix<double, 6, 12>* jacobian) const {
  if (t < 0 || t >= num_tets()) throw std::invalid_argument("StVK model: tet index out of range");
  const TetData& d = data_[t];
  Eigen::Matrix3d Ds;
  Ds.col(0) = (x.row(1) - x.row(0)).transpose();
  Ds.col(1) = (x.row(2) - x.row(0)).transpose();
  Ds.col(2) = (x.row(3) - x.row(0)).transpose();
  const Eigen::Matrix3d F = Ds * d.Dm_inv;
  if (r) *r = d.Lt * StrainVector(GreenStrain(F));
  if (!jacobian) return;
  Eigen::Matrix<double, 6, 12> de;
  for (int m = 0; m < 4; ++m) {
    const Eigen::Vector3d g = d.grad.row(m).transpose();
    for (int i = 0; i < 3; ++i) {
      const Eigen::Vector3d Fi = F.row(i).transpose();
      const Eigen::Matrix3d dE = 0.5 * (g * Fi.transpose() + Fi * g.transpose());
      de.col(3 * m + i) = StrainVector(dE);
    }
  }
  *jacobian = d.Lt * de;
}

void StvkModel::Residuals(const Eigen::MatrixX3d& X, Eigen::VectorXd* residuals,
                          Eigen::SparseMatrix<double, Eigen::RowMajor>* jacobian) const {
  if (X.rows() != num_nodes_) throw std::invalid_argument("StVK model: X has the wrong node count");
  const int nt = num_tets();
  if (residuals) residuals->resize(kResidualsPerTet * nt);
  int* inner = nullptr;
  double* values = nullptr;
  if (jacobian) {
    // Fixed pattern: row 6t+k has the 12 dofs of tet t, in increasing column order.
    jacobian->resize(kResidualsPerTet * nt, num_dofs());
    jacobian->resizeNonZeros(static_cast<Eigen::Index>(kResidualsPerTet) * nt * 12);
    int* outer = jacobian->outerIndexPtr();
    for (int r = 0; r <= kResidualsPerTet * nt; ++r) outer[r] = 12 * r;
    inner = jacobian->innerIndexPtr();
    values = jacobian->valuePtr();
  }
  ForEachTetChunk([&](int begin, int end, int) {
    for (int t = begin; t < end; ++t) {
      const TetData& d = data_[t];
      const Eigen::Matrix3d F = DeformationGradient(X, T_.row(t), d.Dm_inv);
      const Eigen::Matrix3d E = GreenStrain(F);
      if (residuals) residuals->segment<6>(kResidualsPerTet * t) = d.Lt * StrainVector(E);
      if (!jacobian) continue;
      std::array<int, 4> order = {0, 1, 2, 3};
      std::sort(order.begin(), order.end(), [&](int a, int b) { return T_(t, a) < T_(t, b); });
      Eigen::Matrix<double, 6, 12> de;  // d e / d x, columns in sorted dof order
      for (int m = 0; m < 4; ++m) {
        const int a = order[m];
        const Eigen::Vector3d g = d.grad.row(a).transpose();
        for (int i = 0; i < 3; ++i) {
          // dE_jk = ½ (g_j F_ik + F_ij g_k) for the perturbation of x_a along axis i.
          const Eigen::Vector3d Fi = F.row(i).transpose();
          Eigen::Matrix3d dE = 0.5 * (g * Fi.transpose() + Fi * g.transpose());
          de.col(3 * m + i) = StrainVector(dE);
        }
      }
      const Eigen::Matrix<double, 6, 12> J = d.Lt * de;
      for (int k = 0; k < kResidualsPerTet; ++k) {
        const std::size_t base = (static_cast<std::size_t>(kResidualsPerTet) * t + k) * 12;
        for (int m = 0; m < 4; ++m) {
          for (int i = 0; i < 3; ++i) {
            inner[base + 3 * m + i] = 3 * T_(t, order[m]) + i;
            values[base + 3 * m + i] = J(k, 3 * m + i);
          }
        }
      }
    }
  });
}

}  // namespace resectar::fem
