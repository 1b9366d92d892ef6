// Thin-plate-spline ESM/SCV region tracking (seed 001 §2.3); see roi_tracker.h.
#include "core/track/roi_tracker.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

namespace resectar::track {

namespace {

using Clock = std::chrono::steady_clock;

double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

cv::Mat ToGray(const cv::Mat& image) {
  if (image.empty()) throw std::invalid_argument("empty image");
  if (image.depth() != CV_8U) throw std::invalid_argument("images must be 8-bit");
  if (image.channels() == 1) return image;
  cv::Mat g;
  cv::cvtColor(image, g, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return g;
}

void CheckImage(const cv::Mat& image) {
  if (image.empty()) throw std::invalid_argument("empty image");
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3 && image.channels() != 4))
    throw std::invalid_argument("images must be 8-bit grey, BGR or BGRA");
}

// Bilinear sample of a CV_32FC3 image (grey, ∂x, ∂y) at (x, y); false outside.
inline bool Sample3(const cv::Mat& img, double x, double y, float out[3]) {
  if (!(x >= 0.0 && y >= 0.0 && x <= img.cols - 1.0 && y <= img.rows - 1.0)) return false;
  int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  if (x0 >= img.cols - 1) x0 = img.cols - 2;
  if (y0 >= img.rows - 1) y0 = img.rows - 2;
  const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
  const float w00 = (1 - ax) * (1 - ay), w01 = ax * (1 - ay), w10 = (1 - ax) * ay, w11 = ax * ay;
  const float* r0 = img.ptr<float>(y0) + 3 * x0;
  const float* r1 = img.ptr<float>(y0 + 1) + 3 * x0;
  for (int c = 0; c < 3; ++c) out[c] = w00 * r0[c] + w01 * r0[3 + c] + w10 * r1[c] + w11 * r1[3 + c];
  return true;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Thin-plate spline (§2.3.1).

double TpsKernel(double r) { return r > 0.0 ? r * r * std::log(r) : 0.0; }

ThinPlateSpline::ThinPlateSpline(std::vector<Eigen::Vector2d> control) : control_(std::move(control)) {
  const int n = size();
  if (n < 3) throw std::invalid_argument("a thin-plate spline needs at least 3 control points");
  // The interpolant does not change under a similarity of the plane (the r²·log s part of a scaled
  // kernel is annihilated by the side conditions), so K is built in centred, unit-spread
  // coordinates for its conditioning.
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& c : control_) mean += c;
  mean /= n;
  double spread = 0.0;
  for (const auto& c : control_) spread += (c - mean).squaredNorm();
  spread = std::sqrt(spread / n);
  if (!(spread > 0.0)) throw std::invalid_argument("thin-plate spline control points coincide");
  origin_ = mean;
  scale_ = 1.0 / spread;
  Eigen::MatrixXd K = Eigen::MatrixXd::Zero(n + 3, n + 3);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d ci = (control_[i] - origin_) * scale_;
    for (int j = 0; j < n; ++j) K(i, j) = TpsKernel((ci - (control_[j] - origin_) * scale_).norm());
    K(i, n) = 1.0;
    K(i, n + 1) = ci.x();
    K(i, n + 2) = ci.y();
    K(n, i) = 1.0;
    K(n + 1, i) = ci.x();
    K(n + 2, i) = ci.y();
  }
  Eigen::FullPivLU<Eigen::MatrixXd> lu(K);
  lu.setThreshold(1e-10);
  if (!lu.isInvertible())
    throw std::invalid_argument("thin-plate spline control points are collinear (the affine part is undetermined)");
  const Eigen::MatrixXd kinv = lu.inverse();
  kstar_ = kinv.leftCols(n);
  // Bending energy in the original pixels: the normalised energy is scale-free, h enters it
  // through differences, so only the 1/scale² of h's normalisation remains.
  bending_ = kinv.topLeftCorner(n, n) * (scale_ * scale_);
  bending_ = 0.5 * (bending_ + bending_.transpose());
}

Eigen::RowVectorXd ThinPlateSpline::Basis(const Eigen::Vector2d& x) const {
  const int n = size();
  const Eigen::Vector2d xn = (x - origin_) * scale_;
  Eigen::RowVectorXd m(n + 3);
  for (int i = 0; i < n; ++i) m(i) = TpsKernel((xn - (control_[i] - origin_) * scale_).norm());
  m(n) = 1.0;
  m(n + 1) = xn.x();
  m(n + 2) = xn.y();
  return m * kstar_;
}

