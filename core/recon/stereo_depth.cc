#include "core/recon/stereo_depth.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/video/tracking.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/ximgproc/slic.hpp>

#include "core/base/error.h"
#include "core/base/thread_pool.h"

namespace resectar::recon {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

double Ms(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

cv::Mat ToCv(const Eigen::MatrixXd& m) {
  cv::Mat out(static_cast<int>(m.rows()), static_cast<int>(m.cols()), CV_64F);
  for (int r = 0; r < m.rows(); ++r)
    for (int c = 0; c < m.cols(); ++c) out.at<double>(r, c) = m(r, c);
  return out;
}

// The calibration of one eye brought to the raw image size (a common scale of both axes).
io::CameraIntrinsics AtSize(const io::CameraIntrinsics& cam, cv::Size raw, const char* eye) {
  if (cam.width == raw.width && cam.height == raw.height) return cam;
  if (cam.width <= 0 || cam.height <= 0) {
    throw base::InputError(std::string("the calibration's ") + eye + " eye has no image size");
  }
  const double sx = static_cast<double>(raw.width) / cam.width, sy = static_cast<double>(raw.height) / cam.height;
  if (std::abs(sx - sy) > 2e-3 * std::max(sx, sy)) {
    throw base::InputError(std::string("the images are ") + std::to_string(raw.width) + "×" + std::to_string(raw.height) +
                           " but the " + eye + " eye was calibrated at " + std::to_string(cam.width) + "×" +
                           std::to_string(cam.height) + ", which is not the same image at another scale");
  }
  io::CameraIntrinsics out = cam;
  out.width = raw.width;
  out.height = raw.height;
  // Pixel centres: u_raw + 0.5 = (u_cal + 0.5)·s.
  out.K(0, 0) *= sx;
  out.K(1, 1) *= sy;
  out.K(0, 1) *= sx;
  out.K(0, 2) = (cam.K(0, 2) + 0.5) * sx - 0.5;
  out.K(1, 2) = (cam.K(1, 2) + 0.5) * sy - 0.5;
  return out;
}

bool Finite(float d) { return std::isfinite(d); }

}  // namespace

const char* ToString(StereoMatcher m) { return m == StereoMatcher::kSgbm ? "sgbm" : "census"; }

bool StereoDepthOptions::Check(std::string* why) const {
  auto fail = [&](const char* w) {
    if (why) *why = w;
    return false;
  };
  if (height != 0 && height < 32) return fail("height must be 0 (raw) or at least 32 px");
  if (!(z_min_mm > 0 && z_max_mm > z_min_mm)) return fail("the depth range needs 0 < z_min < z_max");
  if (census_width < 3 || census_height < 3 || census_width % 2 == 0 || census_height % 2 == 0 ||
      census_width * census_height > 65) {
    return fail("the census window must be odd, at least 3×3 and at most 64 bits (9×7)");
  }
  if (aggregation < 1 || aggregation % 2 == 0) return fail("the aggregation window must be odd");
  if (uniqueness < 0 || uniqueness >= 1) return fail("uniqueness must lie in [0, 1)");
  if (lr_tolerance < 0) return fail("the left-right tolerance must be non-negative");
  if (min_texture < 0) return fail("the texture threshold must be non-negative");
  if (sgbm_block < 1 || sgbm_block % 2 == 0) return fail("the SGBM block must be odd");
  if (superpixel_size < 4) return fail("superpixels must be at least 4 px");
  if (plane_inlier_px <= 0 || plane_iterations < 1 || plane_min_points < 3) return fail("bad plane-fit settings");
  if (smooth_iterations < 0 || smooth_jump_px <= 0) return fail("bad smoothing settings");
  return true;
}

// --- Rectification ---------------------------------------------------------------------------

StereoRectifier::StereoRectifier(const io::Calibration& calibration, cv::Size raw_size, int matching_height)
    : raw_size_(raw_size) {
  if (!calibration.is_stereo()) {
    throw base::InputError(
        "the calibration has no right eye (camera_matrix_right, distortion_coefficients_right, R, T): stereo depth "
        "needs a stereo calibration");
  }
  if (raw_size.width < 16 || raw_size.height < 16) throw base::InputError("the stereo images are too small");
  const io::CameraIntrinsics L = AtSize(calibration.left, raw_size, "left");
  const io::CameraIntrinsics R = AtSize(*calibration.right, raw_size, "right");
  // Non-square pixels: stretch rows so the pixels are square for stereoRectify (distortion lives
  // in normalised coordinates, so it is unchanged), then undo the stretch in the new cameras.
  const double a = L.fx() / L.fy();
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  S(1, 1) = a;
  cv::Size square(raw_size.width, std::max(1, static_cast<int>(std::lround(raw_size.height * a))));
  cv::Mat R1, R2, P1, P2, Q;
  const Eigen::Matrix3d& Rlr = calibration.stereo->right_from_left_R;
  const Eigen::Vector3d& t = calibration.stereo->right_from_left_t;
  cv::stereoRectify(ToCv(S * L.K), io::DistortionRow(L), ToCv(S * R.K), io::DistortionRow(R), square,
                    ToCv(Rlr), ToCv(t), R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY, -1.0, square);
  // OpenCV's default view crops to the pixels both eyes share, which for convergent eyes with
  // differing principal points cuts off a side of the left image. Move and widen the rectified
  // view so that every raw left pixel lands in it (within 1.5× the raw size, for wide lenses).
  {
    std::vector<cv::Point2f> border, moved;
    const int n = 64;
    for (int i = 0; i <= n; ++i) {
      const float fx = (raw_size.width - 1) * static_cast<float>(i) / n, fy = (raw_size.height - 1) * static_cast<float>(i) / n;
      border.insert(border.end(), {cv::Point2f(fx, 0), cv::Point2f(fx, raw_size.height - 1.0f), cv::Point2f(0, fy),
                                   cv::Point2f(raw_size.width - 1.0f, fy)});
    }
    for (auto& b : border) b.y *= static_cast<float>(a);  // into the square-pixel space
    cv::undistortPoints(border, moved, ToCv(S * L.K), io::DistortionRow(L), R1, P1.colRange(0, 3));
    cv::Rect2f box = cv::boundingRect(moved);
    const float max_w = 1.5f * square.width, max_h = 1.5f * square.height;
    if (box.width > max_w) box = cv::Rect2f(box.x + (box.width - max_w) / 2, box.y, max_w, box.height);
    if (box.height > max_h) box = cv::Rect2f(box.x, box.y + (box.height - max_h) / 2, box.width, max_h);
    for (cv::Mat* P : {&P1, &P2}) {
      P->at<double>(0, 2) -= box.x;
      P->at<double>(1, 2) -= box.y;
    }
    square.width = static_cast<int>(std::ceil(box.width)) + 1;
    square.height = static_cast<int>(std::ceil(box.height)) + 1;
  }
  scale_ = matching_height > 0 ? static_cast<double>(matching_height) / raw_size.height : 1.0;
  const double sx = scale_, sy = scale_ / a;
  rect_size_ = cv::Size(std::max(1, static_cast<int>(std::lround(square.width * sx))),
                        std::max(1, static_cast<int>(std::lround(square.height * sy))));
  cv::Mat D = cv::Mat::eye(3, 3, CV_64F);
  D.at<double>(0, 0) = sx;
  D.at<double>(1, 1) = sy;
  P1 = D * P1;
  P2 = D * P2;
  if (std::abs(P2.at<double>(1, 3)) > std::abs(P2.at<double>(0, 3))) {
    throw base::InputError("the stereo calibration's eyes lie one above the other; stereo depth needs side-by-side eyes");
  }
  fx_ = P1.at<double>(0, 0);
  fy_ = P1.at<double>(1, 1);
  cx_ = P1.at<double>(0, 2);
  cy_ = P1.at<double>(1, 2);
  doff_ = cx_ - P2.at<double>(0, 2);
  baseline_ = -P2.at<double>(0, 3) / P2.at<double>(0, 0);
  if (!(baseline_ > 0)) {
    throw base::InputError("the right camera lies to the left of the left camera in the calibration (T_x ≥ 0): are the "
                           "eyes swapped, or is T left-from-right instead of right-from-left?");
  }
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) left_from_rect_(r, c) = R1.at<double>(c, r);
  const cv::Mat P1k = P1.colRange(0, 3), P2k = P2.colRange(0, 3);
  K_[0] = io::CameraMatrix(L);
  K_[1] = io::CameraMatrix(R);
  D_[0] = io::DistortionRow(L);
  D_[1] = io::DistortionRow(R);
  R_[0] = R1;
  R_[1] = R2;
  P_[0] = P1k.clone();
  P_[1] = P2k.clone();
  cv::Mat lx, ly, rx, ry;
  cv::initUndistortRectifyMap(K_[0], D_[0], R1, P1k, rect_size_, CV_32FC1, lx, ly);
  cv::initUndistortRectifyMap(K_[1], D_[1], R2, P2k, rect_size_, CV_32FC1, rx, ry);
  cv::convertMaps(lx, ly, map_lx_, map_ly_, CV_16SC2);
  cv::convertMaps(rx, ry, map_rx_, map_ry_, CV_16SC2);
  // Every raw left pixel's place in the rectified image.
  std::vector<cv::Point2f> raw(static_cast<std::size_t>(raw_size.area()));
  for (int y = 0; y < raw_size.height; ++y)
    for (int x = 0; x < raw_size.width; ++x) raw[static_cast<std::size_t>(y) * raw_size.width + x] = cv::Point2f(x, y);
  const std::vector<cv::Point2f> rect = RectifyPoints(raw, false);
  raw_to_rect_ = cv::Mat(raw_size, CV_32FC2);
  std::copy(rect.begin(), rect.end(), raw_to_rect_.ptr<cv::Point2f>(0));
}

