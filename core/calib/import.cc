#include "core/calib/import.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/calib/calibrate.h"

namespace resectar::calib {
namespace {

using base::FormatError;

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool Contains(const std::string& s, const char* part) { return s.find(part) != std::string::npos; }

// The numbers of a text matrix file (blanks, commas, semicolons and brackets separate them).
std::vector<double> ReadNumbers(const fs::path& path) {
  std::string text = base::ReadFileBytes(path, 1u << 20);
  for (char& c : text)
    if (c == ',' || c == ';' || c == '[' || c == ']') c = ' ';
  std::istringstream in(text);
  std::vector<double> v;
  for (std::string token; in >> token;) {
    char* end = nullptr;
    const double x = std::strtod(token.c_str(), &end);
    if (*end != '\0' || !std::isfinite(x)) {
      throw FormatError(path.string(), "'" + token + "' is not a finite number", "value " + std::to_string(v.size() + 1));
    }
    v.push_back(x);
  }
  if (v.empty()) throw FormatError(path.string(), "no numbers in the file");
  return v;
}

// The first matrix of an OpenCV FileStorage file, whatever its node is called.
cv::Mat ReadFirstMatrix(const fs::path& path) {
  const std::string text = base::ReadFileBytes(path, 16u << 20);
  cv::FileStorage fs;
  try {
    fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY);
  } catch (const cv::Exception& e) {
    throw FormatError(path.string(), "not an OpenCV FileStorage file (" + std::string(e.err) + ")");
  }
  if (!fs.isOpened()) throw FormatError(path.string(), "not an OpenCV FileStorage file");
  for (const cv::FileNode& n : fs.root()) {
    if (!n.isMap()) continue;
    cv::Mat m;
    try {
      n >> m;
    } catch (const cv::Exception&) {
      continue;
    }
    if (!m.empty()) {
      m.convertTo(m, CV_64F);
      return m;
    }
  }
  throw FormatError(path.string(), "holds no matrix");
}

std::vector<double> ReadValues(const fs::path& path) {
  const std::string ext = base::LowerExtension(path);
  if (ext == "xml" || ext == "yml" || ext == "yaml") {
    const cv::Mat m = ReadFirstMatrix(path);
    std::vector<double> v(m.begin<double>(), m.end<double>());
    for (double x : v)
      if (!std::isfinite(x)) throw FormatError(path.string(), "has a non-finite value");
    return v;
  }
  return ReadNumbers(path);
}

Eigen::Matrix3d ReadK(const fs::path& path) {
  const std::vector<double> v = ReadValues(path);
  if (v.size() != 9) throw FormatError(path.string(), "expected a 3×3 camera matrix (9 numbers), found " + std::to_string(v.size()));
  Eigen::Matrix3d K;
  for (int i = 0; i < 9; ++i) K(i / 3, i % 3) = v[i];
  if (!(K(0, 0) > 0) || !(K(1, 1) > 0) || std::abs(K(2, 2) - 1.0) > 1e-9 || K(1, 0) != 0 || K(2, 0) != 0 || K(2, 1) != 0) {
    throw FormatError(path.string(), "is not a camera matrix [fx s cx; 0 fy cy; 0 0 1] with fx, fy > 0");
  }
  return K;
}

Eigen::VectorXd ReadDistortion(const fs::path& path) {
  const std::vector<double> v = ReadValues(path);
  const int n = static_cast<int>(v.size());
  if (n != 4 && n != 5 && n != 8 && n != 12 && n != 14) {
    throw FormatError(path.string(), std::to_string(n) + " distortion coefficients; OpenCV uses 4, 5, 8, 12 or 14");
  }
  return Eigen::Map<const Eigen::VectorXd>(v.data(), n);
}

io::StereoExtrinsics ToExtrinsics(const Eigen::Isometry3d& right_from_left) {
  io::StereoExtrinsics s;
  s.right_from_left_R = right_from_left.linear();
  s.right_from_left_t = right_from_left.translation();
  return s;
}

cv::Size SizeFromImages(const fs::path& dir) {
  std::vector<fs::path> images = ListImages(dir);
  std::stable_partition(images.begin(), images.end(), [](const fs::path& p) { return Contains(Lower(p.filename().string()), "left"); });
  for (const fs::path& p : images) {
    const cv::Mat img = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
    if (!img.empty()) return img.size();
  }
  return {};
}

// OpenCV FileStorage in one of the known field sets.
bool TryOpenCv(const fs::path& path, cv::Size image_size, ImportedCalibration* out) {
  const std::string text = base::ReadFileBytes(path, 16u << 20);
  cv::FileStorage fs;
  try {
    fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY);
  } catch (const cv::Exception&) {
    return false;
  }
  if (!fs.isOpened()) return false;
  if (!fs["camera_matrix"].empty() && !fs["image_width"].empty()) {
    out->calibration = io::ReadCalibration(path);
    out->layout = "opencv";
    return true;
  }
  auto mat = [&](const char* key) {
    cv::Mat m;
    if (!fs[key].empty()) fs[key] >> m;
    if (!m.empty()) m.convertTo(m, CV_64F);
    return m;
  };
  const cv::Mat M1 = mat("M1"), D1 = mat("D1"), K = mat("camera_matrix");
  if (M1.empty() && K.empty()) return false;
  cv::Size size = image_size;
  if (!fs["image_width"].empty()) size = cv::Size(static_cast<int>(fs["image_width"]), static_cast<int>(fs["image_height"]));
  if (!fs["imageSize"].empty()) {
    std::vector<int> s;
    fs["imageSize"] >> s;
    if (s.size() == 2) size = cv::Size(s[0], s[1]);
  }
  if (size.width <= 0) throw base::InputError(path.string() + ": no image size in the file; give --image-size WxH");
  auto camera = [&](const cv::Mat& Km, const cv::Mat& Dm, const char* name) {
    io::CameraIntrinsics c;
    c.width = size.width;
    c.height = size.height;
    if (Km.rows != 3 || Km.cols != 3) throw FormatError(path.string(), "must be 3×3", std::string("field '") + name + "'");
    for (int r = 0; r < 3; ++r)
      for (int col = 0; col < 3; ++col) c.K(r, col) = Km.at<double>(r, col);
    c.distortion = Dm.empty() ? Eigen::VectorXd::Zero(5) : Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(Dm.ptr<double>(), Dm.total()));
    return c;
  };
  if (!K.empty()) {
    out->calibration.left = camera(K, mat("distortion_coefficients"), "camera_matrix");
    out->layout = "opencv";
    return true;
  }
  out->calibration.left = camera(M1, D1, "M1");
  out->layout = "opencv-stereo-sample";
  const cv::Mat M2 = mat("M2"), D2 = mat("D2"), R = mat("R"), T = mat("T");
  if (!M2.empty()) out->calibration.right = camera(M2, D2, "M2");
  if (!R.empty() && !T.empty() && R.total() == 9 && T.total() == 3) {
    Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) X.linear()(r, col) = R.at<double>(r, col);
      X.translation()[r] = T.at<double>(r);
    }
    out->calibration.stereo = ToExtrinsics(X);
    out->notes.push_back("R, T as OpenCV's stereoCalibrate writes them: right camera from left (x_r = R·x_l + T)");
  }
  return true;
}

}  // namespace