void ThinPlateSpline::BasisGradient(const Eigen::Vector2d& x, Eigen::RowVectorXd* bx, Eigen::RowVectorXd* by) const {
  const int n = size();
  const Eigen::Vector2d xn = (x - origin_) * scale_;
  Eigen::RowVectorXd mx = Eigen::RowVectorXd::Zero(n + 3), my = Eigen::RowVectorXd::Zero(n + 3);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d d = xn - (control_[i] - origin_) * scale_;
    const double r = d.norm();
    if (r <= 0.0) continue;  // dU/dr = r(2 log r + 1) → 0
    const double f = 2.0 * std::log(r) + 1.0;
    mx(i) = d.x() * f;
    my(i) = d.y() * f;
  }
  mx(n + 1) = 1.0;
  my(n + 2) = 1.0;
  *bx = (mx * kstar_) * scale_;
  *by = (my * kstar_) * scale_;
}

Eigen::Vector2d ThinPlateSpline::Warp(const Eigen::Vector2d& x, const Eigen::MatrixX2d& h) const {
  const Eigen::RowVectorXd b = Basis(x);
  return Eigen::Vector2d(b * h.col(0), b * h.col(1));
}

double ThinPlateSpline::BendingEnergy(const Eigen::MatrixX2d& h) const {
  return h.col(0).dot(bending_ * h.col(0)) + h.col(1).dot(bending_ * h.col(1));
}

double NonAffineRms(const std::vector<Eigen::Vector2d>& c, const Eigen::MatrixX2d& h) {
  const int n = static_cast<int>(c.size());
  if (n < 4 || h.rows() != n) return 0.0;
  Eigen::MatrixXd A(n, 3);
  for (int i = 0; i < n; ++i) A.row(i) << c[i].x(), c[i].y(), 1.0;
  const Eigen::MatrixXd X = A.colPivHouseholderQr().solve(Eigen::MatrixXd(h));
  const Eigen::MatrixXd r = A * X - Eigen::MatrixXd(h);
  return std::sqrt(r.squaredNorm() / n);
}

bool IsSquareGridCount(int n) {
  const int k = static_cast<int>(std::lround(std::sqrt(static_cast<double>(std::max(n, 0)))));
  return k * k == n && k >= 2 && k <= 6;
}

std::vector<Eigen::Vector2d> GridControlPoints(const Eigen::Vector2d& center, double size, int n) {
  const int k = static_cast<int>(std::lround(std::sqrt(static_cast<double>(n))));
  if (!IsSquareGridCount(n))
    throw std::invalid_argument("control points must be 4, 9, 16, 25 or 36 (a square grid), not " + std::to_string(n));
  std::vector<Eigen::Vector2d> c;
  const double inset = size / 8.0, span = size - 2.0 * inset;
  const Eigen::Vector2d origin = center - Eigen::Vector2d::Constant(size / 2.0 - inset);
  for (int j = 0; j < k; ++j)
    for (int i = 0; i < k; ++i) c.push_back(origin + Eigen::Vector2d(span * i / (k - 1), span * j / (k - 1)));
  return c;
}

// ---------------------------------------------------------------------------------------------
// Options.

bool RoiTrackerOptions::Check(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (size < 16 || size > 512) return fail("size must be 16–512 px");
  if (!IsSquareGridCount(control_points)) return fail("control points must be 4, 9, 16, 25 or 36");
  if (levels < 1 || levels > 5) return fail("levels must be 1–5");
  if (max_iterations < 1 || max_iterations > 500) return fail("max iterations must be 1–500");
  if (!(tolerance_px > 0.0)) return fail("tolerance must be > 0 px");
  if (scv_bins < 4 || scv_bins > 256) return fail("SCV bins must be 4–256");
  if (similarity != Similarity::kSsd && similarity != Similarity::kScv && similarity != Similarity::kReverseScv)
    return fail("unknown similarity");
  if (!(bending_weight >= 0.0) || !(huber >= 0.0)) return fail("bending weight and Huber threshold must be ≥ 0");
  if (!(saturation > 0.0 && saturation <= 256.0)) return fail("saturation must be in (0, 256]");
  if (!(lost_residual > 0.0)) return fail("lost residual must be > 0");
  if (!(min_valid > 0.0 && min_valid <= 1.0)) return fail("min valid must be in (0, 1]");
  return true;
}

const char* ToString(RoiTrackerOptions::Similarity s) {
  switch (s) {
    case RoiTrackerOptions::Similarity::kSsd: return "ssd";
    case RoiTrackerOptions::Similarity::kScv: return "scv";
    case RoiTrackerOptions::Similarity::kReverseScv: return "reverse-scv";
  }
  return "?";
}