std::vector<cv::Point2f> StereoRectifier::RectifyPoints(const std::vector<cv::Point2f>& raw, bool right_eye) const {
  std::vector<cv::Point2f> out;
  if (raw.empty()) return out;
  const int e = right_eye ? 1 : 0;
  cv::undistortPoints(raw, out, K_[e], D_[e], R_[e], P_[e],
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 20, 1e-6));
  return out;
}

void StereoRectifier::DisparityRange(double z_min, double z_max, int* d_min, int* d_max) const {
  *d_min = static_cast<int>(std::floor(fx_ * baseline_ / z_max + doff_));
  *d_max = static_cast<int>(std::ceil(fx_ * baseline_ / z_min + doff_));
}

void StereoRectifier::RectifyLeft(const cv::Mat& raw, cv::Mat* rect, bool nearest) const {
  cv::remap(raw, *rect, map_lx_, map_ly_, nearest ? cv::INTER_NEAREST : cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
}

void StereoRectifier::RectifyRight(const cv::Mat& raw, cv::Mat* rect, bool nearest) const {
  cv::remap(raw, *rect, map_rx_, map_ry_, nearest ? cv::INTER_NEAREST : cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
}

Eigen::Vector3d StereoRectifier::Point(double u, double v, double d) const {
  const double z = fx_ * baseline_ / (d - doff_);
  return left_from_rect_ * Eigen::Vector3d((u - cx_) * z / fx_, (v - cy_) * z / fy_, z);
}

// --- Highlights and census -------------------------------------------------------------------

cv::Mat HighlightMask(const cv::Mat& bgr, const StereoDepthOptions& o) {
  cv::Mat mask;
  if (bgr.channels() == 1) {
    cv::threshold(bgr, mask, o.highlight_value - 1, 255, cv::THRESH_BINARY);
  } else {
    cv::Mat hsv;
    cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
    cv::inRange(hsv, cv::Scalar(0, 0, o.highlight_value), cv::Scalar(180, o.highlight_saturation, 255), mask);
  }
  if (o.highlight_dilate > 0) {
    const int k = 2 * o.highlight_dilate + 1;
    cv::dilate(mask, mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k)));
  }
  return mask;
}

