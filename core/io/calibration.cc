#include "core/io/calibration.h"

#include <Eigen/Dense>
#include <cmath>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::io {

cv::Mat CameraMatrix(const CameraIntrinsics& c) {
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int col = 0; col < 3; ++col) K.at<double>(r, col) = c.K(r, col);
  return K;
}

cv::Mat DistortionRow(const CameraIntrinsics& c) {
  cv::Mat D(1, static_cast<int>(c.distortion.size()), CV_64F);
  for (int i = 0; i < D.cols; ++i) D.at<double>(0, i) = c.distortion[i];
  return D;
}

Eigen::Isometry3d PoseFromRodrigues(const cv::Mat& rvec, const cv::Mat& tvec) {
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int a = 0; a < 3; ++a) {
    for (int c = 0; c < 3; ++c) T.linear()(a, c) = R.at<double>(a, c);
    T.translation()[a] = tvec.at<double>(a);
  }
  return T;
}

geometry::PinholeCamera ToPinhole(const CameraIntrinsics& c) {
  return geometry::PinholeCamera::FromK(c.K, c.width, c.height);
}

double CameraIntrinsics::HorizontalFov() const { return 2.0 * std::atan2(0.5 * width, fx()); }
double CameraIntrinsics::VerticalFov() const { return 2.0 * std::atan2(0.5 * height, fy()); }

namespace {

using base::FormatError;

cv::Mat ReadMatrix(const cv::FileStorage& fs, const std::string& key, const std::string& source,
                   bool required) {
  const cv::FileNode node = fs[key];
  if (node.empty()) {
    if (required) throw FormatError(source, "missing", "field '" + key + "'");
    return {};
  }
  cv::Mat m;
  try {
    node >> m;
  } catch (const cv::Exception&) {
    throw FormatError(source, "is not a matrix", "field '" + key + "'");
  }
  if (m.empty()) throw FormatError(source, "is not a matrix", "field '" + key + "'");
  m.convertTo(m, CV_64F);
  for (int r = 0; r < m.rows; ++r) {
    for (int c = 0; c < m.cols; ++c) {
      if (!std::isfinite(m.at<double>(r, c))) {
        throw FormatError(source, "has a non-finite value", "field '" + key + "'");
      }
    }
  }
  return m;
}

CameraIntrinsics ReadCamera(const cv::FileStorage& fs, const std::string& suffix, int width,
                            int height, const std::string& source) {
  CameraIntrinsics cam;
  cam.width = width;
  cam.height = height;
  const cv::Mat K = ReadMatrix(fs, "camera_matrix" + suffix, source, true);
  if (K.rows != 3 || K.cols != 3) {
    throw FormatError(source, "must be 3×3", "field 'camera_matrix" + suffix + "'");
  }
  cv::cv2eigen(K, cam.K);
  if (!(cam.fx() > 0) || !(cam.fy() > 0) || K.at<double>(2, 2) != 1.0 || K.at<double>(1, 0) != 0 ||
      K.at<double>(2, 0) != 0 || K.at<double>(2, 1) != 0) {
    throw FormatError(source, "is not a camera matrix [fx s cx; 0 fy cy; 0 0 1] with fx, fy > 0",
                      "field 'camera_matrix" + suffix + "'");
  }
  const cv::Mat d = ReadMatrix(fs, "distortion_coefficients" + suffix, source, false);
  if (!d.empty()) {
    const int n = static_cast<int>(d.total());
    if (n != 4 && n != 5 && n != 8 && n != 12 && n != 14) {
      throw FormatError(source, "has " + std::to_string(n) + " values; OpenCV uses 4, 5, 8, 12 or 14",
                        "field 'distortion_coefficients" + suffix + "'");
    }
    cam.distortion.resize(n);
    for (int i = 0; i < n; ++i) cam.distortion[i] = d.at<double>(i);
  } else {
    cam.distortion = Eigen::VectorXd::Zero(5);
  }
  return cam;
}

int ReadInt(const cv::FileStorage& fs, const std::string& key, const std::string& source) {
  const cv::FileNode n = fs[key];
  if (n.empty()) throw FormatError(source, "missing", "field '" + key + "'");
  if (!n.isInt()) throw FormatError(source, "must be an integer", "field '" + key + "'");
  const int v = static_cast<int>(n);
  if (v <= 0 || v > 100000) throw FormatError(source, "must be a positive size in pixels", "field '" + key + "'");
  return v;
}

}  // namespace