const char* ToString(RoiStatus s) {
  switch (s) {
    case RoiStatus::kTracked: return "tracked";
    case RoiStatus::kRecovered: return "recovered";
    case RoiStatus::kLost: return "lost";
  }
  return "?";
}

// ---------------------------------------------------------------------------------------------
// The tracker.

struct RoiTracker::Impl {
  using Sim = RoiTrackerOptions::Similarity;
  using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  struct Level {
    int step = 1;                // level-0 pixels per level pixel
    int side = 0;                // template grid side
    RowMatrix B, Bx, By;         // q × n: basis and its x / y derivatives at the grid points
    Eigen::VectorXf T;           // template grey levels (NaN: saturated or unseen)
    double stiffness = 0.0;      // Σ |∇T|² [grey² per level-0 px²]
    // The template's seen pixels (index into the grid), their grey levels, gradients (per
    // level-0 px) and SCV bins.
    std::vector<int> index;
    std::vector<double> tval, tgx, tgy, tfrac;
    std::vector<int> tbin;
    double t_std = 1.0;          // the template's standard deviation
  };

  // Per-level work buffers, allocated once (an Align is one thread's at a time).
  struct Scratch {  // per template pixel of Level::index
    RowMatrix J;
    std::vector<double> Iw, gu, gv, tcu, tcv, r, rs;
    std::vector<char> valid;
    void Resize(int q, int n) {
      J.resize(q, 2 * n);
      for (auto* v : {&Iw, &gu, &gv, &tcu, &tcv, &r, &rs}) v->assign(q, 0.0);
      valid.assign(q, 0);
      rs.assign(q, 0.0);
    }
  };
  mutable std::vector<Scratch> scratch;

  RoiTrackerOptions options;
  ThinPlateSpline spline;
  Eigen::MatrixX2d h_ref, h, velocity;
  std::vector<Eigen::Vector2d> corners;  // the region's corners and edge midpoints (reference grid)
  std::vector<Level> levels;             // finest first
  // Re-detection database: ORB of the reference region, positions in the reference image.
  std::vector<cv::Point2f> db_points;
  cv::Mat db_descriptors;

  Impl(const RoiTrackerOptions& o, std::vector<Eigen::Vector2d> c) : options(o), spline(std::move(c)) {}

  // The pyramid of the window of `image` (grey or BGR) around the region under h, each level as
  // (grey, ∂x, ∂y) in CV_32FC3 (central differences, per level pixel); `offset` receives the
  // window's top-left. Only the window is converted: the frame's other pixels are never touched.
  void Window(const cv::Mat& image, const Eigen::MatrixX2d& hw, std::vector<cv::Mat>* pyramid, Eigen::Vector2d* offset) const {
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const auto& p : corners) {
      const Eigen::Vector2d q = spline.Warp(p, hw);
      x0 = std::min(x0, q.x()), y0 = std::min(y0, q.y()), x1 = std::max(x1, q.x()), y1 = std::max(y1, q.y());
    }
    // Room for the motion the coarsest level can still catch (a quarter of the region beyond
    // the prediction, 16 px at least).
    const double margin = 0.25 * options.size + 16.0;
    pyramid->clear();
    *offset = Eigen::Vector2d::Zero();
    if (!std::isfinite(x0 + y0 + x1 + y1) || x1 - x0 > 8.0 * options.size || y1 - y0 > 8.0 * options.size) return;
    cv::Rect r(static_cast<int>(std::floor(x0 - margin)), static_cast<int>(std::floor(y0 - margin)), 0, 0);
    r.width = static_cast<int>(std::ceil(x1 + margin)) - r.x + 1;
    r.height = static_cast<int>(std::ceil(y1 + margin)) - r.y + 1;
    r &= cv::Rect(0, 0, image.cols, image.rows);
    if (r.width < 8 || r.height < 8) return;
    cv::Mat g = image(r), f;
    if (g.channels() != 1) {
      cv::Mat gg;
      cv::cvtColor(g, gg, g.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
      g = gg;
    }
    g.convertTo(f, CV_32F);
    // A slight blur before sampling: bilinear interpolation smooths by an amount that changes with
    // the sub-pixel phase, which the template (sampled on whole pixels) does not share.
    if (options.presmooth > 0.0) cv::GaussianBlur(f, f, cv::Size(), options.presmooth);
    if (options.shading_sigma > 0.0) {
      // The scope's light moves with the camera, so the shading across the region changes with
      // every move, which no global grey-level map (SCV) absorbs: the large-scale brightness is
      // divided out, leaving the tissue's texture at a common mean of 128.
      // (Two box filters of the same variance as the Gaussian: O(1) per pixel whatever σ.)
      cv::Mat low;
      const int w = 2 * static_cast<int>(std::lround(0.5 * std::sqrt(6.0 * options.shading_sigma * options.shading_sigma + 1.0))) + 1;
      cv::blur(f, low, cv::Size(w, w), cv::Point(-1, -1), cv::BORDER_REFLECT);
      cv::blur(low, low, cv::Size(w, w), cv::Point(-1, -1), cv::BORDER_REFLECT);
      cv::divide(f, low + 1.0f, f, 128.0);
      cv::min(f, 255.0f, f);  // keeps clear of the saturation test
    }
    std::vector<cv::Mat> grey;
    cv::buildPyramid(f, grey, static_cast<int>(levels.size()) - 1);
    for (const cv::Mat& lv : grey) {
      cv::Mat gx, gy, out;
      cv::Sobel(lv, gx, CV_32F, 1, 0, 1, 0.5, 0.0, cv::BORDER_REPLICATE);
      cv::Sobel(lv, gy, CV_32F, 0, 1, 1, 0.5, 0.0, cv::BORDER_REPLICATE);
      cv::merge(std::vector<cv::Mat>{lv, gx, gy}, out);
      pyramid->push_back(out);
    }
    *offset = Eigen::Vector2d(r.x, r.y);
  }