// Hand-written: OpenCV's stereo module has census only inside StereoBinaryBM/SGBM, which crash
// on this machine (issue 19) and expose neither the transform nor the cost.
cv::Mat CensusTransform(const cv::Mat& gray, int width, int height) {
  CV_Assert(gray.type() == CV_8UC1);
  const int rx = width / 2, ry = height / 2;
  cv::Mat padded, sum;
  cv::copyMakeBorder(gray, padded, ry, ry, rx, rx, cv::BORDER_REFLECT_101);
  cv::boxFilter(padded, sum, CV_32F, cv::Size(width, height), cv::Point(-1, -1), true, cv::BORDER_REFLECT_101);
  cv::Mat out(gray.size(), CV_64FC1);
  base::SharedThreadPool().ParallelFor(0, gray.rows, [&](std::ptrdiff_t yy) {
    const int y = static_cast<int>(yy);
    std::uint64_t* o = out.ptr<std::uint64_t>(y);
    const float* mean = sum.ptr<float>(y + ry) + rx;
    for (int x = 0; x < gray.cols; ++x) {
      std::uint64_t bits = 0;
      const float m = mean[x];
      for (int dy = 0; dy < height; ++dy) {
        const unsigned char* row = padded.ptr<unsigned char>(y + dy) + x;
        for (int dx = 0; dx < width; ++dx) bits = (bits << 1) | (row[dx] > m ? 1u : 0u);
      }
      o[x] = bits;
    }
  });
  return out;
}

// --- Matching --------------------------------------------------------------------------------

cv::Mat MatchCensus(const cv::Mat& left_rect, const cv::Mat& right_rect, int d_min, int d_max, const cv::Rect& roi_in,
                    const StereoDepthOptions& o) {
  cv::Mat disparity(left_rect.size(), CV_32F, cv::Scalar(kNaN));
  const cv::Rect roi = roi_in & cv::Rect(0, 0, left_rect.cols, left_rect.rows);
  if (roi.empty() || d_max <= d_min + 2) return disparity;
  const cv::Mat cl = CensusTransform(left_rect, o.census_width, o.census_height);
  // The census window's contrast (std dev of the grey levels).
  cv::Mat textured;
  {
    cv::Mat f, mean, sq;
    left_rect.convertTo(f, CV_32F);
    const cv::Size win(o.census_width, o.census_height);
    cv::boxFilter(f, mean, CV_32F, win);
    cv::boxFilter(f.mul(f), sq, CV_32F, win);
    textured = (sq - mean.mul(mean)) >= o.min_texture * o.min_texture;
  }
  const cv::Mat cr = CensusTransform(right_rect, o.census_width, o.census_height);
  const int r = o.aggregation / 2, W = left_rect.cols, H = left_rect.rows;
  const int range = d_max - d_min;
  // Columns whose costs are needed: the ROI plus the aggregation margin, and on the right the
  // disparity range, so that the right view's best disparity is known for every match.
  const int cx0 = std::max(0, roi.x - range - r), cx1 = std::min(W, roi.x + roi.width + range + r);
  // The right view's best disparity is kept per right column in [rbase, rbase + rwidth).
  const int rbase = cx0 - d_max, rwidth = cx1 - d_min - rbase;
  const int bands = std::max(1, std::min(roi.height / 24, 4 * std::max(1, base::SharedThreadPool().num_threads() + 1)));
  const int max_cost = 64 * o.aggregation * o.aggregation;
  base::SharedThreadPool().ParallelFor(0, bands, [&](std::ptrdiff_t b) {
    const int y0 = roi.y + static_cast<int>(roi.height * b / bands);
    const int y1 = roi.y + static_cast<int>(roi.height * (b + 1) / bands);
    const int ry0 = std::max(0, y0 - r), ry1 = std::min(H, y1 + r);
    const int bw = cx1 - cx0, bh = ry1 - ry0;
    const int oy = y0 - ry0, rows = y1 - y0;
    cv::Mat cost(bh, bw, CV_16U), agg, prev_agg;
    const int n = rows * bw;
    std::vector<std::uint16_t> best(n, std::numeric_limits<std::uint16_t>::max()), second(n, std::numeric_limits<std::uint16_t>::max());
    std::vector<std::uint16_t> c_prev(n, 0), c_next(n, 0);
    std::vector<int> best_d(n, d_min - 10);
    std::vector<std::uint16_t> rbest(static_cast<std::size_t>(rows) * rwidth, std::numeric_limits<std::uint16_t>::max());
    std::vector<int> rbest_d(static_cast<std::size_t>(rows) * rwidth, d_min - 10);
    for (int d = d_min; d <= d_max; ++d) {
      for (int y = 0; y < bh; ++y) {
        const std::uint64_t* L = cl.ptr<std::uint64_t>(ry0 + y);
        const std::uint64_t* R = cr.ptr<std::uint64_t>(ry0 + y);
        std::uint16_t* c = cost.ptr<std::uint16_t>(y);
        for (int x = 0; x < bw; ++x) {
          const int xl = cx0 + x, xr = xl - d;
          c[x] = (xr >= 0 && xr < W) ? static_cast<std::uint16_t>(__builtin_popcountll(L[xl] ^ R[xr])) : 64;
        }
      }
      cv::boxFilter(cost, agg, CV_16U, cv::Size(o.aggregation, o.aggregation), cv::Point(-1, -1), false,
                    cv::BORDER_REPLICATE);
      for (int y = 0; y < rows; ++y) {
        const std::uint16_t* a = agg.ptr<std::uint16_t>(oy + y);
        const std::uint16_t* ap = d > d_min ? prev_agg.ptr<std::uint16_t>(oy + y) : nullptr;
        const int row = y * bw;
        for (int x = 0; x < bw; ++x) {
          const int i = row + x;
          const std::uint16_t c = a[x];
          if (best_d[i] == d - 1) c_next[i] = c;
          if (c < best[i]) {
            if (d - best_d[i] > 1) second[i] = std::min(second[i], best[i]);
            best[i] = c;
            best_d[i] = d;
            c_prev[i] = ap ? ap[x] : static_cast<std::uint16_t>(max_cost);
            c_next[i] = static_cast<std::uint16_t>(max_cost);
          } else if (d - best_d[i] > 1 && c < second[i]) {
            second[i] = c;
          }
          // The right view's pixel cx0 + x − d sees this cost at disparity d.
          {
            const std::size_t j = static_cast<std::size_t>(y) * rwidth + (cx0 + x - d - rbase);
            if (c < rbest[j]) {
              rbest[j] = c;
              rbest_d[j] = d;
            }
          }
        }
      }
      std::swap(agg, prev_agg);
    }
    for (int y = 0; y < rows; ++y) {
      float* out = disparity.ptr<float>(y0 + y);
      for (int x = roi.x - cx0; x < roi.x + roi.width - cx0; ++x) {
        const int i = y * bw + x;
        const int db = best_d[i];
        if (db <= d_min || db >= d_max || !textured.at<unsigned char>(y0 + y, cx0 + x)) continue;
        if (cx0 + x - db < r) continue;  // the match would lie off the right image
        if (best[i] >= (1.0 - o.uniqueness) * second[i]) continue;
        // Equiangular (V-shaped) sub-pixel fit: the box-summed Hamming cost is V-shaped near its
        // minimum, where a parabola biases the estimate towards integers.
        const double cp = c_prev[i], cn = c_next[i], cb = best[i];
        double delta = 0;
        if (cp < cn) {
          delta = cn > cb ? 0.5 * (cp - cn) / (cn - cb) : 0.0;
        } else {
          delta = cp > cb ? 0.5 * (cp - cn) / (cp - cb) : 0.0;
        }
        const double dsub = db + std::clamp(delta, -0.5, 0.5);
        const int xr = static_cast<int>(std::lround(cx0 + x - dsub)) - rbase;
        if (xr < 0 || xr >= rwidth) continue;
        const int dr = rbest_d[static_cast<std::size_t>(y) * rwidth + xr];
        if (dr < d_min || std::abs(dr - dsub) > o.lr_tolerance) continue;
        out[cx0 + x] = static_cast<float>(dsub);
      }
    }
  });
  return disparity;
}