Calibration ReadCalibration(const std::filesystem::path& path) {
  const std::string ext = base::LowerExtension(path);
  if (ext != "yml" && ext != "yaml" && ext != "xml") {
    throw base::InputError(path.string() + ": calibrations are OpenCV .yml, .yaml or .xml files");
  }
  const std::string text = base::ReadFileBytes(path, 16u << 20);
  if (text.empty()) throw FormatError(path.string(), "file is empty");
  const std::string source = path.string();
  cv::FileStorage fs;
  try {
    fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY |
                      (ext == "xml" ? cv::FileStorage::FORMAT_XML : cv::FileStorage::FORMAT_YAML));
  } catch (const cv::Exception& e) {
    throw FormatError(source, "not a valid OpenCV FileStorage file (" + std::string(e.err) + ")");
  }
  if (!fs.isOpened()) throw FormatError(source, "not a valid OpenCV FileStorage file");
  Calibration c;
  try {
    if (fs["image_width"].empty() && fs["camera_matrix"].empty()) {
      // Another layout (OpenCV's stereo sample, SciKit-Surgery's XML matrices): say how to read it.
      throw FormatError(source, "missing: not a camera.yml of the project's layout; `resectar calibrate --import " + source +
                                    "` converts OpenCV and SciKit-Surgery calibrations",
                        "field 'image_width'");
    }
    const int w = ReadInt(fs, "image_width", source);
    const int h = ReadInt(fs, "image_height", source);
    c.left = ReadCamera(fs, "", w, h, source);
    if (!fs["camera_matrix_right"].empty()) {
      c.right = ReadCamera(fs, "_right", w, h, source);
      const cv::Mat R = ReadMatrix(fs, "R", source, true);
      const cv::Mat T = ReadMatrix(fs, "T", source, true);
      if (R.rows != 3 || R.cols != 3) throw FormatError(source, "must be 3×3", "field 'R'");
      if (T.total() != 3) throw FormatError(source, "must have 3 values", "field 'T'");
      StereoExtrinsics s;
      cv::cv2eigen(R, s.right_from_left_R);
      for (int i = 0; i < 3; ++i) s.right_from_left_t[i] = T.at<double>(i);
      const double orth = (s.right_from_left_R * s.right_from_left_R.transpose() -
                           Eigen::Matrix3d::Identity()).norm();
      if (orth > 1e-4 || s.right_from_left_R.determinant() < 0) {
        throw FormatError(source, "is not a rotation matrix", "field 'R'");
      }
      c.stereo = s;
    }
  } catch (const cv::Exception& e) {
    throw FormatError(source, "malformed calibration (" + std::string(e.err) + ")");
  }
  return c;
}

void WriteCalibration(const std::filesystem::path& path, const Calibration& c,
                      const std::vector<std::pair<std::string, std::string>>& notes) {
  const std::string ext = base::LowerExtension(path);
  if (ext != "yml" && ext != "yaml" && ext != "xml") {
    throw base::InputError(path.string() + ": calibrations are written as .yml or .xml");
  }
  cv::FileStorage fs(ext == "xml" ? ".xml" : ".yml",
                     cv::FileStorage::WRITE | cv::FileStorage::MEMORY);
  auto write_camera = [&](const CameraIntrinsics& cam, const std::string& suffix) {
    cv::Mat K, d;
    cv::eigen2cv(cam.K, K);
    cv::eigen2cv(Eigen::MatrixXd(cam.distortion.transpose()), d);
    fs << "camera_matrix" + suffix << K;
    fs << "distortion_coefficients" + suffix << d;
  };
  fs << "image_width" << c.left.width;
  fs << "image_height" << c.left.height;
  write_camera(c.left, "");
  if (c.is_stereo()) {
    write_camera(*c.right, "_right");
    cv::Mat R, T;
    cv::eigen2cv(c.stereo->right_from_left_R, R);
    cv::eigen2cv(c.stereo->right_from_left_t, T);
    fs << "R" << R << "T" << T;
  }
  for (const auto& [key, value] : notes) fs << key << value;
  base::WriteFileAtomic(path, fs.releaseAndGetString());
}

}  // namespace resectar::io