  // The template of every level from `reference` seen through h_ref.
  void BuildTemplates(const cv::Mat& gray) {
    std::vector<cv::Mat> pyr;
    Eigen::Vector2d off;
    Window(gray, h_ref, &pyr, &off);
    if (pyr.empty()) throw std::invalid_argument("the region does not lie inside the reference image");
    for (size_t l = 0; l < levels.size(); ++l) {
      Level& L = levels[l];
      const int q = L.side * L.side;
      const Eigen::MatrixXd P = L.B * h_ref;
      L.T.resize(q);
      int seen = 0;
      for (int j = 0; j < q; ++j) {
        float v = 0.0f;
        const double u = (P(j, 0) - off.x() + 0.5) / L.step - 0.5, w = (P(j, 1) - off.y() + 0.5) / L.step - 0.5;
        float s3[3];
        if (Sample3(pyr[l], u, w, s3) && (v = s3[0]) < options.saturation) {
          L.T(j) = v;
          ++seen;
        } else {
          L.T(j) = std::numeric_limits<float>::quiet_NaN();
        }
      }
      if (seen < options.min_valid * q)
        throw std::invalid_argument("the region does not lie inside the reference image (or is saturated)");
      double sum = 0, sum2 = 0, stiff = 0;
      int cnt = 0;
      L.index.clear(), L.tval.clear(), L.tgx.clear(), L.tgy.clear(), L.tbin.clear(), L.tfrac.clear();
      auto at = [&](int x, int y) { return L.T(y * L.side + x); };
      // Central differences on the grid, one-sided beside the border or an unseen pixel.
      auto diff = [&](int x, int y, int dx, int dy) {
        const bool has_p = x + dx < L.side && y + dy < L.side && !std::isnan(at(x + dx, y + dy));
        const bool has_m = x - dx >= 0 && y - dy >= 0 && !std::isnan(at(x - dx, y - dy));
        if (has_p && has_m) return 0.5 * (at(x + dx, y + dy) - at(x - dx, y - dy));
        if (has_p) return static_cast<double>(at(x + dx, y + dy) - at(x, y));
        if (has_m) return static_cast<double>(at(x, y) - at(x - dx, y - dy));
        return 0.0;
      };
      const int bins = options.scv_bins;
      for (int y = 0; y < L.side; ++y)
        for (int x = 0; x < L.side; ++x) {
          const float t = at(x, y);
          if (std::isnan(t)) continue;
          sum += t, sum2 += t * t, ++cnt;
          if (l == 0 && options.finest_checkerboard && ((x + y) & 1)) continue;
          const double gx = diff(x, y, 1, 0) / L.step, gy = diff(x, y, 0, 1) / L.step;
          stiff += gx * gx + gy * gy;
          L.index.push_back(y * L.side + x);
          L.tval.push_back(t);
          L.tgx.push_back(gx);
          L.tgy.push_back(gy);
          const double tb = std::clamp(t * bins / 256.0 - 0.5, 0.0, bins - 1.0);
          const int b0 = std::min(static_cast<int>(tb), bins - 2);
          L.tbin.push_back(b0);
          L.tfrac.push_back(tb - b0);
        }
      L.stiffness = stiff;
      L.t_std = std::max(1.0, std::sqrt(std::max(0.0, sum2 / cnt - (sum / cnt) * (sum / cnt))));
      scratch[l].Resize(static_cast<int>(L.index.size()), spline.size());
    }
  }