Eigen::Vector3d EstimateRowOffset(const cv::Mat& left_rect, const cv::Mat& right_rect, int d_min, int d_max,
                                  const StereoDepthOptions& o, int* matches) {
  *matches = 0;
  // Corners tracked left → right by pyramidal Lucas–Kanade (sub-pixel, unlike ORB's keypoints,
  // which measured the offset 0.6 px wrong on the UCL board) and back, kept when the round trip
  // closes within 0.1 px.
  std::vector<cv::Point2f> pl, pr, back;
  cv::goodFeaturesToTrack(left_rect, pl, 800, 0.01, std::max(5.0, left_rect.cols / 100.0));
  if (pl.size() < 30) return Eigen::Vector3d::Zero();
  cv::cornerSubPix(left_rect, pl, cv::Size(5, 5), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01));
  const double mid = 0.5 * (d_min + d_max);
  pr = pl;
  for (auto& q : pr) q.x -= static_cast<float>(mid);
  std::vector<unsigned char> st, st_back;
  std::vector<float> err;
  const int levels = std::max(2, static_cast<int>(std::ceil(std::log2(std::max(2.0, 0.5 * (d_max - d_min) / 10.0)))) + 1);
  const cv::TermCriteria lk(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 40, 0.003);
  cv::calcOpticalFlowPyrLK(left_rect, right_rect, pl, pr, st, err, cv::Size(21, 21), levels, lk,
                           cv::OPTFLOW_USE_INITIAL_FLOW);
  back = pl;
  cv::calcOpticalFlowPyrLK(right_rect, left_rect, pr, back, st_back, err, cv::Size(21, 21), levels, lk,
                           cv::OPTFLOW_USE_INITIAL_FLOW);
  std::vector<Eigen::Vector3d> obs;  // (x, y, dy)
  for (std::size_t i = 0; i < pl.size(); ++i) {
    if (!st[i] || !st_back[i] || cv::norm(back[i] - pl[i]) > 0.1) continue;
    const double dy = pl[i].y - pr[i].y, d = pl[i].x - pr[i].x;
    if (std::abs(dy) > o.max_row_offset_px || d < d_min - 1 || d > d_max + 1) continue;
    obs.emplace_back(pl[i].x, pl[i].y, dy);
  }
  if (obs.size() < 30) return Eigen::Vector3d::Zero();
  // Iteratively re-weighted: least squares, then again on the matches within 3 MADs.
  Eigen::Vector3d p(0, 0, 0);
  std::vector<char> use(obs.size(), 1);
  for (int it = 0; it < 4; ++it) {
    Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
    Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
    int n = 0;
    for (std::size_t i = 0; i < obs.size(); ++i) {
      if (!use[i]) continue;
      const Eigen::Vector3d row(1.0, obs[i][0], obs[i][1]);
      A += row * row.transpose();
      rhs += row * obs[i][2];
      ++n;
    }
    if (n < 30) return Eigen::Vector3d::Zero();
    p = A.ldlt().solve(rhs);
    std::vector<double> r;
    for (const auto& q : obs) r.push_back(std::abs(p[0] + p[1] * q[0] + p[2] * q[1] - q[2]));
    std::vector<double> sorted = r;
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    const double band = std::max(0.15, 3.0 * 1.4826 * sorted[sorted.size() / 2]);
    for (std::size_t i = 0; i < obs.size(); ++i) use[i] = r[i] <= band;
    *matches = static_cast<int>(std::count(use.begin(), use.end(), 1));
  }
  if (!p.allFinite()) return Eigen::Vector3d::Zero();
  return p;
}

