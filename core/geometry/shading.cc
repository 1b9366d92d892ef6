#include "core/geometry/shading.h"

#include "core/base/thread_pool.h"

#include <algorithm>
#include <cmath>
#include <thread>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

namespace resectar::geometry {

cv::Mat ShadeImage(const TriMesh& mesh, const Eigen::Isometry3d& camera_from_model,
                   const PinholeCamera& cam, const RenderBuffers& b, const AlbedoFn& albedo,
                   const ShadingOptions& o, const cv::Mat& background) {
  cv::Mat image;
  if (!background.empty() && background.cols == cam.width && background.rows == cam.height &&
      background.type() == CV_8UC3) {
    image = background.clone();
  } else {
    image = cv::Mat(cam.height, cam.width, CV_8UC3, cv::Scalar(0, 0, 0));
  }
  const Eigen::MatrixX3d normals = VertexNormals(mesh);  // model frame
  const Eigen::Matrix3d R = camera_from_model.linear();
  const double half_diag2 = 0.25 * (static_cast<double>(cam.width) * cam.width + static_cast<double>(cam.height) * cam.height);
  // Below this n·l the specular term is < 1e-6 of its peak: skip its pow().
  const double spec_floor = std::pow(1e-6, 1.0 / o.shininess);
  auto shade_rows = [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      auto* row = image.ptr<cv::Vec3b>(y);
      for (int x = 0; x < cam.width; ++x) {
        const std::size_t k = b.index(x, y);
        const int f = b.face[k];
        if (f < 0) continue;
        const double w1 = b.bary[2 * k], w2 = b.bary[2 * k + 1], w0 = 1.0 - w1 - w2;
        const int i0 = mesh.F(f, 0), i1 = mesh.F(f, 1), i2 = mesh.F(f, 2);
        const Eigen::Vector3d p = w0 * mesh.V.row(i0).transpose() + w1 * mesh.V.row(i1).transpose() +
                                  w2 * mesh.V.row(i2).transpose();
        Eigen::Vector3d n = R * (w0 * normals.row(i0).transpose() + w1 * normals.row(i1).transpose() +
                                 w2 * normals.row(i2).transpose()).normalized();
        const Eigen::Vector3d pc = camera_from_model * p;
        const double dist = pc.norm();
        const Eigen::Vector3d l = -pc / dist;  // towards the light at the camera
        double ndl = n.dot(l);
        if (ndl < 0) ndl = -ndl;  // the inside of an open or back-facing patch: lit from its side
        const double ratio = o.reference_distance_mm / dist;
        const double falloff = std::min(2.0, ratio * ratio);
        // Viewer and light coincide: the half vector is l.
        const double spec = ndl > spec_floor ? o.specular * std::pow(ndl, o.shininess) * falloff : 0.0;
        const double r2 = ((x - cam.cx) * (x - cam.cx) + (y - cam.cy) * (y - cam.cy)) / half_diag2;
        const double vignette = 1.0 - o.vignetting * std::min(1.0, r2);
        const Eigen::Vector3f a = albedo(f, Eigen::Vector3d(w0, w1, w2), p);
        const double diffuse = o.ambient + (1.0 - o.ambient) * ndl * falloff;
        for (int c = 0; c < 3; ++c) {
          row[x][2 - c] = cv::saturate_cast<unsigned char>(255.0 * (a[c] * diffuse + spec) * vignette);  // RGB -> BGR
        }
      }
    }
  };
  // Rows in parallel (the albedo function must be thread-safe: it only reads).
  constexpr int kBlocks = 16;
  base::SharedThreadPool().ParallelFor(0, kBlocks, [&](std::ptrdiff_t t) {
    shade_rows(static_cast<int>(cam.height * t / kBlocks), static_cast<int>(cam.height * (t + 1) / kBlocks));
  });
  return image;
}

LensDistortion::LensDistortion(const Eigen::Matrix3d& K, const Eigen::VectorXd& dist, int width,
                               int height) {
  identity_ = dist.size() == 0 || dist.cwiseAbs().maxCoeff() == 0.0;
  if (identity_) return;
  cv::Mat Kcv, dcv;
  cv::eigen2cv(K, Kcv);
  cv::eigen2cv(Eigen::MatrixXd(dist.transpose()), dcv);
  // For every pixel of the distorted image, where it comes from in the pinhole image.
  std::vector<cv::Point2f> pixels;
  pixels.reserve(static_cast<std::size_t>(width) * height);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) pixels.emplace_back(static_cast<float>(x), static_cast<float>(y));
  std::vector<cv::Point2f> ideal;
  cv::undistortPoints(pixels, ideal, Kcv, dcv, cv::noArray(), Kcv);
  map_ = cv::Mat(height, width, CV_32FC2, ideal.data()).clone();
}

cv::Mat LensDistortion::Apply(const cv::Mat& pinhole) const {
  if (identity_) return pinhole.clone();
  cv::Mat out;
  cv::remap(pinhole, out, map_, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

cv::Mat LensDistortion::ApplyNearest(const cv::Mat& pinhole) const {
  if (identity_) return pinhole.clone();
  cv::Mat out;
  cv::remap(pinhole, out, map_, cv::noArray(), cv::INTER_NEAREST, cv::BORDER_CONSTANT);
  return out;
}

cv::Mat ApplyLensDistortion(const cv::Mat& pinhole, const Eigen::Matrix3d& K, const Eigen::VectorXd& dist) {
  return LensDistortion(K, dist, pinhole.cols, pinhole.rows).Apply(pinhole);
}

}  // namespace resectar::geometry