  // ESM at one level from h (updated in place). Returns the finest-level bookkeeping in `frame`.
  // One pass per iteration computes each template pixel's warped position, the warp's local
  // Jacobian, and the current image's grey level and gradient there; SCV's map follows, then
  // the residuals and the weighted Jacobian rows. Written out by pixel (not as Eigen products
  // over the q × n basis) because the basis is tall and thin: packing it for GEMM cost more
  // than the arithmetic.
  void EsmLevel(const Level& L, const cv::Mat& img, const Eigen::Vector2d& off, Eigen::MatrixX2d* hh, RoiFrame* frame) const {
    const int n = spline.size();
    const int nt = static_cast<int>(L.index.size());
    const double inv_step = 1.0 / L.step;
    Scratch& S = scratch[&L - levels.data()];
    const double mu = options.bending_weight * L.stiffness * options.size * options.size;
    const Eigen::MatrixXd& A = spline.bending_matrix();
    const int bins = options.scv_bins;
    const Sim sim = options.similarity;
    std::vector<double> sw(bins), si(bins), g(bins, 0.0);
    std::vector<float> absr;
    absr.reserve(nt / 3 + 1);
    frame->converged = false;
    frame->iterations = 0;
    for (int it = 0; it < options.max_iterations; ++it) {
      const double* hx = hh->col(0).data();
      const double* hy = hh->col(1).data();
      int nvalid = 0;
      for (int k = 0; k < nt; ++k) {
        const int j = L.index[k];
        S.valid[k] = 0;
        const double* b = L.B.row(j).data();
        double px = 0, py = 0;
        for (int i = 0; i < n; ++i) px += b[i] * hx[i], py += b[i] * hy[i];
        const double u = (px - off.x() + 0.5) * inv_step - 0.5, v = (py - off.y() + 0.5) * inv_step - 0.5;
        float s3[3];
        if (!Sample3(img, u, v, s3) || s3[0] >= options.saturation) continue;
        // ∇T on the template grid carried into the current image: (∂w/∂x)⁻ᵀ ∇T.
        const double* bx = L.Bx.row(j).data();
        const double* by = L.By.row(j).data();
        double a = 0, bb = 0, c = 0, d = 0;  // [∂wx/∂x ∂wx/∂y; ∂wy/∂x ∂wy/∂y]
        for (int i = 0; i < n; ++i) a += bx[i] * hx[i], bb += by[i] * hx[i], c += bx[i] * hy[i], d += by[i] * hy[i];
        const double det = a * d - bb * c, tx = L.tgx[k], ty = L.tgy[k];
        if (std::abs(det) > 1e-6) {
          S.tcu[k] = (d * tx - c * ty) / det;
          S.tcv[k] = (-bb * tx + a * ty) / det;
        } else {
          S.tcu[k] = tx, S.tcv[k] = ty;
        }
        S.Iw[k] = s3[0];
        S.gu[k] = s3[1] * inv_step;
        S.gv[k] = s3[2] * inv_step;
        S.valid[k] = 1;
        ++nvalid;
      }
      frame->valid = static_cast<double>(nvalid) / (L.side * L.side);
      if (nvalid < std::max(12, static_cast<int>(0.25 * L.side * L.side))) return;
      // SCV (eq. 2.6) or its reverse: the conditional mean of one image's grey levels given the
      // other's, soft-binned. Kept as an offset from the identity, g(v) = v + o(v) with o piecewise
      // linear over the bins: a map made of raw bin means would differ from the identity wherever a
      // bin's values are not centred in it, and that difference, patterned like the texture, biased
      // the optimum by 0.3–0.5 px on an 80 px region.
      auto bin = [&](double v, int* b0, double* a) {
        const double t = std::clamp(v * bins / 256.0 - 0.5, 0.0, bins - 1.0);
        *b0 = std::min(static_cast<int>(t), bins - 2);
        *a = t - *b0;
      };
      if (sim != Sim::kSsd) {
        std::fill(sw.begin(), sw.end(), 0.0);
        std::fill(si.begin(), si.end(), 0.0);
        for (int k = 0; k < nt; ++k) {
          if (!S.valid[k]) continue;
          int b0;
          double a;
          double diff;
          if (sim == Sim::kScv) {
            b0 = L.tbin[k], a = L.tfrac[k], diff = S.Iw[k] - L.tval[k];
          } else {
            bin(S.Iw[k], &b0, &a);
            diff = L.tval[k] - S.Iw[k];
          }
          sw[b0] += 1 - a, si[b0] += (1 - a) * diff;
          sw[b0 + 1] += a, si[b0 + 1] += a * diff;
        }
        // Bins with too few pixels take the straight line between their neighbours' offsets, and
        // the end offsets continue flat.
        int last = -1;
        for (int b = 0; b < bins; ++b) {
          if (sw[b] < 0.5) continue;
          g[b] = si[b] / sw[b];
          if (last < 0) {
            for (int k = 0; k < b; ++k) g[k] = g[b];
          } else {
            for (int k = last + 1; k < b; ++k) g[k] = g[last] + (g[b] - g[last]) * (k - last) / (b - last);
          }
          last = b;
        }
        if (last < 0) return;
        for (int k = last + 1; k < bins; ++k) g[k] = g[last];
      }
      // Residuals and the ESM gradient (J_I + J_T)/2.
      absr.clear();
      double ssum = 0, ssum2 = 0;
      for (int k = 0; k < nt; ++k) {
        if (!S.valid[k]) continue;
        double t = L.tval[k], ts = 1.0, iw = S.Iw[k], is = 1.0;
        if (sim == Sim::kScv) {
          const int b0 = L.tbin[k];
          const double a = L.tfrac[k];
          t += (1 - a) * g[b0] + a * g[b0 + 1];
          ts += (g[b0 + 1] - g[b0]) * bins / 256.0;
        } else if (sim == Sim::kReverseScv) {
          int b0;
          double a;
          bin(iw, &b0, &a);
          iw += (1 - a) * g[b0] + a * g[b0 + 1];
          is += (g[b0 + 1] - g[b0]) * bins / 256.0;
        }
        S.r[k] = iw - t;
        if (k % 3 == 0) absr.push_back(static_cast<float>(std::abs(S.r[k])));
        ssum += t, ssum2 += t * t;
        S.gu[k] = 0.5 * (is * S.gu[k] + ts * S.tcu[k]);
        S.gv[k] = 0.5 * (is * S.gv[k] + ts * S.tcv[k]);
      }
      if (absr.empty()) return;
      const int m = static_cast<int>(absr.size());
      std::nth_element(absr.begin(), absr.begin() + m / 2, absr.end());
      const double sigma = std::max(0.5, 1.4826 * absr[m / 2]);
      const double mean = ssum / nvalid;
      const double tstd = std::max(1.0, std::sqrt(std::max(0.0, ssum2 / nvalid - mean * mean)));
      frame->residual = sigma / tstd;
      const double huber = options.huber * sigma;
      // The weighted Jacobian rows √w·(g_u·b_j, g_v·b_j) and residuals √w·r_j; H = JᵀJ as a
      // rank update (its lower triangle, which the LDLT reads).
      for (int k = 0; k < nt; ++k) {
        double* row = S.J.row(k).data();
        if (!S.valid[k]) {
          std::fill(row, row + 2 * n, 0.0);
          S.rs[k] = 0.0;
          continue;
        }
        const double r = S.r[k];
        const double w = (huber > 0.0 && std::abs(r) > huber) ? std::sqrt(huber / std::abs(r)) : 1.0;
        const double* b = L.B.row(L.index[k]).data();
        const double a = w * S.gu[k], c = w * S.gv[k];
        for (int i = 0; i < n; ++i) row[i] = a * b[i], row[n + i] = c * b[i];
        S.rs[k] = w * r;
      }
      Eigen::MatrixXd H = Eigen::MatrixXd::Zero(2 * n, 2 * n);
      H.selfadjointView<Eigen::Lower>().rankUpdate(S.J.transpose());
      Eigen::VectorXd rhs = S.J.transpose() * Eigen::Map<const Eigen::VectorXd>(S.rs.data(), nt);
      if (mu > 0.0) {
        H.topLeftCorner(n, n) += mu * A;
        H.bottomRightCorner(n, n) += mu * A;
        rhs.head(n) += mu * A * hh->col(0);
        rhs.tail(n) += mu * A * hh->col(1);
      }
      H.diagonal().array() += 1e-9 * (H.diagonal().maxCoeff() + 1.0);
      const Eigen::VectorXd delta = -H.ldlt().solve(rhs);
      if (!delta.allFinite()) return;
      hh->col(0) += delta.head(n);
      hh->col(1) += delta.tail(n);
      frame->iterations = it + 1;
      if (delta.norm() < options.tolerance_px) {
        frame->converged = true;
        break;
      }
    }
  }