cv::Mat MatchSgbm(const cv::Mat& left_rect, const cv::Mat& right_rect, int d_min, int d_max, const cv::Rect& roi_in,
                  const StereoDepthOptions& o) {
  cv::Mat disparity(left_rect.size(), CV_32F, cv::Scalar(kNaN));
  const cv::Rect roi = roi_in & cv::Rect(0, 0, left_rect.cols, left_rect.rows);
  if (roi.empty() || d_max <= d_min + 2) return disparity;
  const int num = std::max(16, (d_max - d_min + 1 + 15) / 16 * 16);
  // A crop holding the ROI with the whole disparity range to its left and a margin around it.
  const int m = o.sgbm_block + 2;
  const int x0 = std::max(0, roi.x - std::max(0, d_min + num) - m), x1 = std::min(left_rect.cols, roi.x + roi.width + m);
  const int y0 = std::max(0, roi.y - m), y1 = std::min(left_rect.rows, roi.y + roi.height + m);
  const cv::Rect crop(x0, y0, x1 - x0, y1 - y0);
  const int bs = o.sgbm_block;
  auto sgbm = cv::StereoSGBM::create(d_min, num, bs, 8 * bs * bs, 32 * bs * bs, 1, 0, 10, 100, 2,
                                     cv::StereoSGBM::MODE_SGBM);
  cv::Mat disp16;
  sgbm->compute(left_rect(crop), right_rect(crop), disp16);
  for (int y = roi.y; y < roi.y + roi.height; ++y) {
    const short* s = disp16.ptr<short>(y - y0);
    float* out = disparity.ptr<float>(y);
    for (int x = roi.x; x < roi.x + roi.width; ++x) {
      const short v = s[x - x0];
      if (v <= d_min * 16 || v >= (d_min + num - 1) * 16) continue;  // invalid or at the range's ends
      if (v > d_max * 16) continue;
      out[x] = v / 16.0f;
    }
  }
  return disparity;
}

// --- Refinement (seed 000 §2.2.4) ------------------------------------------------------------

