#include "core/reg/init.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/calib3d.hpp>

#include "core/base/error.h"
#include "core/base/options.h"
#include "core/geometry/rasterizer.h"
#include "core/io/calibration.h"

namespace resectar::reg {

bool InitOptions::Check() const {
  RESECTAR_CHECK_OPTION(max_reprojection_px > 0);
  RESECTAR_CHECK_OPTION(min_scale_points >= 1);
  return true;
}

InitResult SolveInitialPose(const io::InitAnnotations& pairs, const Eigen::Matrix3d& K, const InitOptions& options) {
  base::CheckOptions(options, "initialisation");
  if (pairs.pairs.size() < 4) {
    throw base::InputError("initialisation needs at least 4 model ↔ image correspondences, got " +
                           std::to_string(pairs.pairs.size()));
  }
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  for (const auto& p : pairs.pairs) {
    object.emplace_back(p.model_mm.x(), p.model_mm.y(), p.model_mm.z());
    image.emplace_back(p.pixel.x(), p.pixel.y());
  }
  const cv::Mat Kc = (cv::Mat_<double>(3, 3) << K(0, 0), K(0, 1), K(0, 2), K(1, 0), K(1, 1), K(1, 2), 0, 0, 1);
  cv::Mat rvec, tvec;
  InitResult r;
  bool solved = false;
  try {
    solved = cv::solvePnP(object, image, Kc, cv::noArray(), rvec, tvec, false, cv::SOLVEPNP_SQPNP);
    if (solved) cv::solvePnPRefineLM(object, image, Kc, cv::noArray(), rvec, tvec);
  } catch (const cv::Exception& e) {
    r.message = std::string("PnP failed: ") + e.what();
    return r;
  }
  if (!solved) {
    r.message = "PnP found no pose for these correspondences (degenerate: points on a line or repeated?)";
    return r;
  }
  r.camera_from_model = io::PoseFromRodrigues(rvec, tvec);
  std::vector<cv::Point2d> projected;
  cv::projectPoints(object, rvec, tvec, Kc, cv::noArray(), projected);
  double sum = 0.0;
  for (std::size_t i = 0; i < image.size(); ++i) {
    const double e = std::hypot(projected[i].x - image[i].x, projected[i].y - image[i].y);
    sum += e * e;
    r.reprojection_max_px = std::max(r.reprojection_max_px, e);
  }
  r.reprojection_rms_px = std::sqrt(sum / image.size());
  // Every model point must be in front of the camera.
  for (const auto& p : pairs.pairs) {
    if ((r.camera_from_model * p.model_mm).z() <= 0) {
      r.message = "PnP put model points behind the camera: the correspondences are inconsistent";
      return r;
    }
  }
  if (r.reprojection_rms_px > options.max_reprojection_px) {
    r.message = "the correspondences do not fit one pose (RMS reprojection error " +
                std::to_string(r.reprojection_rms_px) + " px): check that model and image points match";
    return r;
  }
  r.ok = true;
  r.message = "PnP RMS reprojection error " + std::to_string(r.reprojection_rms_px) + " px";
  return r;
}

Eigen::Isometry3d ScaledWorldFromModel(const Eigen::Isometry3d& camera1_from_model,
                                       const Eigen::Isometry3d& camera1_from_world, double scale) {
  // Rotation R_1ᵀ R_a, translation R_1ᵀ (t_a − s t_1).
  const Eigen::Matrix3d R1 = camera1_from_world.linear();
  Eigen::Isometry3d M = Eigen::Isometry3d::Identity();
  M.linear() = R1.transpose() * camera1_from_model.linear();
  M.translation() = R1.transpose() * (camera1_from_model.translation() - scale * camera1_from_world.translation());
  return M;
}

InitResult Initialise(const io::InitAnnotations& pairs, const geometry::TriMesh& organ, const io::PointCloud& cloud,
                      const Eigen::Isometry3d& camera1_from_world, const Eigen::Matrix3d& K, int width, int height,
                      const InitOptions& options) {
  InitResult r = SolveInitialPose(pairs, K, options);
  if (!r.ok) return r;
  r.ok = false;
  // The model rendered under M_a: its depth inside the silhouette.
  const geometry::PinholeCamera cam = geometry::PinholeCamera::FromK(K, width, height);
  geometry::RenderBuffers b;
  geometry::RasterOptions ro;
  ro.cull_back_faces = true;
  geometry::Rasterize(organ, r.camera_from_model, cam, &b, ro);
  // s = median over cloud points inside the silhouette of rendered depth / cloud depth. Of the
  // cloud points falling on one pixel only the nearest counts (the others are hidden behind
  // the organ's front surface, or are background).
  std::vector<float> nearest(static_cast<std::size_t>(width) * height, std::numeric_limits<float>::infinity());
  // Points of the organ's far side (reconstructed from other keyframes) also fall inside the
  // silhouette, behind its front surface; with normals they are recognised by facing away.
  const bool normals = cloud.has_normals();
  for (Eigen::Index i = 0; i < cloud.points.rows(); ++i) {
    const Eigen::Vector3d q = camera1_from_world * Eigen::Vector3d(cloud.points.row(i).transpose());
    if (q.z() <= 0) continue;
    if (normals && (camera1_from_world.linear() * Eigen::Vector3d(cloud.normals.row(i).transpose())).dot(-q) <= 0) continue;
    const int x = static_cast<int>(std::lround(K(0, 0) * q.x() / q.z() + K(0, 2)));
    const int y = static_cast<int>(std::lround(K(1, 1) * q.y() / q.z() + K(1, 2)));
    if (x < 0 || y < 0 || x >= width || y >= height || !b.covered(x, y)) continue;
    float& n = nearest[b.index(x, y)];
    n = std::min(n, static_cast<float>(q.z()));
  }
  std::vector<double> ratios;
  for (std::size_t k = 0; k < nearest.size(); ++k) {
    if (std::isfinite(nearest[k]) && b.face[k] >= 0) ratios.push_back(b.depth[k] / nearest[k]);
  }
  r.scale_points = static_cast<int>(ratios.size());
  if (r.scale_points < options.min_scale_points) {
    r.message = "only " + std::to_string(r.scale_points) +
                " cloud points fall inside the model's silhouette in the initialisation keyframe: the cloud and the "
                "initial pose do not overlap";
    return r;
  }
  std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
  r.scale = ratios[ratios.size() / 2];
  r.scaledworld_from_model = ScaledWorldFromModel(r.camera_from_model, camera1_from_world, r.scale);
  r.ok = true;
  r.message += ", scale " + std::to_string(r.scale) + " mm per SfM unit from " + std::to_string(r.scale_points) + " points";
  return r;
}

}  // namespace resectar::reg