  RoiFrame Align(const cv::Mat& gray, const Eigen::MatrixX2d& h0) const {
    const auto t0 = Clock::now();
    RoiFrame f;
    f.h = h0;
    std::vector<cv::Mat> pyr;
    Eigen::Vector2d off;
    Window(gray, h0, &pyr, &off);
    if (!pyr.empty()) {
      for (int l = static_cast<int>(levels.size()) - 1; l >= 0; --l) EsmLevel(levels[l], pyr[l], off, &f.h, &f);
    }
    std::vector<Eigen::Vector2d> ref(h_ref.rows());
    for (int i = 0; i < h_ref.rows(); ++i) ref[i] = h_ref.row(i).transpose();
    f.non_affine_px = NonAffineRms(ref, f.h);
    const bool ok = !pyr.empty() && f.h.allFinite() && f.valid >= options.min_valid &&
                    f.residual <= options.lost_residual && f.non_affine_px < 0.25 * options.size;
    f.status = ok ? RoiStatus::kTracked : RoiStatus::kLost;
    f.ms = Ms(t0, Clock::now());
    return f;
  }

  void BuildDatabase(const cv::Mat& gray) {
    cv::Mat mask = cv::Mat::zeros(gray.size(), CV_8U);
    std::vector<cv::Point> poly;
    for (const auto& p : corners) {
      const Eigen::Vector2d q = spline.Warp(p, h_ref);
      poly.emplace_back(static_cast<int>(std::lround(q.x())), static_cast<int>(std::lround(q.y())));
    }
    std::vector<cv::Point> hull;
    cv::convexHull(poly, hull);
    cv::fillConvexPoly(mask, hull, cv::Scalar(255));
    // The region and as much again around it (the tissue around moves with it, and 80 px of
    // tissue holds only some 20 corners); a low FAST threshold, for low-contrast tissue.
    cv::Mat context;
    cv::dilate(mask, context, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(options.size + 1, options.size + 1)));
    auto orb = cv::ORB::create(500, 1.2f, 4, 15, 0, 2, cv::ORB::HARRIS_SCORE, 15, 7);
    std::vector<cv::KeyPoint> kps;
    orb->detectAndCompute(gray, context, kps, db_descriptors);
    for (const auto& k : kps) db_points.push_back(k.pt);
  }

  // Control points from ORB matches of the reference region in `gray` (RANSAC homography);
  // false when too few agree.
  bool Redetect(const cv::Mat& gray, Eigen::MatrixX2d* h0) const {
    if (db_points.size() < 12) return false;
    auto orb = cv::ORB::create(3000, 1.2f, 4, 15, 0, 2, cv::ORB::HARRIS_SCORE, 15, 7);
    std::vector<cv::KeyPoint> kps;
    cv::Mat desc;
    orb->detectAndCompute(gray, cv::noArray(), kps, desc);
    if (kps.size() < 12) return false;
    cv::BFMatcher matcher(cv::NORM_HAMMING);
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(db_descriptors, desc, knn, 2);
    std::vector<cv::Point2f> a, b;
    for (const auto& m : knn)
      if (m.size() == 2 && m[0].distance < 0.8f * m[1].distance) {
        a.push_back(db_points[m[0].queryIdx]);
        b.push_back(kps[m[0].trainIdx].pt);
      }
    if (a.size() < 12) return false;
    std::vector<unsigned char> inl;
    const cv::Mat H = cv::findHomography(a, b, cv::RANSAC, 3.0, inl, 2000, 0.995);
    if (H.empty() || cv::countNonZero(inl) < 10) return false;  // the ESM check that follows decides
    std::vector<cv::Point2f> src, dst;
    for (int i = 0; i < h_ref.rows(); ++i) src.emplace_back(static_cast<float>(h_ref(i, 0)), static_cast<float>(h_ref(i, 1)));
    cv::perspectiveTransform(src, dst, H);
    h0->resize(h_ref.rows(), 2);
    for (int i = 0; i < h_ref.rows(); ++i) (*h0)(i, 0) = dst[i].x, (*h0)(i, 1) = dst[i].y;
    return h0->allFinite();
  }
};