void RefineDisparity(const cv::Mat& left_rect_bgr, const cv::Mat& region_full, int d_min, int d_max,
                     const StereoDepthOptions& o, cv::Mat* disparity_full) {
  const cv::Rect box = cv::boundingRect(region_full);
  if (box.empty()) return;
  const int pad = o.superpixel_size;
  const cv::Rect crop = cv::Rect(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad) &
                        cv::Rect(0, 0, region_full.cols, region_full.rows);
  cv::Mat disp = (*disparity_full)(crop);  // a view: edits land in the result
  const cv::Mat region = region_full(crop);
  const int W = crop.width, H = crop.height;
  // 1. SLIC superpixels on the rectified left image (colour-homogeneous areas), in Lab.
  cv::Mat lab, bgr = left_rect_bgr(crop);
  if (bgr.channels() == 1) cv::cvtColor(bgr, bgr, cv::COLOR_GRAY2BGR);
  cv::cvtColor(bgr, lab, cv::COLOR_BGR2Lab);
  auto slic = cv::ximgproc::createSuperpixelSLIC(lab, cv::ximgproc::SLIC, o.superpixel_size, 10.0f);
  slic->iterate(10);
  slic->enforceLabelConnectivity(25);
  cv::Mat labels;
  slic->getLabels(labels);
  const int n_labels = slic->getNumberOfSuperpixels();
  // 2. A plane d = a·u + b·v + c per superpixel on its valid disparities, by RANSAC with a local
  // least-squares optimisation of the best sample (LO-RANSAC, Chum et al. 2003).
  std::vector<std::vector<int>> members(n_labels);
  for (int y = 0; y < H; ++y) {
    const int* l = labels.ptr<int>(y);
    for (int x = 0; x < W; ++x)
      if (l[x] >= 0 && l[x] < n_labels) members[l[x]].push_back(y * W + x);
  }
  std::vector<Eigen::Vector3d> plane(n_labels, Eigen::Vector3d::Zero());
  std::vector<char> has_plane(n_labels, 0);
  base::SharedThreadPool().ParallelFor(0, n_labels, [&](std::ptrdiff_t li) {
    std::vector<Eigen::Vector3d> pts;  // (u, v, d)
    for (int i : members[li]) {
      const float d = disp.at<float>(i / W, i % W);
      if (Finite(d)) pts.emplace_back(i % W, i / W, d);
    }
    if (static_cast<int>(pts.size()) < o.plane_min_points) return;
    std::mt19937 rng(static_cast<std::uint32_t>(li) * 2654435761u + 1u);
    std::uniform_int_distribution<int> pick(0, static_cast<int>(pts.size()) - 1);
    auto count = [&](const Eigen::Vector3d& p) {
      int c = 0;
      for (const auto& q : pts) c += std::abs(p[0] * q[0] + p[1] * q[1] + p[2] - q[2]) < o.plane_inlier_px;
      return c;
    };
    auto refit = [&](const Eigen::Vector3d& p, double band, Eigen::Vector3d* out) {
      Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
      Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
      int k = 0;
      for (const auto& q : pts) {
        if (std::abs(p[0] * q[0] + p[1] * q[1] + p[2] - q[2]) >= band) continue;
        const Eigen::Vector3d row(q[0], q[1], 1.0);
        A += row * row.transpose();
        rhs += row * q[2];
        ++k;
      }
      if (k < 3) return false;
      const Eigen::Vector3d s = A.ldlt().solve(rhs);
      if (!s.allFinite()) return false;
      *out = s;
      return true;
    };
    Eigen::Vector3d best = Eigen::Vector3d::Zero();
    int best_n = -1;
    for (int it = 0; it < o.plane_iterations; ++it) {
      const Eigen::Vector3d& a = pts[pick(rng)];
      const Eigen::Vector3d& b = pts[pick(rng)];
      const Eigen::Vector3d& c = pts[pick(rng)];
      Eigen::Matrix3d M;
      M << a[0], a[1], 1, b[0], b[1], 1, c[0], c[1], 1;
      if (std::abs(M.determinant()) < 1e-6) continue;
      const Eigen::Vector3d p = M.partialPivLu().solve(Eigen::Vector3d(a[2], b[2], c[2]));
      const int n = count(p);
      if (n > best_n) {
        best_n = n;
        best = p;
      }
    }
    if (best_n < 3) return;
    for (int lo = 0; lo < 2; ++lo) {  // local optimisation: least squares on the inliers
      Eigen::Vector3d p;
      if (!refit(best, lo == 0 ? 2.0 * o.plane_inlier_px : o.plane_inlier_px, &p)) break;
      const int n = count(p);
      if (n < best_n) break;
      best = p;
      best_n = n;
    }
    // A superpixel whose disparities fit no plane (a depth edge through it) keeps its own.
    if (best_n < o.plane_min_points || best_n < 0.5 * static_cast<double>(pts.size())) return;
    plane[li] = best;
    has_plane[li] = 1;
  });
  // 3. Invalid disparities (and the plane's gross outliers) replaced by the plane.
  const double outlier = 3.0 * o.plane_inlier_px;
  for (int y = 0; y < H; ++y) {
    const int* l = labels.ptr<int>(y);
    const unsigned char* in = region.ptr<unsigned char>(y);
    float* d = disp.ptr<float>(y);
    for (int x = 0; x < W; ++x) {
      if (!in[x] || l[x] < 0 || l[x] >= n_labels || !has_plane[l[x]]) continue;
      const Eigen::Vector3d& p = plane[l[x]];
      const double v = p[0] * x + p[1] * y + p[2];
      if (!Finite(d[x]) || std::abs(d[x] - v) > outlier) d[x] = static_cast<float>(v);
    }
  }
  // Our addition: superpixels without a plane (wholly in a highlight, or without texture) are
  // filled from their neighbours by diffusion, so the region has no holes; at most W + H passes.
  {
    std::vector<cv::Point> holes;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        if (region.at<unsigned char>(y, x) && !Finite(disp.at<float>(y, x))) holes.emplace_back(x, y);
    for (int pass = 0; pass < W + H && !holes.empty(); ++pass) {
      std::vector<std::pair<cv::Point, float>> filled;
      std::vector<cv::Point> left;
      for (const cv::Point& p : holes) {
        double s = 0;
        int k = 0;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const int xx = p.x + dx, yy = p.y + dy;
            if ((dx || dy) && xx >= 0 && yy >= 0 && xx < W && yy < H && Finite(disp.at<float>(yy, xx))) {
              s += disp.at<float>(yy, xx);
              ++k;
            }
          }
        if (k) filled.emplace_back(p, static_cast<float>(s / k));
        else left.push_back(p);
      }
      if (filled.empty()) break;
      for (const auto& [p, v] : filled) disp.at<float>(p.y, p.x) = v;
      holes.swap(left);
    }
  }
  // 4. Red–black Gauss–Seidel on the Laplace equation, the superpixel contours as Dirichlet
  // boundaries (eq. 3); contour pixels then take the mean of their 8 neighbours unless the step
  // to one exceeds θ_smooth, which keeps the discontinuity (and fixes the neighbours too).
  cv::Mat contour = cv::Mat::zeros(H, W, CV_8U), fixed = cv::Mat::zeros(H, W, CV_8U);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int l = labels.at<int>(y, x);
      if ((x + 1 < W && labels.at<int>(y, x + 1) != l) || (y + 1 < H && labels.at<int>(y + 1, x) != l) ||
          (x > 0 && labels.at<int>(y, x - 1) != l) || (y > 0 && labels.at<int>(y - 1, x) != l)) {
        contour.at<unsigned char>(y, x) = 1;
      }
    }
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      if (!contour.at<unsigned char>(y, x) || !Finite(disp.at<float>(y, x))) continue;
      const float d0 = disp.at<float>(y, x);
      bool jump = false;
      for (int dy = -1; dy <= 1 && !jump; ++dy)
        for (int dx = -1; dx <= 1 && !jump; ++dx) {
          const int xx = x + dx, yy = y + dy;
          if (xx < 0 || yy < 0 || xx >= W || yy >= H) continue;
          const float d = disp.at<float>(yy, xx);
          jump = Finite(d) && std::abs(d - d0) > o.smooth_jump_px;
        }
      if (!jump) continue;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = x + dx, yy = y + dy;
          if (xx >= 0 && yy >= 0 && xx < W && yy < H) fixed.at<unsigned char>(yy, xx) = 1;
        }
    }
  auto value = [&](int x, int y, float own) {
    if (x < 0 || y < 0 || x >= W || y >= H) return own;
    const float d = disp.at<float>(y, x);
    return Finite(d) && region.at<unsigned char>(y, x) ? d : own;
  };
  for (int it = 0; it < o.smooth_iterations; ++it) {
    for (int colour = 0; colour < 2; ++colour) {
      for (int y = 0; y < H; ++y) {
        float* d = disp.ptr<float>(y);
        const unsigned char* in = region.ptr<unsigned char>(y);
        const unsigned char* c = contour.ptr<unsigned char>(y);
        for (int x = (y + colour) % 2; x < W; x += 2) {
          if (!in[x] || c[x] || !Finite(d[x])) continue;
          d[x] = 0.25f * (value(x - 1, y, d[x]) + value(x + 1, y, d[x]) + value(x, y - 1, d[x]) + value(x, y + 1, d[x]));
        }
      }
    }
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        if (!contour.at<unsigned char>(y, x) || fixed.at<unsigned char>(y, x) || !region.at<unsigned char>(y, x)) continue;
        float& d = disp.at<float>(y, x);
        if (!Finite(d)) continue;
        float s = 0;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx)
            if (dx || dy) s += value(x + dx, y + dy, d);
        d = s / 8.0f;
      }
  }
  // Outside the region nothing is reported, nor where a plane or the diffusion left the search
  // range (a plane extrapolated over a superpixel without support).
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      float& d = disp.at<float>(y, x);
      if (!region.at<unsigned char>(y, x) || !(d >= d_min - 1 && d <= d_max + 1)) d = kNaN;
    }
}

