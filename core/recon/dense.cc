#include "core/recon/dense.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/options.h"

namespace resectar::recon {

bool DenseOptions::Check() const {
  RESECTAR_CHECK_OPTION(image_scale >= 0.1 && image_scale <= 1.0);
  RESECTAR_CHECK_OPTION(block_size >= 1 && block_size % 2 == 1 && block_size <= 21);
  RESECTAR_CHECK_OPTION(min_angle_deg > 0 && min_angle_deg < max_angle_deg && max_angle_deg < 90);
  RESECTAR_CHECK_OPTION(consistency > 0 && consistency < 0.2 && min_agreeing_views >= 0);
  RESECTAR_CHECK_OPTION(voxel_px > 0 && min_neighbours >= 0 && min_neighbours <= 26);
  RESECTAR_CHECK_OPTION(edge_jump > 0 && edge_jump < 1);
  RESECTAR_CHECK_OPTION(max_along >= 0 && max_along < 1 && max_axis_angle_deg > 0);
  return true;
}

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

cv::Mat ToCv(const Eigen::Matrix3d& m) {
  cv::Mat out(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.at<double>(r, c) = m(r, c);
  return out;
}

// K of an image resized by `s` (pixel centres kept: x' = s (x + 0.5) − 0.5).
Eigen::Matrix3d ScaleK(const Eigen::Matrix3d& K, double s) {
  Eigen::Matrix3d k = K;
  k(0, 0) *= s;
  k(1, 1) *= s;
  k(0, 1) *= s;
  k(0, 2) = s * (K(0, 2) + 0.5) - 0.5;
  k(1, 2) = s * (K(1, 2) + 0.5) - 0.5;
  return k;
}

}  // namespace

DepthMap DepthFromPair(const cv::Mat& image_a, const Eigen::Matrix3d& K_a_full, const cv::Mat& image_b,
                       const Eigen::Matrix3d& K_b_full, const Eigen::Isometry3d& b_from_a, double z_min, double z_max,
                       const DenseOptions& o) {
  DepthMap map;
  const double s = o.image_scale;
  cv::Mat a, b;
  cv::resize(image_a, a, cv::Size(), s, s, cv::INTER_AREA);
  cv::resize(image_b, b, cv::Size(), s, s, cv::INTER_AREA);
  const Eigen::Matrix3d Ka = ScaleK(K_a_full, s), Kb = ScaleK(K_b_full, s);
  map.K_scaled = Ka;
  map.depth = cv::Mat::zeros(a.rows, a.cols, CV_32F);
  const cv::Size size(a.cols, a.rows);
  const cv::Mat zero = cv::Mat::zeros(1, 5, CV_64F);
  cv::Mat R = ToCv(b_from_a.linear()), T(3, 1, CV_64F);
  for (int i = 0; i < 3; ++i) T.at<double>(i) = b_from_a.translation()[i];
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(ToCv(Ka), zero, ToCv(Kb), zero, size, R, T, R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY, -1.0);  // default scaling: alpha = 0 zooms far in for convergent pairs
  cv::Mat m1x, m1y, m2x, m2y, ra, rb;
  cv::initUndistortRectifyMap(ToCv(Ka), zero, R1, P1, size, CV_32FC1, m1x, m1y);
  cv::initUndistortRectifyMap(ToCv(Kb), zero, R2, P2, size, CV_32FC1, m2x, m2y);
  cv::Mat ga, gb;
  cv::cvtColor(a, ga, cv::COLOR_BGR2GRAY);
  cv::cvtColor(b, gb, cv::COLOR_BGR2GRAY);
  cv::remap(ga, ra, m1x, m1y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  cv::remap(gb, rb, m2x, m2y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  cv::Mat valid_a;  // where the rectified image has a source pixel
  cv::remap(cv::Mat(size, CV_8U, cv::Scalar(255)), valid_a, m1x, m1y, cv::INTER_NEAREST, cv::BORDER_CONSTANT, 0);
  // The rectified baseline may be horizontal or vertical (OpenCV picks), and the partner may be
  // on either side: transpose and mirror so that SGBM sees the partner to the right.
  const bool vertical = std::abs(P2.at<double>(1, 3)) > std::abs(P2.at<double>(0, 3));
  const double fB = -(vertical ? P2.at<double>(1, 3) : P2.at<double>(0, 3));  // f · baseline (signed)
  const double f = P1.at<double>(0, 0), cx = P1.at<double>(0, 2), cy = P1.at<double>(1, 2);
  if (std::abs(fB) < 1e-12) return map;
  if (vertical) {
    cv::transpose(ra, ra);
    cv::transpose(rb, rb);
  }
  const bool mirror = fB < 0;
  if (mirror) {
    cv::flip(ra, ra, 1);
    cv::flip(rb, rb, 1);
  }
  const double afB = std::abs(fB);
  const int d_min = std::max(0, static_cast<int>(std::floor(afB / z_max)));
  const int d_max = static_cast<int>(std::ceil(afB / z_min));
  const int num = std::max(16, ((d_max - d_min) + 15) / 16 * 16);
  if (num > 512) return map;  // depth range too wide for this pair
  // SGBM penalties after OpenCV's documentation: P1 = 8·cn·block², P2 = 32·cn·block².
  const int bs = o.block_size;
  auto sgbm = cv::StereoSGBM::create(d_min, num, bs, 8 * bs * bs, 32 * bs * bs, 1, 0, 10, 100, 1,
                                     cv::StereoSGBM::MODE_SGBM);
  cv::Mat disp16;
  sgbm->compute(ra, rb, disp16);
  cv::Mat disp;
  disp16.convertTo(disp, CV_32F, 1.0 / 16.0);
  if (mirror) cv::flip(disp, disp, 1);
  if (vertical) cv::transpose(disp, disp);
  // Back to 3D in the rectified frame of A, then in A's camera (R1ᵀ), with normals from the
  // rectified grid's neighbours.
  const int H = disp.rows, W = disp.cols;
  cv::Mat pts(H, W, CV_32FC3, cv::Scalar(0, 0, 0));
  cv::Mat ok = cv::Mat::zeros(H, W, CV_8U);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const float d = disp.at<float>(v, u);
      if (!(d > d_min) || !valid_a.at<unsigned char>(v, u)) continue;
      const double z = afB / d;
      if (z < z_min || z > z_max) continue;
      pts.at<cv::Vec3f>(v, u) = cv::Vec3f(static_cast<float>((u - cx) * z / f), static_cast<float>((v - cy) * z / f),
                                          static_cast<float>(z));
      ok.at<unsigned char>(v, u) = 1;
    }
  Eigen::Matrix3d R1e;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R1e(r, c) = R1.at<double>(r, c);
  const Eigen::Matrix3d a_from_rect = R1e.transpose();
  for (int v = 1; v + 1 < H; ++v)
    for (int u = 1; u + 1 < W; ++u) {
      if (!ok.at<unsigned char>(v, u) || !ok.at<unsigned char>(v, u + 1) || !ok.at<unsigned char>(v, u - 1) ||
          !ok.at<unsigned char>(v + 1, u) || !ok.at<unsigned char>(v - 1, u)) {
        continue;
      }
      auto P = [&](int x, int y) {
        const cv::Vec3f q = pts.at<cv::Vec3f>(y, x);
        return Eigen::Vector3d(q[0], q[1], q[2]);
      };
      const Eigen::Vector3d p = P(u, v);
      // Depth edges (the organ's silhouette against the tray): semi-global matching fattens the
      // foreground there, so points whose neighbours jump in depth are dropped.
      bool jump = false;
      for (int dv = -1; dv <= 1 && !jump; ++dv)
        for (int du = -1; du <= 1 && !jump; ++du) {
          const float zn = pts.at<cv::Vec3f>(v + dv, u + du)[2];
          jump = zn <= 0.f || std::abs(zn - p.z()) > o.edge_jump * p.z();
        }
      if (jump) continue;
      Eigen::Vector3d n = (P(u + 1, v) - P(u - 1, v)).cross(P(u, v + 1) - P(u, v - 1));
      if (n.norm() < 1e-12) continue;
      n.normalize();
      if (n.dot(p) > 0) n = -n;  // towards the camera
      const Eigen::Vector3d pa = a_from_rect * p, na = a_from_rect * n;
      // A's pixel (scaled image) for the colour and the depth image.
      const Eigen::Vector3d h = Ka * pa;
      const int x = static_cast<int>(std::lround(h.x() / h.z())), y = static_cast<int>(std::lround(h.y() / h.z()));
      if (x < 0 || y < 0 || x >= a.cols || y >= a.rows) continue;
      float& dz = map.depth.at<float>(y, x);
      if (dz == 0.f || pa.z() < dz) dz = static_cast<float>(pa.z());
      map.points.push_back(pa);  // camera A frame for now; the caller moves them to the world
      map.normals.push_back(na);
      const cv::Vec3b c = a.at<cv::Vec3b>(y, x);
      map.colors.emplace_back(c[2], c[1], c[0]);
    }
  return map;
}

DenseResult FuseDepthMaps(std::vector<DepthMap> maps, double voxel, const DenseOptions& o, const base::Progress& progress) {
  DenseResult result;
  result.depth_maps = static_cast<int>(maps.size());
  struct Acc {
    Eigen::Vector3d p = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero(), c = Eigen::Vector3d::Zero();
    int count = 0;
  };
  auto key = [voxel](const Eigen::Vector3d& p) {
    const long long x = static_cast<long long>(std::floor(p.x() / voxel)), y = static_cast<long long>(std::floor(p.y() / voxel)),
                    z = static_cast<long long>(std::floor(p.z() / voxel));
    return (x & 0x1FFFFF) | ((y & 0x1FFFFF) << 21) | ((z & 0x1FFFFF) << 42);
  };
  std::unordered_map<long long, Acc> grid;
  for (std::size_t i = 0; i < maps.size(); ++i) {
    progress.Report(0.8 * i / std::max<std::size_t>(1, maps.size()), "fusing depth maps");
    progress.ThrowIfCancelled();
    const DepthMap& m = maps[i];
    result.raw_points += static_cast<long long>(m.points.size());
    for (std::size_t k = 0; k < m.points.size(); ++k) {
      const Eigen::Vector3d& p = m.points[k];
      int agree = 0;
      for (std::size_t j = 0; j < maps.size() && agree < o.min_agreeing_views; ++j) {
        if (j == i || maps[j].depth.empty()) continue;
        const Eigen::Vector3d q = maps[j].camera_from_world * p;
        if (q.z() <= 0) continue;
        const Eigen::Vector3d h = maps[j].K_scaled * q;
        const int x = static_cast<int>(std::lround(h.x() / h.z())), y = static_cast<int>(std::lround(h.y() / h.z()));
        if (x < 0 || y < 0 || x >= maps[j].depth.cols || y >= maps[j].depth.rows) continue;
        const float d = maps[j].depth.at<float>(y, x);
        if (d > 0 && std::abs(d - q.z()) < o.consistency * q.z()) ++agree;
      }
      if (agree < o.min_agreeing_views) continue;
      ++result.consistent_points;
      Acc& a = grid[key(p)];
      a.p += p;
      a.n += m.normals[k];
      a.c += m.colors[k].cast<double>();
      ++a.count;
    }
  }
  // Isolated voxels are outliers.
  std::vector<const Acc*> kept;
  kept.reserve(grid.size());
  for (const auto& [k, a] : grid) {
    const Eigen::Vector3d c = a.p / a.count;
    int neighbours = 0;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (dx == 0 && dy == 0 && dz == 0) continue;
          neighbours += grid.count(key(c + voxel * Eigen::Vector3d(dx, dy, dz))) > 0;
        }
    if (neighbours >= o.min_neighbours) kept.push_back(&a);
  }
  // Deterministic order (the hash map's is not): sort by position.
  std::sort(kept.begin(), kept.end(), [](const Acc* a, const Acc* b) {
    const Eigen::Vector3d pa = a->p / a->count, pb = b->p / b->count;
    return std::lexicographical_compare(pa.data(), pa.data() + 3, pb.data(), pb.data() + 3);
  });
  io::PointCloud& cloud = result.cloud;
  cloud.points.resize(static_cast<Eigen::Index>(kept.size()), 3);
  cloud.normals.resize(static_cast<Eigen::Index>(kept.size()), 3);
  cloud.colors.resize(static_cast<Eigen::Index>(kept.size()), 3);
  for (std::size_t i = 0; i < kept.size(); ++i) {
    const Acc& a = *kept[i];
    cloud.points.row(i) = (a.p / a.count).transpose();
    cloud.normals.row(i) = a.n.normalized().transpose();
    cloud.colors.row(i) = (a.c / a.count).array().round().cast<std::uint8_t>().transpose();
  }
  result.ok = cloud.size() > 0;
  result.message = result.ok ? std::to_string(cloud.size()) + " points from " + std::to_string(maps.size()) + " depth maps"
                             : "no depth point was confirmed by a second view";
  progress.Report(1.0, "fused");
  return result;
}

int ChoosePartner(const Eigen::Isometry3d& a, double depth, const std::vector<Eigen::Isometry3d>& candidates,
                  const DenseOptions& o) {
  const Eigen::Vector3d ca = a.inverse().translation();
  const Eigen::Vector3d axis_a = a.linear().row(2).transpose();
  const Eigen::Vector3d target = ca + depth * axis_a;
  int best = -1;
  double best_cost = 1e18;
  for (std::size_t j = 0; j < candidates.size(); ++j) {
    const Eigen::Vector3d cb = candidates[j].inverse().translation();
    const Eigen::Vector3d axis_b = candidates[j].linear().row(2).transpose();
    const double axes = std::acos(std::clamp(axis_a.dot(axis_b), -1.0, 1.0)) / kDeg;
    const double angle = std::acos(std::clamp((ca - target).normalized().dot((cb - target).normalized()), -1.0, 1.0)) / kDeg;
    // Rectification needs a baseline across the view, not along it (forward motion has its
    // epipole in the image, where no rectified pair exists).
    const double along = std::abs((cb - ca).normalized().dot(axis_a));
    if (angle < o.min_angle_deg || angle > o.max_angle_deg || axes > o.max_axis_angle_deg || along > o.max_along) continue;
    const double cost = std::abs(angle - 8.0) + 0.2 * axes + 40.0 * along;
    if (cost < best_cost) {
      best_cost = cost;
      best = static_cast<int>(j);
    }
  }
  return best;
}

DenseResult DensifyKeyframes(const std::vector<PosedView>& views, const std::vector<Eigen::Vector3d>& sparse,
                             const DenseOptions& o, const base::Progress& progress) {
  base::CheckOptions(o, "densification");
  std::vector<DepthMap> maps;
  std::vector<double> medians;
  for (std::size_t i = 0; i < views.size(); ++i) {
    progress.Sub(0.0, 0.8).Report(static_cast<double>(i) / views.size(), "depth maps");
    progress.ThrowIfCancelled();
    const PosedView& a = views[i];
    // The view's depth range from the sparse points in front of it, in its image.
    std::vector<double> z;
    for (const auto& p : sparse) {
      const Eigen::Vector3d q = a.camera_from_world * p;
      if (q.z() <= 0) continue;
      const Eigen::Vector3d h = a.K * q;
      const double x = h.x() / h.z(), y = h.y() / h.z();
      if (x >= 0 && y >= 0 && x < a.image.cols && y < a.image.rows) z.push_back(q.z());
    }
    if (z.size() < 10) continue;
    std::sort(z.begin(), z.end());
    const double z_lo = 0.7 * z[z.size() / 50], z_hi = 1.4 * z[z.size() - 1 - z.size() / 50];
    const double z_med = z[z.size() / 2];
    std::vector<Eigen::Isometry3d> others;
    std::vector<int> index;
    for (std::size_t j = 0; j < views.size(); ++j) {
      if (j == i) continue;
      others.push_back(views[j].camera_from_world);
      index.push_back(static_cast<int>(j));
    }
    const int pick = ChoosePartner(a.camera_from_world, z_med, others, o);
    const int best = pick < 0 ? -1 : index[pick];
    if (best < 0) continue;
    const PosedView& b = views[best];
    const Eigen::Isometry3d b_from_a = b.camera_from_world * a.camera_from_world.inverse();
    DepthMap m = DepthFromPair(a.image, a.K, b.image, b.K, b_from_a, z_lo, z_hi, o);
    if (m.points.empty()) continue;
    m.frame = a.frame;
    m.partner = b.frame;
    m.camera_from_world = a.camera_from_world;
    const Eigen::Isometry3d world_from_a = a.camera_from_world.inverse();
    for (auto& p : m.points) p = world_from_a * p;
    for (auto& n : m.normals) n = world_from_a.linear() * n;
    maps.push_back(std::move(m));
    medians.push_back(z_med / a.K(0, 0));
  }
  if (maps.empty()) {
    DenseResult r;
    r.message = "no keyframe pair is well conditioned for stereo matching (baselines too small or too large)";
    return r;
  }
  std::sort(medians.begin(), medians.end());
  const double voxel = o.voxel_px * medians[medians.size() / 2] / o.image_scale;
  return FuseDepthMaps(std::move(maps), voxel, o, progress.Sub(0.8, 1.0));
}

}  // namespace resectar::recon