RoiTracker::RoiTracker(const cv::Mat& reference, const Eigen::Vector2d& center, const RoiTrackerOptions& options,
                       const Eigen::MatrixX2d* h_ref) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("ROI tracker: " + why);
  const cv::Mat gray = ToGray(reference);
  const double half = options.size / 2.0;
  if (center.x() - half < 0 || center.y() - half < 0 || center.x() + half > gray.cols - 1 ||
      center.y() + half > gray.rows - 1)
    throw std::invalid_argument("the " + std::to_string(options.size) + " px region around (" +
                                std::to_string(center.x()) + ", " + std::to_string(center.y()) +
                                ") does not lie inside the " + std::to_string(gray.cols) + "×" +
                                std::to_string(gray.rows) + " image");
  impl_ = std::make_unique<Impl>(options, GridControlPoints(center, options.size, options.control_points));
  Impl& m = *impl_;
  const int n = m.spline.size();
  m.h_ref.resize(n, 2);
  if (h_ref) {
    if (h_ref->rows() != n || !h_ref->allFinite()) throw std::invalid_argument("h_ref has the wrong size or is not finite");
    m.h_ref = *h_ref;
  } else {
    for (int i = 0; i < n; ++i) m.h_ref.row(i) = m.spline.control()[i].transpose();
  }
  m.h = m.h_ref;
  m.velocity = Eigen::MatrixX2d::Zero(n, 2);
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i < 3; ++i) m.corners.push_back(center + Eigen::Vector2d((i - 1) * half, (j - 1) * half));
  for (int l = 0; l < options.levels; ++l) {
    Impl::Level L;
    L.step = 1 << l;
    L.side = options.size / L.step;
    if (L.side < 12) break;
    const int q = L.side * L.side;
    const Eigen::Vector2d grid_origin(std::round(center.x() - 0.5 * (L.side - 1) * L.step),
                                      std::round(center.y() - 0.5 * (L.side - 1) * L.step));
    L.B.resize(q, n);
    L.Bx.resize(q, n);
    L.By.resize(q, n);
    Eigen::RowVectorXd bx, by;
    for (int y = 0; y < L.side; ++y)
      for (int x = 0; x < L.side; ++x) {
        // Whole pixels at level 0: the template is then the reference's own grey levels, not
        // their bilinear blend (which the current image, sampled at any phase, does not share).
        const Eigen::Vector2d p = grid_origin + Eigen::Vector2d(x * L.step, y * L.step);
        const int j = y * L.side + x;
        L.B.row(j) = m.spline.Basis(p);
        m.spline.BasisGradient(p, &bx, &by);
        L.Bx.row(j) = bx;
        L.By.row(j) = by;
      }
    m.levels.push_back(std::move(L));
    m.scratch.emplace_back();
  }
  m.BuildTemplates(gray);
  if (options.redetect) m.BuildDatabase(gray);
}