// --- The whole chain -------------------------------------------------------------------------

StereoDepthResult ComputeStereoDepth(const cv::Mat& left, const cv::Mat& right, const StereoRectifier& rig,
                                     const cv::Mat& mask, const StereoDepthOptions& o) {
  std::string why;
  if (!o.Check(&why)) throw base::InputError("stereo depth: " + why);
  if (left.empty() || right.empty()) throw base::InputError("stereo depth: an image is empty");
  if (left.size() != right.size()) {
    throw base::InputError("the left image is " + std::to_string(left.cols) + "×" + std::to_string(left.rows) +
                           " and the right " + std::to_string(right.cols) + "×" + std::to_string(right.rows) +
                           ": a stereo pair has one size");
  }
  if (left.size() != rig.raw_size()) {
    throw base::InputError("the images are " + std::to_string(left.cols) + "×" + std::to_string(left.rows) +
                           " but the rectification was made for " + std::to_string(rig.raw_size().width) + "×" +
                           std::to_string(rig.raw_size().height));
  }
  if (left.depth() != CV_8U || right.depth() != CV_8U) throw base::InputError("stereo depth needs 8-bit images");
  if (!mask.empty() && (mask.size() != left.size() || mask.type() != CV_8UC1)) {
    throw base::InputError("the mask must be an 8-bit single-channel image of the left image's size");
  }
  StereoDepthResult res;
  auto t0 = std::chrono::steady_clock::now();
  cv::Mat left_bgr = left, right_bgr = right;
  if (left.channels() == 1) cv::cvtColor(left, left_bgr, cv::COLOR_GRAY2BGR);
  if (right.channels() == 1) cv::cvtColor(right, right_bgr, cv::COLOR_GRAY2BGR);
  cv::Mat gl, gr;
  cv::cvtColor(left_bgr, gl, cv::COLOR_BGR2GRAY);
  cv::cvtColor(right_bgr, gr, cv::COLOR_BGR2GRAY);
  cv::Mat rl, rr, rl_bgr, region, hl, hr;
  rig.RectifyLeft(gl, &rl);
  rig.RectifyRight(gr, &rr);
  if (o.refine) rig.RectifyLeft(left_bgr, &rl_bgr);  // the superpixels' colour image
  const cv::Mat all(left.size(), CV_8U, cv::Scalar(255));
  rig.RectifyLeft(mask.empty() ? all : mask, &region, true);
  cv::Mat source;  // rectified pixels that have a raw pixel behind them
  rig.RectifyLeft(all, &source, true);
  region &= source;
  cv::Mat highlight_left, highlight_right;
  if (o.mask_highlights) {
    const cv::Mat hlr = HighlightMask(left_bgr, o), hrr = HighlightMask(right_bgr, o);
    res.highlight_pixels = cv::countNonZero(mask.empty() ? hlr : (hlr & mask));
    rig.RectifyLeft(hlr, &highlight_left, true);
    rig.RectifyRight(hrr, &highlight_right, true);
  }
  rig.DisparityRange(o.z_min_mm, o.z_max_mm, &res.d_min, &res.d_max);
  if (o.correct_rows) {
    res.row_offset = EstimateRowOffset(rl, rr, res.d_min, res.d_max, o, &res.row_matches);
    if (res.row_matches > 0) {
      // right'(x, y) = right(x, y − dy(x, y)): the right rows moved onto the left ones.
      cv::Mat mx(rr.size(), CV_32F), my(rr.size(), CV_32F);
      for (int y = 0; y < rr.rows; ++y)
        for (int x = 0; x < rr.cols; ++x) {
          mx.at<float>(y, x) = static_cast<float>(x);
          my.at<float>(y, x) = static_cast<float>(y - (res.row_offset[0] + res.row_offset[1] * x + res.row_offset[2] * y));
        }
      cv::remap(rr, rr, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
      if (!highlight_right.empty()) cv::remap(highlight_right, highlight_right, mx, my, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
    }
  }
  res.ms_rectify = Ms(t0);
  t0 = std::chrono::steady_clock::now();
  const int max_range = std::max(64, rig.rect_size().width / 2);
  if (res.d_max - res.d_min > max_range) {
    throw base::InputError("the depth range " + std::to_string(o.z_min_mm) + "–" + std::to_string(o.z_max_mm) +
                           " mm spans " + std::to_string(res.d_max - res.d_min) +
                           " disparities at this resolution; narrow it (--z-range) or match lower (--height)");
  }
  const cv::Rect roi = cv::boundingRect(region);
  cv::Mat disp = o.matcher == StereoMatcher::kSgbm ? MatchSgbm(rl, rr, res.d_min, res.d_max, roi, o)
                                                   : MatchCensus(rl, rr, res.d_min, res.d_max, roi, o);
  long long in_region = 0, valid = 0;
  for (int y = 0; y < disp.rows; ++y) {
    float* d = disp.ptr<float>(y);
    const unsigned char* in = region.ptr<unsigned char>(y);
    for (int x = 0; x < disp.cols; ++x) {
      if (!in[x]) {
        d[x] = kNaN;
        continue;
      }
      ++in_region;
      if (!Finite(d[x])) continue;
      if (!highlight_left.empty()) {
        const int xr = static_cast<int>(std::lround(x - d[x]));
        if (highlight_left.at<unsigned char>(y, x) ||
            (xr >= 0 && xr < disp.cols && highlight_right.at<unsigned char>(y, xr))) {
          d[x] = kNaN;
          continue;
        }
      }
      ++valid;
    }
  }
  res.valid_fraction_before_refinement = in_region ? static_cast<double>(valid) / in_region : 0.0;
  res.disparity_raw = disp.clone();
  res.ms_match = Ms(t0);
  t0 = std::chrono::steady_clock::now();
  if (o.refine) RefineDisparity(rl_bgr, region, res.d_min, res.d_max, o, &disp);
  res.disparity = disp;
  res.ms_refine = Ms(t0);
  t0 = std::chrono::steady_clock::now();
  // Back to the raw left pixels: each one's rectified place, its disparity bilinear where the
  // four neighbours agree within the jump threshold, else the nearest.
  const cv::Size raw = left.size();
  res.depth = cv::Mat::zeros(raw, CV_32F);
  cv::Mat points(raw, CV_32FC3, cv::Scalar::all(0));
  const cv::Mat& map = rig.raw_to_rect();
  base::SharedThreadPool().ParallelFor(0, raw.height, [&](std::ptrdiff_t yy) {
    const int y = static_cast<int>(yy);
    const cv::Point2f* m = map.ptr<cv::Point2f>(y);
    const unsigned char* in = mask.empty() ? nullptr : mask.ptr<unsigned char>(y);
    float* z = res.depth.ptr<float>(y);
    cv::Vec3f* p = points.ptr<cv::Vec3f>(y);
    for (int x = 0; x < raw.width; ++x) {
      if (in && !in[x]) continue;
      const float u = m[x].x, v = m[x].y;
      if (!(u >= 0 && v >= 0 && u <= disp.cols - 1 && v <= disp.rows - 1)) continue;
      const int u0 = std::min(static_cast<int>(u), disp.cols - 2), v0 = std::min(static_cast<int>(v), disp.rows - 2);
      const float fu = u - u0, fv = v - v0;
      const float d00 = disp.at<float>(v0, u0), d01 = disp.at<float>(v0, u0 + 1), d10 = disp.at<float>(v0 + 1, u0),
                  d11 = disp.at<float>(v0 + 1, u0 + 1);
      float d = kNaN;
      if (Finite(d00) && Finite(d01) && Finite(d10) && Finite(d11) &&
          std::max({d00, d01, d10, d11}) - std::min({d00, d01, d10, d11}) <= o.smooth_jump_px) {
        d = (1 - fv) * ((1 - fu) * d00 + fu * d01) + fv * ((1 - fu) * d10 + fu * d11);
      } else {
        d = disp.at<float>(static_cast<int>(std::lround(v)), static_cast<int>(std::lround(u)));
      }
      if (!Finite(d) || d - rig.disparity_offset() <= 0) continue;
      const Eigen::Vector3d q = rig.Point(u, v, d);
      if (!(q.z() > 0)) continue;
      z[x] = static_cast<float>(q.z());
      p[x] = cv::Vec3f(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    }
  });
  res.mask_pixels = mask.empty() ? static_cast<long long>(raw.area()) : cv::countNonZero(mask);
  res.valid_pixels = cv::countNonZero(res.depth > 0);
  res.cloud.points.resize(res.valid_pixels, 3);
  res.cloud.colors.resize(res.valid_pixels, 3);
  long long k = 0;
  for (int y = 0; y < raw.height; ++y) {
    const float* z = res.depth.ptr<float>(y);
    const cv::Vec3f* p = points.ptr<cv::Vec3f>(y);
    const cv::Vec3b* c = left_bgr.ptr<cv::Vec3b>(y);
    for (int x = 0; x < raw.width; ++x) {
      if (!(z[x] > 0)) continue;
      res.cloud.points.row(k) << p[x][0], p[x][1], p[x][2];
      res.cloud.colors.row(k) << c[x][2], c[x][1], c[x][0];
      ++k;
    }
  }
  res.ms_output = Ms(t0);
  return res;
}

}  // namespace resectar::recon