Eigen::Isometry3d ReadTransformFile(const fs::path& path, const TransformChecks& checks) {
  const bool allow_rotation_then_translation = checks.allow_rotation_then_translation;
  const std::vector<double> v = ReadValues(path);
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  if (v.size() == 16) {
    for (int i = 0; i < 16; ++i) M(i / 4, i % 4) = v[i];
    if ((M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > checks.last_row_tolerance) {
      throw FormatError(path.string(), "the 4×4 matrix's last row is not 0 0 0 1");
    }
  } else if (v.size() == 12 && allow_rotation_then_translation) {
    for (int i = 0; i < 9; ++i) M(i / 3, i % 3) = v[i];
    for (int i = 0; i < 3; ++i) M(i, 3) = v[9 + i];
  } else {
    throw FormatError(path.string(), std::string(allow_rotation_then_translation
                                                     ? "expected a 4×4 matrix or a 3×3 rotation then a translation (16 or 12 numbers)"
                                                     : "expected a 4×4 matrix (16 numbers)") +
                                         ", found " + std::to_string(v.size()));
  }
  const Eigen::Matrix3d R = M.block<3, 3>(0, 0);
  const double error = (R * R.transpose() - Eigen::Matrix3d::Identity()).norm();
  if (error > checks.orthonormal_tolerance || R.determinant() < 0) {
    throw FormatError(path.string(), "the rotation is not orthonormal (|RRᵀ − I| = " + std::to_string(error) + ")");
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  // The nearest rotation: text exports carry a few digits.
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  T.linear() = svd.matrixU() * svd.matrixV().transpose();
  T.translation() = M.block<3, 1>(0, 3);
  return T;
}

ImportedCalibration ImportCalibration(const std::vector<fs::path>& inputs, cv::Size image_size) {
  if (inputs.empty()) throw base::InputError("--import: give a calibration file or folder");
  std::vector<fs::path> files;
  fs::path folder;
  for (const fs::path& in : inputs) {
    std::error_code ec;
    if (fs::is_directory(in, ec)) {
      folder = in;
      for (const auto& e : fs::directory_iterator(in, ec))
        if (e.is_regular_file()) files.push_back(e.path());
    } else if (fs::is_regular_file(in, ec)) {
      files.push_back(in);
      if (folder.empty()) folder = in.parent_path().empty() ? fs::path(".") : in.parent_path();
    } else {
      throw base::IoError(in.string(), "no such file or folder");
    }
  }
  std::sort(files.begin(), files.end());
  ImportedCalibration out;
  // A single OpenCV file in a known field set.
  if (files.size() == 1) {
    const std::string ext = base::LowerExtension(files[0]);
    if ((ext == "yml" || ext == "yaml" || ext == "xml") && TryOpenCv(files[0], image_size, &out)) {
      out.files.push_back(files[0].string());
      return out;
    }
  }
  // The SciKit-Surgery names.
  fs::path left_k, left_d, right_k, right_d, l2r, r2l, r2l_rot, r2l_trans;
  for (const fs::path& f : files) {
    const std::string name = Lower(f.filename().string());
    const std::string ext = base::LowerExtension(f);
    if (ext != "txt" && ext != "xml" && ext != "yml" && ext != "4x4") continue;
    const bool left = Contains(name, "left"), right = Contains(name, "right");
    if (Contains(name, "intrinsic") && left && !right) left_k = f;
    if (Contains(name, "intrinsic") && right && !left) right_k = f;
    if (Contains(name, "distortion") && left && !right) left_d = f;
    if (Contains(name, "distortion") && right && !left) right_d = f;
    if (Contains(name, "l2r")) l2r = f;
    if (Contains(name, "r2l")) {
      if (Contains(name, "rotation")) {
        r2l_rot = f;
      } else if (Contains(name, "translation")) {
        r2l_trans = f;
      } else {
        r2l = f;
      }
    }
  }
  if (left_k.empty()) {
    // One OpenCV file among others, in a known field set.
    for (const fs::path& f : files) {
      const std::string ext = base::LowerExtension(f);
      if ((ext == "yml" || ext == "yaml" || ext == "xml")) {
        ImportedCalibration attempt;
        if (TryOpenCv(f, image_size, &attempt)) {
          attempt.files.push_back(f.string());
          return attempt;
        }
      }
    }
    std::string where;
    for (const fs::path& in : inputs) where += (where.empty() ? "" : ", ") + in.string();
    throw base::InputError(where + ": no calibration found (an OpenCV .yml/.xml with camera_matrix or M1, or SciKit-Surgery "
                                   "files such as calib.left.intrinsic.txt)");
  }
  out.layout = "scikit-surgery";
  if (image_size.width <= 0) {
    image_size = SizeFromImages(folder);
    if (image_size.width <= 0) {
      throw base::InputError(left_k.string() + ": the SciKit-Surgery layout stores no image size and no image is beside it; give --image-size WxH");
    }
    out.notes.push_back("image size " + std::to_string(image_size.width) + "x" + std::to_string(image_size.height) +
                        " taken from an image in " + folder.string());
  }
  auto camera = [&](const fs::path& k, const fs::path& d) {
    io::CameraIntrinsics c;
    c.width = image_size.width;
    c.height = image_size.height;
    c.K = ReadK(k);
    out.files.push_back(k.string());
    if (!d.empty()) {
      c.distortion = ReadDistortion(d);
      out.files.push_back(d.string());
    } else {
      c.distortion = Eigen::VectorXd::Zero(5);
      out.notes.push_back(k.filename().string() + ": no distortion file beside it; distortion taken as zero");
    }
    return c;
  };
  out.calibration.left = camera(left_k, left_d);
  if (!right_k.empty()) out.calibration.right = camera(right_k, right_d);
  if (!l2r.empty()) {
    out.calibration.stereo = ToExtrinsics(ReadTransformFile(l2r));
    out.files.push_back(l2r.string());
    out.notes.push_back(l2r.filename().string() + ": read as left → right (right camera from left)");
  } else if (!r2l.empty()) {
    out.calibration.stereo = ToExtrinsics(ReadTransformFile(r2l).inverse());
    out.files.push_back(r2l.string());
    out.notes.push_back(r2l.filename().string() + ": read as right → left and inverted");
  } else if (!r2l_rot.empty() && !r2l_trans.empty()) {
    const std::vector<double> R = ReadValues(r2l_rot), t = ReadValues(r2l_trans);
    if (R.size() != 9) throw FormatError(r2l_rot.string(), "expected a 3×3 rotation (9 numbers), found " + std::to_string(R.size()));
    if (t.size() != 3) throw FormatError(r2l_trans.string(), "expected a translation (3 numbers), found " + std::to_string(t.size()));
    Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
    for (int i = 0; i < 9; ++i) X.linear()(i / 3, i % 3) = R[i];
    for (int i = 0; i < 3; ++i) X.translation()[i] = t[i];
    const Eigen::Matrix3d Rm = X.linear();
    if ((Rm * Rm.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-4 || Rm.determinant() < 0) {
      throw FormatError(r2l_rot.string(), "the rotation is not orthonormal");
    }
    out.calibration.stereo = ToExtrinsics(X.inverse());
    out.files.push_back(r2l_rot.string());
    out.files.push_back(r2l_trans.string());
    out.notes.push_back(r2l_rot.filename().string() + " + " + r2l_trans.filename().string() + ": read as right → left and inverted");
  }
  if (out.calibration.right.has_value() != out.calibration.stereo.has_value()) {
    throw base::InputError(folder.string() + (out.calibration.right ? ": a right-eye calibration but no l2r/r2l transform"
                                                                    : ": a stereo transform but no right-eye intrinsics"));
  }
  const double aspect = out.calibration.left.fy() / out.calibration.left.fx();
  if (aspect > 0.45 && aspect < 0.55) {
    out.interlaced = true;
    out.notes.push_back("interlaced camera: fy/fx = " + std::to_string(aspect) +
                        " — each eye's image is one half-height field; K is kept for those field images (" +
                        std::to_string(image_size.width) + "x" + std::to_string(image_size.height) + ")");
  }
  return out;
}

DirectionCheck CheckStereoDirection(const Pattern& pattern, const std::vector<StereoPair>& pairs, io::Calibration* c,
                                    int max_pairs) {
  DirectionCheck check;
  if (!c->is_stereo()) {
    check.message = "not a stereo calibration: nothing to check";
    return check;
  }
  const cv::Mat K1 = CameraMatrix(c->left), D1 = DistortionRow(c->left);
  const cv::Mat K2 = CameraMatrix(*c->right), D2 = DistortionRow(*c->right);
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = c->stereo->right_from_left_R;
  X.translation() = c->stereo->right_from_left_t;
  const Eigen::Isometry3d candidates[2] = {X, X.inverse()};
  double sum2[2] = {0.0, 0.0};
  for (const StereoPair& pair : pairs) {
    if (check.pairs >= max_pairs) break;
    const cv::Mat l = cv::imread(pair.left.string(), cv::IMREAD_COLOR), r = cv::imread(pair.right.string(), cv::IMREAD_COLOR);
    if (l.empty() || r.empty()) continue;
    const Detection dl = Detect(pattern, l);
    if (!dl.found) continue;
    const Detection dr = Detect(pattern, r, BoardXDirection(pattern, dl));
    if (!dr.found) continue;
    std::vector<cv::Point3f> obj;
    std::vector<cv::Point2f> pl, pr;
    CommonPoints(pattern, dl, dr, &obj, &pl, &pr);
    if (obj.size() < 6) continue;
    cv::Mat rvec, tvec;
    if (!cv::solvePnP(obj, pl, K1, D1, rvec, tvec)) continue;
    const Eigen::Isometry3d left_from_board = io::PoseFromRodrigues(rvec, tvec);
    for (int k = 0; k < 2; ++k) {
      const Eigen::Isometry3d right_from_board = candidates[k] * left_from_board;
      std::vector<cv::Point3f> in_right;
      for (const auto& p : obj) {
        const Eigen::Vector3d q = right_from_board * Eigen::Vector3d(p.x, p.y, p.z);
        in_right.push_back(cv::Point3f(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z())));
      }
      std::vector<cv::Point2f> projected;
      cv::projectPoints(in_right, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K2, D2, projected);
      for (std::size_t i = 0; i < projected.size(); ++i) {
        const cv::Point2f d = projected[i] - pr[i];
        sum2[k] += d.x * d.x + d.y * d.y;
      }
    }
    check.points += static_cast<int>(obj.size());
    ++check.pairs;
  }
  if (check.pairs == 0) {
    check.message = "direction not checked: the pattern " + pattern.ToString() + " was found in both eyes of no pair";
    return check;
  }
  check.done = true;
  check.rms_as_read_px = std::sqrt(sum2[0] / check.points);
  check.rms_inverted_px = std::sqrt(sum2[1] / check.points);
  char text[256];
  if (check.rms_inverted_px < 0.5 * check.rms_as_read_px) {
    check.inverted = true;
    c->stereo->right_from_left_R = candidates[1].linear();
    c->stereo->right_from_left_t = candidates[1].translation();
    std::snprintf(text, sizeof text,
                  "the stereo transform as read pointed the wrong way: right-eye reprojection %.2f px as read, %.2f px inverted "
                  "(%d pairs, %d corners); the inverse is kept",
                  check.rms_as_read_px, check.rms_inverted_px, check.pairs, check.points);
  } else {
    std::snprintf(text, sizeof text, "direction confirmed: right-eye reprojection %.2f px as read, %.2f px inverted (%d pairs, %d corners)",
                  check.rms_as_read_px, check.rms_inverted_px, check.pairs, check.points);
  }
  check.message = text;
  return check;
}

}  // namespace resectar::calib