RoiTracker::~RoiTracker() = default;
RoiTracker::RoiTracker(RoiTracker&&) noexcept = default;
RoiTracker& RoiTracker::operator=(RoiTracker&&) noexcept = default;

RoiFrame RoiTracker::Align(const cv::Mat& image, const Eigen::MatrixX2d& h0) const {
  CheckImage(image);
  return impl_->Align(image, h0);
}

RoiFrame RoiTracker::Track(const cv::Mat& image) {
  Impl& m = *impl_;
  const auto t0 = Clock::now();
  CheckImage(image);
  const cv::Mat& gray = image;  // Align converts only its window
  RoiFrame f = m.Align(gray, m.options.predict ? Eigen::MatrixX2d(m.h + m.velocity) : m.h);
  if (f.status == RoiStatus::kLost && m.options.predict && m.velocity.norm() > 0.5) {
    RoiFrame g = m.Align(gray, m.h);  // the prediction may have been the mistake
    if (g.status != RoiStatus::kLost) f = g;
  }
  bool recovered = false;
  if (f.status == RoiStatus::kLost && m.options.redetect) {
    Eigen::MatrixX2d h0;
    if (m.Redetect(ToGray(image), &h0)) {
      RoiFrame g = m.Align(gray, h0);
      if (g.status != RoiStatus::kLost) {
        f = g;
        f.status = RoiStatus::kRecovered;
        recovered = true;
      }
    }
  }
  if (f.status != RoiStatus::kLost) {
    m.velocity = recovered ? Eigen::MatrixX2d::Zero(m.h.rows(), 2) : Eigen::MatrixX2d(f.h - m.h);
    m.h = f.h;
  } else {
    m.velocity.setZero();
    f.h = m.h;
  }
  f.ms = Ms(t0, Clock::now());
  return f;
}

void RoiTracker::Reset(const Eigen::MatrixX2d& h) {
  if (h.rows() != impl_->h.rows() || !h.allFinite()) throw std::invalid_argument("Reset: wrong size or not finite");
  impl_->h = h;
  impl_->velocity.setZero();
}

const ThinPlateSpline& RoiTracker::spline() const { return impl_->spline; }
const Eigen::MatrixX2d& RoiTracker::h() const { return impl_->h; }
const Eigen::MatrixX2d& RoiTracker::h_ref() const { return impl_->h_ref; }
const RoiTrackerOptions& RoiTracker::options() const { return impl_->options; }
double RoiTracker::texture() const { return impl_->levels.front().t_std; }

}  // namespace resectar::track
