#include "core/recon/direct_odometry.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/base/error.h"
#include "core/base/thread_pool.h"
#include "core/recon/keyframe_ba.h"

namespace resectar::recon {
namespace {

using Vec8 = Eigen::Matrix<double, 8, 1>;
using Mat8 = Eigen::Matrix<double, 8, 8>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

Eigen::Matrix3d Hat(const Eigen::Vector3d& w) {
  Eigen::Matrix3d m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

// exp of the twist (v, ω) on SE(3).
Eigen::Isometry3d Exp(const Vec6& xi) {
  const Eigen::Vector3d v = xi.head<3>(), w = xi.tail<3>();
  const double th = w.norm();
  const Eigen::Matrix3d W = Hat(w);
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity(), V = Eigen::Matrix3d::Identity();
  if (th > 1e-10) {
    R = Eigen::AngleAxisd(th, w / th).toRotationMatrix();
    V += (1 - std::cos(th)) / (th * th) * W + (th - std::sin(th)) / (th * th * th) * W * W;
  } else {
    R += W;
    V += 0.5 * W;
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = V * v;
  return T;
}

float Bilinear(const cv::Mat& img, float u, float v) {
  const int x = static_cast<int>(u), y = static_cast<int>(v);
  const float fx = u - x, fy = v - y;
  const float* r0 = img.ptr<float>(y) + x;
  const float* r1 = img.ptr<float>(y + 1) + x;
  return (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
}

struct Camera {
  double fx, fy, cx, cy;
  // The same camera on pyramid level `l` (each level half the size of the one before).
  Camera Level(int l) const {
    const double s = 1.0 / (1 << l);
    return {fx * s, fy * s, (cx + 0.5) * s - 0.5, (cy + 0.5) * s - 0.5};
  }
};

// A keyframe's pixels on one level: 3D point (rectified keyframe camera), intensity, and the
// inverse-compositional Jacobian of the intensity with respect to the twist.
struct LevelPoints {
  std::vector<Eigen::Vector3f> p;
  std::vector<float> intensity;
  std::vector<Vec6> J;
};

}  // namespace

bool DirectOdometryOptions::Check() const {
  return levels >= 1 && levels <= 6 && iterations >= 1 && min_gradient >= 0 && max_points >= 50 && huber > 0 &&
         keyframe_visible > 0 && keyframe_visible < 1 && keyframe_motion > 0 && keyframe_rotation_deg > 0 && max_rms > 0 &&
         features >= 50 && feature_min_inliers >= 6 && feature_check_px > 0 && feature_trust_inliers >= 0 &&
         map_keyframes >= 0 && depth.Check() && ba.Check();
}

struct DirectOdometry::Impl {
  DirectOdometryOptions o;
  StereoRectifier rig;
  Camera cam0{};
  std::vector<cv::Mat> valid;  // per level: rectified pixels with a raw source (eroded)
  // The keyframe.
  std::vector<LevelPoints> kf;
  Eigen::Isometry3d kf_from_world = Eigen::Isometry3d::Identity();  // rectified frames
  double kf_median_depth = 0.0;
  // The motion so far (rectified frames).
  Eigen::Isometry3d prev_from_world = Eigen::Isometry3d::Identity(), velocity = Eigen::Isometry3d::Identity();
  double alpha = 1.0, beta = 0.0;  // brightness: I_kf ≈ α·I_cur + β
  int frames = 0;
  // The feature start: the keyframe's ORB features with their stereo depth (rectified keyframe
  // camera), matched in each frame; PnP gives a start the photometric minimum cannot run away
  // from, and a check on the photometric result.
  cv::Ptr<cv::ORB> orb;
  cv::Mat kf_descriptors;
  std::vector<cv::Point3f> kf_features;
  cv::Mat rect8;  // the current frame's rectified grey image (Pyramid)
  // Its ORB features, detected once (by FeaturePose or MakeKeyframe, whichever runs first).
  bool rect8_detected = false;
  std::vector<cv::KeyPoint> rect8_keypoints;
  cv::Mat rect8_descriptors;
  int feature_starts = 0;  // frames whose pose came from the feature start
  // The keyframe's features followed frame to frame by pyramidal Lucas–Kanade (forward-backward
  // checked), for the feature start's PnP beside the ORB matches. Index into kf_features, pixel
  // in the last frame.
  std::vector<int> klt_index;
  std::vector<cv::Point2f> klt_pixels;
  cv::Mat klt_prev;
  int feature_overrides = 0;  // frames whose pose is the features' own (photometric fit overruled)
  // The keyframe map: the last map_keyframes + 1 keyframes' features in the world (rectified
  // first camera), the current keyframe's last.
  struct MapKeyframe {
    cv::Mat descriptors;
    std::vector<cv::Point3f> world;
  };
  std::vector<MapKeyframe> map;
  int map_keyframes = 0;  // 0 without the feature start
  int map_anchors = 0;    // keyframes whose pose came from the map
  // The keyframe bundle adjustment's input (options.bundle_adjust): every keyframe's features, and
  // each frame's keyframe (index into ba) and pose relative to it (rectified).
  std::vector<BaKeyframe> ba;
  std::vector<int> frame_kf;
  std::vector<BaFrame> ba_frames;  // the frames' features (none for keyframes)
  int relocated = 0;
  std::vector<Eigen::Isometry3d, Eigen::aligned_allocator<Eigen::Isometry3d>> frame_from_kf;

  Impl(const io::Calibration& c, cv::Size size, const DirectOdometryOptions& options)
      : o(options), rig(c, size, options.depth.height) {
    map_keyframes = o.feature_start ? o.map_keyframes : 0;
    if (!o.Check()) throw base::InputError("direct odometry: invalid options");
    cam0 = {rig.fx(), rig.fy(), rig.cx(), rig.cy()};
    if (o.feature_start) orb = cv::ORB::create(o.features, 1.2f, 4, 15, 0, 2, cv::ORB::HARRIS_SCORE, 15, 7);
    cv::Mat source;
    rig.RectifyLeft(cv::Mat(size, CV_8U, cv::Scalar(255)), &source, true);
    cv::erode(source, source, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(7, 7)));
    valid.push_back(source);
    for (int l = 1; l < o.levels; ++l) {
      cv::Mat half;
      cv::resize(valid.back(), half, cv::Size((valid.back().cols + 1) / 2, (valid.back().rows + 1) / 2), 0, 0,
                 cv::INTER_NEAREST);
      cv::erode(half, half, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
      valid.push_back(half);
    }
  }

  std::vector<cv::Mat> Pyramid(const cv::Mat& left) {
    cv::Mat grey, rect, f;
    if (left.channels() == 3) {
      cv::cvtColor(left, grey, cv::COLOR_BGR2GRAY);
    } else {
      grey = left;
    }
    rig.RectifyLeft(grey, &rect);
    rect8 = rect;
    rect8_detected = false;
    rect.convertTo(f, CV_32F);
    if (o.normalise_lighting) {
      // The scope's own light falls off with distance and the lens vignettes: both are smooth
      // over the image and move with the camera, not the tissue (a 2.7 % bias of the translation
      // on the phantom). Divide them out: I / its large-scale mean (normalised convolution, so
      // that the black border of the rectified view does not darken its edge).
      cv::Mat m, num, den;
      valid[0].convertTo(m, CV_32F, 1.0 / 255.0);
      const double sigma = o.lighting_scale * f.rows;
      cv::GaussianBlur(f.mul(m), num, cv::Size(), sigma);
      cv::GaussianBlur(m, den, cv::Size(), sigma);
      f = 128.0f * f.mul(den) / (num + 1.0f);
    }
    if (o.smoothing > 0) cv::GaussianBlur(f, f, cv::Size(), o.smoothing);
    std::vector<cv::Mat> pyr{f};
    for (int l = 1; l < o.levels; ++l) {
      cv::Mat half;
      cv::pyrDown(pyr.back(), half, cv::Size((pyr.back().cols + 1) / 2, (pyr.back().rows + 1) / 2));
      pyr.push_back(half);
    }
    return pyr;
  }

  // The keyframe's pixels from its own stereo pair: strong gradients with a disparity.
  void MakeKeyframe(const cv::Mat& left, const cv::Mat& right, const std::vector<cv::Mat>& pyr,
                    const Eigen::Isometry3d& from_world) {
    const StereoDepthResult d = ComputeStereoDepth(left, right, rig, cv::Mat(), o.depth);
    const double fB = rig.fx() * rig.baseline_mm();
    kf.assign(o.levels, {});
    std::vector<float> depths;
    for (int l = 0; l < o.levels; ++l) {
      const Camera c = cam0.Level(l);
      const cv::Mat& I = pyr[l];
      const int s = 1 << l;
      // An even spread (as DSO selects): the image cut into cells holding about max_points in
      // all, the strongest gradient of each cell that has a depth.
      const int cell = std::max(3, static_cast<int>(std::sqrt(static_cast<double>(I.rows) * I.cols / o.max_points)));
      std::vector<cv::Point> chosen;
      for (int cy0 = 2; cy0 + 2 < I.rows; cy0 += cell)
        for (int cx0 = 2; cx0 + 2 < I.cols; cx0 += cell) {
          float best = o.min_gradient;
          cv::Point pick(-1, -1);
          for (int y = cy0; y < std::min(cy0 + cell, I.rows - 2); ++y)
            for (int x = cx0; x < std::min(cx0 + cell, I.cols - 2); ++x) {
              if (!valid[l].at<unsigned char>(y, x) || I.at<float>(y, x) >= 250.0f) continue;  // a clipped highlight
              const float gx = 0.5f * (I.at<float>(y, x + 1) - I.at<float>(y, x - 1));
              const float gy = 0.5f * (I.at<float>(y + 1, x) - I.at<float>(y - 1, x));
              const float g = std::sqrt(gx * gx + gy * gy);
              if (g <= best) continue;
              const int x0 = std::min(d.disparity.cols - 1, x * s + s / 2), y0 = std::min(d.disparity.rows - 1, y * s + s / 2);
              // Only matched disparities (smoothed by the refinement): its fills of unmatched
              // areas — the left strip the right eye does not see, highlights — are guesses.
              const float disp = d.disparity.at<float>(y0, x0);
              if (!std::isfinite(disp) || !std::isfinite(d.disparity_raw.at<float>(y0, x0)) ||
                  disp - rig.disparity_offset() <= 0.5) {
                continue;
              }
              best = g;
              pick = cv::Point(x, y);
            }
          if (pick.x >= 0) chosen.push_back(pick);
        }
      LevelPoints& lp = kf[l];
      for (const cv::Point& q : chosen) {
        const int x = q.x, y = q.y;
        const int x0 = std::min(d.disparity.cols - 1, x * s + s / 2), y0 = std::min(d.disparity.rows - 1, y * s + s / 2);
        const float disp = d.disparity.at<float>(y0, x0);
        if (!std::isfinite(disp) || disp - rig.disparity_offset() <= 0.5) continue;
        const double Z = fB / (disp - rig.disparity_offset());
        const Eigen::Vector3d P((x - c.cx) * Z / c.fx, (y - c.cy) * Z / c.fy, Z);
        const float gx = 0.5f * (I.at<float>(y, x + 1) - I.at<float>(y, x - 1));
        const float gy = 0.5f * (I.at<float>(y + 1, x) - I.at<float>(y - 1, x));
        Eigen::Matrix<double, 2, 3> du;
        du << c.fx / Z, 0, -c.fx * P.x() / (Z * Z), 0, c.fy / Z, -c.fy * P.y() / (Z * Z);
        Eigen::Matrix<double, 3, 6> dp;
        dp << Eigen::Matrix3d::Identity(), -Hat(P);
        const Vec6 J = (Eigen::RowVector2d(gx, gy) * du * dp).transpose();
        lp.p.push_back(P.cast<float>());
        lp.intensity.push_back(I.at<float>(y, x));
        lp.J.push_back(J);
        if (l == 0) depths.push_back(static_cast<float>(Z));
      }
    }
    if (!depths.empty()) {
      std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
      kf_median_depth = depths[depths.size() / 2];
    }
    kf_features.clear();
    kf_descriptors = cv::Mat();
    if (orb) {
      DetectCurrent();
      const std::vector<cv::KeyPoint>& kps = rect8_keypoints;
      const cv::Mat& desc = rect8_descriptors;
      std::vector<int> keep;
      for (std::size_t i = 0; i < kps.size(); ++i) {
        const int x = std::clamp(static_cast<int>(std::lround(kps[i].pt.x)), 0, d.disparity.cols - 1);
        const int y = std::clamp(static_cast<int>(std::lround(kps[i].pt.y)), 0, d.disparity.rows - 1);
        const float disp = d.disparity.at<float>(y, x);
        if (!std::isfinite(disp) || !std::isfinite(d.disparity_raw.at<float>(y, x)) || disp - rig.disparity_offset() <= 0.5) {
          continue;
        }
        const double Z = fB / (disp - rig.disparity_offset());
        kf_features.emplace_back(static_cast<float>((kps[i].pt.x - cam0.cx) * Z / cam0.fx),
                                 static_cast<float>((kps[i].pt.y - cam0.cy) * Z / cam0.fy), static_cast<float>(Z));
        keep.push_back(static_cast<int>(i));
      }
      kf_descriptors.create(static_cast<int>(keep.size()), 32, CV_8U);
      for (std::size_t i = 0; i < keep.size(); ++i) desc.row(keep[i]).copyTo(kf_descriptors.row(static_cast<int>(i)));
      klt_index.clear();
      klt_pixels.clear();
      for (std::size_t i = 0; i < keep.size(); ++i) {
        klt_index.push_back(static_cast<int>(i));
        klt_pixels.push_back(kps[keep[i]].pt);
      }
      klt_prev = rect8.clone();
      if (o.bundle_adjust) {
        BaKeyframe b;
        b.camera_from_world = from_world;
        b.points = kf_features;
        for (int i : keep) b.pixels.push_back(kps[i].pt);
        b.descriptors = kf_descriptors.clone();
        b.median_depth = kf_median_depth;
        ba.push_back(std::move(b));
      }
    }
    kf_from_world = from_world;
    alpha = 1.0;
    beta = 0.0;
    if (orb && map_keyframes > 0) {
      MapKeyframe mk;
      mk.descriptors = kf_descriptors.clone();
      const Eigen::Isometry3d world_from_kf = from_world.inverse();
      for (const cv::Point3f& q : kf_features) {
        const Eigen::Vector3d w = world_from_kf * Eigen::Vector3d(q.x, q.y, q.z);
        mk.world.emplace_back(static_cast<float>(w.x()), static_cast<float>(w.y()), static_cast<float>(w.z()));
      }
      map.push_back(std::move(mk));
      if (map.size() > static_cast<std::size_t>(map_keyframes) + 1) map.erase(map.begin());
    }
  }

  // A new keyframe's pose from the map of the keyframes before the current one (PnP of this
  // frame's ORB features against their world points): the chain of keyframes drifts by each
  // link's error, the older keyframes anchor it. false when fewer than 40 agree or the map's
  // pose is far from the chain's (a wrong match set).
  bool MapPose(const Eigen::Isometry3d& chained, Eigen::Isometry3d* cur_from_world) {
    if (!orb || map.size() < 2) return false;
    DetectCurrent();
    if (rect8_keypoints.size() < 12) return false;
    std::vector<cv::Point3f> obj;
    std::vector<cv::Point2f> img;
    cv::BFMatcher matcher(cv::NORM_HAMMING);
    for (std::size_t k = 0; k + 1 < map.size(); ++k) {  // not the current keyframe (the chain's own)
      if (map[k].world.size() < 12) continue;
      std::vector<std::vector<cv::DMatch>> knn;
      matcher.knnMatch(rect8_descriptors, map[k].descriptors, knn, 2);
      for (const auto& mm : knn) {
        if (mm.size() < 2 || mm[0].distance > 0.8f * mm[1].distance || mm[0].distance > 64) continue;
        obj.push_back(map[k].world[mm[0].trainIdx]);
        img.push_back(rect8_keypoints[mm[0].queryIdx].pt);
      }
    }
    if (obj.size() < 40) return false;
    const cv::Mat K = (cv::Mat_<double>(3, 3) << cam0.fx, 0, cam0.cx, 0, cam0.fy, cam0.cy, 0, 0, 1);
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    try {
      if (!cv::solvePnPRansac(obj, img, K, cv::noArray(), rvec, tvec, false, 300, 2.0f, 0.999, inliers, cv::SOLVEPNP_AP3P))
        return false;
    } catch (const cv::Exception&) {
      return false;
    }
    if (inliers.size() < 40) return false;
    std::vector<cv::Point3f> o2;
    std::vector<cv::Point2f> i2;
    for (int i : inliers) o2.push_back(obj[i]), i2.push_back(img[i]);
    cv::solvePnPRefineLM(o2, i2, K, cv::noArray(), rvec, tvec);
    const Eigen::Isometry3d T = io::PoseFromRodrigues(rvec, tvec);
    const Eigen::Isometry3d d = T * chained.inverse();
    if (d.translation().norm() > 0.1 * kf_median_depth || Eigen::AngleAxisd(d.linear()).angle() * 180 / M_PI > 5) return false;
    *cur_from_world = T;
    return true;
  }

  // Aligns the current pyramid to the keyframe; T = current_from_keyframe (in/out). Returns the
  // finest level's RMS, points used and the fraction of the keyframe's pixels in view.
  struct Linearised {
    Mat8 H = Mat8::Zero();
    Vec8 g = Vec8::Zero();
    double cost = 0.0;   // mean robust cost
    double sigma = 1.0;  // the residuals' robust scale used
    double rms = 0.0;
    int n = 0;
  };

  // The keyframe's level-l pixels in the current image at (T, α, β): Student-t weighted normal
  // equations (ν = 5, as dense visual odometry weighs: the few pixels with a wrong depth or a
  // highlight must not pull the pose) on the residuals' robust scale, 1.4826·MAD (or `sigma`
  // when given, to compare two candidates on one scale).
  Linearised Evaluate(int l, const std::vector<cv::Mat>& pyr, const Eigen::Isometry3d& T, double a, double b,
                      double sigma, bool normal_equations) {
    const Camera c = cam0.Level(l);
    const cv::Mat& I = pyr[l];
    const LevelPoints& lp = kf[l];
    const cv::Mat& ok = valid[l];
    const Eigen::Matrix3f R = T.linear().cast<float>();
    const Eigen::Vector3f t = T.translation().cast<float>();
    es_.clear();
    Js_.clear();
    double sq = 0;
    for (std::size_t i = 0; i < lp.p.size(); ++i) {
      const Eigen::Vector3f Q = R * lp.p[i] + t;
      if (Q.z() <= 1e-3f) continue;
      const float u = static_cast<float>(c.fx * Q.x() / Q.z() + c.cx), v = static_cast<float>(c.fy * Q.y() / Q.z() + c.cy);
      if (!(u >= 1 && v >= 1 && u < I.cols - 2 && v < I.rows - 2)) continue;
      if (!ok.at<unsigned char>(static_cast<int>(v + 0.5f), static_cast<int>(u + 0.5f))) continue;
      const float Ic = Bilinear(I, u, v);
      const double e = lp.intensity[i] - (a * Ic + b);
      es_.push_back(e);
      sq += e * e;
      if (!normal_equations) continue;
      // Forward compositional: the current image's gradient at the warped point.
      // ∂e/∂(v, ω) = −d·[I | −[Q]×] with d = α∇I·∂π/∂Q: −d for v, −(Q × d) for ω.
      const double gx = 0.5 * (Bilinear(I, u + 1, v) - Bilinear(I, u - 1, v));
      const double gy = 0.5 * (Bilinear(I, u, v + 1) - Bilinear(I, u, v - 1));
      const double X = Q.x(), Y = Q.y(), Z = Q.z(), iz = 1.0 / Z;
      const double dx = a * gx * c.fx * iz, dy = a * gy * c.fy * iz;
      const double dz = -(dx * X + dy * Y) * iz;
      Vec8 J;
      J << -dx, -dy, -dz, dy * Z - dz * Y, dz * X - dx * Z, dx * Y - dy * X, -Ic, -1.0;
      Js_.push_back(J);
    }
    Linearised L;
    L.n = static_cast<int>(es_.size());
    if (L.n < 30) return L;
    L.rms = std::sqrt(sq / L.n);
    if (sigma > 0) {
      L.sigma = sigma;
    } else {
      abs_.resize(es_.size());
      for (std::size_t i = 0; i < es_.size(); ++i) abs_[i] = std::abs(es_[i]);
      std::nth_element(abs_.begin(), abs_.begin() + abs_.size() / 2, abs_.end());
      L.sigma = std::max(0.5, 1.4826 * abs_[abs_.size() / 2]);
    }
    constexpr double nu = 5.0;
    double cost = 0;
    for (std::size_t i = 0; i < es_.size(); ++i) {
      const double r2 = (es_[i] / L.sigma) * (es_[i] / L.sigma);
      cost += std::log1p(r2 / nu);
      if (!normal_equations) continue;
      const double w = (nu + 1.0) / (nu + r2);
      L.H.noalias() += w * Js_[i] * Js_[i].transpose();
      L.g.noalias() += w * es_[i] * Js_[i];
    }
    // Points that leave the view cost as much as an outlier of 3σ.
    const int lost = static_cast<int>(lp.p.size()) - L.n;
    L.cost = (cost + lost * std::log1p(9.0 / nu)) / std::max<std::size_t>(1, lp.p.size());
    if (normal_equations) {
      L.H(6, 6) += 1.0 * L.n;  // weak priors on the brightness change: it drifts on few pixels
      L.H(7, 7) += 0.01 * L.n;
    }
    return L;
  }

  // Aligns the current pyramid to the keyframe, coarse to fine; T = current_from_keyframe
  // (in/out). Levenberg–Marquardt on the robust cost: a step that raises it is retried with
  // more damping. Returns the finest level's RMS, points used and the fraction of the
  // keyframe's pixels in view.
  double Align(const std::vector<cv::Mat>& pyr, Eigen::Isometry3d* T, double* rms, int* used, double* visible) {
    double final_cost = std::numeric_limits<double>::infinity();
    for (int l = o.levels - 1; l >= 0; --l) {
      double lambda = 1e-3;
      Linearised L = Evaluate(l, pyr, *T, alpha, beta, -1.0, true);
      for (int it = 0; it < o.iterations && L.n >= 30; ++it) {
        bool accepted = false;
        Vec8 delta = Vec8::Zero();
        for (int attempt = 0; attempt < 6 && !accepted; ++attempt) {
          Mat8 A = L.H;
          A.diagonal() *= 1.0 + lambda;
          delta = -A.ldlt().solve(L.g);
          if (!delta.allFinite()) break;
          const Eigen::Isometry3d Tc = Exp(delta.head<6>()) * *T;
          const double ac = std::clamp(alpha + delta[6], 0.5, 2.0), bc = std::clamp(beta + delta[7], -80.0, 80.0);
          const Linearised C = Evaluate(l, pyr, Tc, ac, bc, L.sigma, false);
          if (C.n >= 30 && C.cost <= L.cost) {
            *T = Tc;
            alpha = ac;
            beta = bc;
            accepted = true;
            lambda = std::max(1e-6, lambda * 0.25);
          } else {
            lambda *= 8.0;
          }
        }
        if (!accepted || delta.head<6>().norm() < 1e-6) break;
        L = Evaluate(l, pyr, *T, alpha, beta, -1.0, true);
      }
      if (l == 0) {
        *rms = L.rms;
        *used = L.n;
        *visible = kf[0].p.empty() ? 0.0 : static_cast<double>(L.n) / kf[0].p.size();
        // On one scale for both starts compared in Track: the keyframe's own noise-free scale.
        if (L.n >= 30) final_cost = Evaluate(0, pyr, *T, alpha, beta, 10.0, false).cost;
      }
    }
    return final_cost;
  }

  void DetectCurrent() {
    if (rect8_detected) return;
    orb->detectAndCompute(rect8, valid[0], rect8_keypoints, rect8_descriptors);
    rect8_detected = true;
  }

  // The keyframe's feature tracks advanced to the current frame (once per frame, before any
  // use): forward and backward Lucas–Kanade, a track kept when it returns within 1 px.
  void AdvanceTracks() {
    if (klt_prev.empty() || klt_pixels.empty() || klt_prev.size() != rect8.size()) return;
    std::vector<cv::Point2f> next, back;
    std::vector<unsigned char> st, st_back;
    std::vector<float> err;
    const cv::TermCriteria stop(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 20, 0.03);
    cv::calcOpticalFlowPyrLK(klt_prev, rect8, klt_pixels, next, st, err, cv::Size(21, 21), 3, stop);
    cv::calcOpticalFlowPyrLK(rect8, klt_prev, next, back, st_back, err, cv::Size(21, 21), 3, stop);
    std::size_t kept = 0;
    for (std::size_t i = 0; i < next.size(); ++i) {
      const cv::Point2f d = back[i] - klt_pixels[i];
      if (!st[i] || !st_back[i] || d.dot(d) > 1.0f || next[i].x < 0 || next[i].y < 0 || next[i].x >= rect8.cols ||
          next[i].y >= rect8.rows || !valid[0].at<unsigned char>(static_cast<int>(next[i].y), static_cast<int>(next[i].x))) {
        continue;
      }
      klt_index[kept] = klt_index[i];
      klt_pixels[kept] = next[i];
      ++kept;
    }
    klt_index.resize(kept);
    klt_pixels.resize(kept);
    klt_prev = rect8.clone();
  }

  // PnP (RANSAC at 2 px, then LM) of object ↔ image; false below feature_min_inliers.
  bool SolvePose(const std::vector<cv::Point3f>& obj, const std::vector<cv::Point2f>& img, Eigen::Isometry3d* T,
                 std::vector<cv::Point3f>* object, std::vector<cv::Point2f>* image) const {
    if (static_cast<int>(obj.size()) < o.feature_min_inliers) return false;
    const cv::Mat K = (cv::Mat_<double>(3, 3) << cam0.fx, 0, cam0.cx, 0, cam0.fy, cam0.cy, 0, 0, 1);
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    try {
      if (!cv::solvePnPRansac(obj, img, K, cv::noArray(), rvec, tvec, false, 200, 2.0f, 0.999, inliers, cv::SOLVEPNP_AP3P)) {
        return false;
      }
    } catch (const cv::Exception&) {
      return false;
    }
    if (static_cast<int>(inliers.size()) < o.feature_min_inliers) return false;
    object->clear();
    image->clear();
    for (int i : inliers) {
      object->push_back(obj[i]);
      image->push_back(img[i]);
    }
    cv::solvePnPRefineLM(*object, *image, K, cv::noArray(), rvec, tvec);
    *T = io::PoseFromRodrigues(rvec, tvec);
    return true;
  }

  // current_from_keyframe by PnP of the keyframe's features matched in the current frame (ratio
  // test) and of their tracks (RANSAC at 2 px); false when fewer than `feature_min_inliers`
  // agree. `object` and `image` receive the inliers, to check another pose against them.
  bool FeaturePose(Eigen::Isometry3d* T, std::vector<cv::Point3f>* object, std::vector<cv::Point2f>* image) {
    if (!orb || kf_features.size() < 12) return false;
    DetectCurrent();
    const std::vector<cv::KeyPoint>& kps = rect8_keypoints;
    const cv::Mat& desc = rect8_descriptors;
    std::vector<cv::Point3f> obj;
    std::vector<cv::Point2f> img;
    if (kps.size() >= 12) {
      cv::BFMatcher matcher(cv::NORM_HAMMING);
      std::vector<std::vector<cv::DMatch>> knn;
      matcher.knnMatch(desc, kf_descriptors, knn, 2);
      for (const auto& m : knn) {
        if (m.size() < 2 || m[0].distance > 0.8f * m[1].distance || m[0].distance > 64) continue;
        obj.push_back(kf_features[m[0].trainIdx]);
        img.push_back(kps[m[0].queryIdx].pt);
      }
    }
    // And the tracks, in one RANSAC with the matches: followed frame to frame they hold on where
    // the descriptors of a weakly textured view stop matching or match features that move with
    // the scope's light, while the matches (to the keyframe itself) do not drift as tracks do.
    if (o.feature_tracks) {
      for (std::size_t i = 0; i < klt_index.size(); ++i) {
        obj.push_back(kf_features[klt_index[i]]);
        img.push_back(klt_pixels[i]);
      }
    }
    return SolvePose(obj, img, T, object, image);
  }

  // RMS reprojection [px] of the feature inliers under current_from_keyframe T.
  double FeatureRms(const Eigen::Isometry3d& T, const std::vector<cv::Point3f>& object,
                    const std::vector<cv::Point2f>& image) const {
    double sum = 0;
    int n = 0;
    for (std::size_t i = 0; i < object.size(); ++i) {
      const Eigen::Vector3d q = T * Eigen::Vector3d(object[i].x, object[i].y, object[i].z);
      if (q.z() <= 1e-6) return std::numeric_limits<double>::infinity();
      const double du = cam0.fx * q.x() / q.z() + cam0.cx - image[i].x, dv = cam0.fy * q.y() / q.z() + cam0.cy - image[i].y;
      sum += du * du + dv * dv;
      ++n;
    }
    return n ? std::sqrt(sum / n) : std::numeric_limits<double>::infinity();
  }

  // Rectified → unrectified left camera: A·T·Aᵀ with A = left_from_rect.
  Eigen::Isometry3d Unrectified(const Eigen::Isometry3d& T) const {
    Eigen::Isometry3d A = Eigen::Isometry3d::Identity();
    A.linear() = rig.left_from_rect();
    return A * T * A.inverse();
  }

  std::vector<double> es_, abs_;
  std::vector<Vec8, Eigen::aligned_allocator<Vec8>> Js_;
};

DirectOdometry::DirectOdometry(const io::Calibration& calibration, cv::Size raw_size, const DirectOdometryOptions& options)
    : impl_(std::make_unique<Impl>(calibration, raw_size, options)) {}
DirectOdometry::~DirectOdometry() = default;
const StereoRectifier& DirectOdometry::rectifier() const { return impl_->rig; }
int DirectOdometry::feature_starts() const { return impl_->feature_starts; }
int DirectOdometry::map_anchors() const { return impl_->map_anchors; }
int DirectOdometry::feature_overrides() const { return impl_->feature_overrides; }

std::vector<Eigen::Isometry3d> DirectOdometry::AdjustedPoses(KeyframeBaResult* report) const {
  const Impl& m = *impl_;
  KeyframeBaResult r;
  if (m.ba.size() >= 2 && m.frame_kf.size() == static_cast<std::size_t>(m.frames)) {
    r = AdjustKeyframes(m.ba, m.cam0.fx, m.cam0.fy, m.cam0.cx, m.cam0.cy, m.valid[0].size(), m.o.ba);
  } else {
    r.message = m.o.bundle_adjust ? "fewer than two keyframes with features" : "not asked for";
  }
  std::vector<Eigen::Isometry3d> poses;
  if (r.adjusted) {
    poses.resize(m.frames);
    std::vector<char> relocated(m.frames, 0);
    base::SharedThreadPool().ParallelFor(0, m.frames, [&](std::ptrdiff_t f) {
      Eigen::Isometry3d T = m.frame_from_kf[f] * r.camera_from_world[m.frame_kf[f]];
      relocated[f] = RelocateFrame(m.ba_frames[f], m.ba, r.camera_from_world, m.cam0.fx, m.cam0.fy, m.cam0.cx, m.cam0.cy, m.o.ba, &T);
      poses[f] = m.Unrectified(T);
    });
    r.frames_relocated = static_cast<int>(std::count(relocated.begin(), relocated.end(), 1));
  }
  if (report) *report = std::move(r);
  return poses;
}

OdometryFrame DirectOdometry::Track(const cv::Mat& left, const cv::Mat& right) {
  Impl& m = *impl_;
  const auto t0 = std::chrono::steady_clock::now();
  OdometryFrame out;
  const std::vector<cv::Mat> pyr = m.Pyramid(left);
  if (m.o.feature_tracks) m.AdvanceTracks();
  Eigen::Isometry3d cur_from_world = Eigen::Isometry3d::Identity();
  if (m.frames == 0) {
    m.MakeKeyframe(left, right, pyr, Eigen::Isometry3d::Identity());
    out.keyframe = true;
  } else {
    const Eigen::Isometry3d predicted = m.velocity * m.prev_from_world;
    // Two starts — the constant-velocity prediction and the last pose — the better kept: one
    // wrong alignment would otherwise enter the velocity and push the next start further off.
    Eigen::Isometry3d T = predicted * m.kf_from_world.inverse();
    double rms = 0, visible = 0;
    int used = 0;
    const double a0 = m.alpha, b0 = m.beta;
    const double cost = m.Align(pyr, &T, &rms, &used, &visible);
    double best_cost = cost;
    if (m.frames > 1) {
      const double a1 = m.alpha, b1 = m.beta;
      m.alpha = a0;
      m.beta = b0;
      Eigen::Isometry3d T2 = m.prev_from_world * m.kf_from_world.inverse();
      double rms2 = 0, visible2 = 0;
      int used2 = 0;
      const double cost2 = m.Align(pyr, &T2, &rms2, &used2, &visible2);
      if (cost2 < cost) {
        best_cost = cost2;
        T = T2;
        rms = rms2;
        visible = visible2;
        used = used2;
      } else {
        m.alpha = a1;
        m.beta = b1;
      }
    }
    // The feature start: when the keyframe's features place the frame elsewhere than the
    // photometric result (their reprojection under it over `feature_check_px`), align from
    // the features' pose too, and keep whichever of the two agrees with the features, the
    // lower photometric cost deciding between two that both do.
    Eigen::Isometry3d Tf;
    std::vector<cv::Point3f> fobj;
    std::vector<cv::Point2f> fimg;
    if (m.o.feature_start && m.FeaturePose(&Tf, &fobj, &fimg)) {
      const double base_rms = m.FeatureRms(Tf, fobj, fimg);
      const double photometric_rms = m.FeatureRms(T, fobj, fimg);
      if (photometric_rms > m.o.feature_check_px + base_rms) {
        const double a1 = m.alpha, b1 = m.beta;
        Eigen::Isometry3d T3 = Tf;
        double rms3 = 0, visible3 = 0;
        int used3 = 0;
        const double cost3 = m.Align(pyr, &T3, &rms3, &used3, &visible3);
        const double feature3 = m.FeatureRms(T3, fobj, fimg);
        const bool agrees3 = feature3 <= m.o.feature_check_px + base_rms;
        if (agrees3 || (feature3 < photometric_rms && cost3 < best_cost)) {
          T = T3;
          rms = rms3;
          visible = visible3;
          used = used3;
          ++m.feature_starts;
        } else if (m.o.feature_trust_inliers > 0 && static_cast<int>(fobj.size()) >= m.o.feature_trust_inliers) {
          // The photometric minimum lies elsewhere from either start, and enough features
          // agree on their own pose: the features' pose, the photometric fit overruled (a view
          // whose shading, moving with the scope's light, outweighs its texture).
          T = Tf;
          m.alpha = a1;
          m.beta = b1;
          const auto at = m.Evaluate(0, pyr, T, m.alpha, m.beta, -1.0, false);
          rms = at.rms;
          used = at.n;
          visible = m.kf[0].p.empty() ? 0.0 : static_cast<double>(at.n) / m.kf[0].p.size();
          ++m.feature_starts;
          ++m.feature_overrides;
        } else {
          m.alpha = a1;
          m.beta = b1;
        }
      }
    }
    out.rms = rms;
    out.points = used;
    // Lost: too few pixels, too poor a fit, or a jump no scope makes between two frames (half
    // the scene's depth, 30°); the pose then stays the last one and a new keyframe starts there.
    const double jump_deg = Eigen::AngleAxisd(T.linear()).angle() * 180.0 / M_PI;
    out.tracked = used >= 50 && rms <= m.o.max_rms && T.matrix().allFinite() &&
                  T.translation().norm() < 0.5 * m.kf_median_depth && jump_deg < 30.0;
    cur_from_world = out.tracked ? T * m.kf_from_world : m.prev_from_world;
    // Back onto SO(3): the velocity's inverse assumes an orthonormal rotation, and its error
    // would otherwise grow by a factor each frame (1e-15 to 1e-3 in 40 frames, measured).
    cur_from_world.linear() = Eigen::Quaterniond(cur_from_world.linear()).normalized().toRotationMatrix();
    const Eigen::Isometry3d from_kf = cur_from_world * m.kf_from_world.inverse();
    const double angle = Eigen::AngleAxisd(from_kf.linear()).angle() * 180.0 / M_PI;
    if (!out.tracked || visible < m.o.keyframe_visible || from_kf.translation().norm() > m.o.keyframe_motion * m.kf_median_depth ||
        angle > m.o.keyframe_rotation_deg) {
      if (out.tracked && m.MapPose(cur_from_world, &cur_from_world)) ++m.map_anchors;
      m.MakeKeyframe(left, right, pyr, cur_from_world);
      out.keyframe = true;
    }
    m.velocity = cur_from_world * m.prev_from_world.inverse();
    if (!out.tracked) m.velocity = Eigen::Isometry3d::Identity();
  }
  m.prev_from_world = cur_from_world;
  ++m.frames;
  if (!m.ba.empty()) {
    m.frame_kf.push_back(static_cast<int>(m.ba.size()) - 1);
    m.frame_from_kf.push_back(cur_from_world * m.ba.back().camera_from_world.inverse());
    BaFrame bf;
    if (!out.keyframe && m.rect8_detected && m.o.ba.relocate_frames) {
      for (const cv::KeyPoint& k : m.rect8_keypoints) bf.pixels.push_back(k.pt);
      bf.descriptors = m.rect8_descriptors.clone();
      bf.keyframes = {m.frame_kf.back(), m.frame_kf.back() + 1};
    }
    m.ba_frames.push_back(std::move(bf));
  }
  out.camera_from_world = m.Unrectified(cur_from_world);
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace resectar::recon
