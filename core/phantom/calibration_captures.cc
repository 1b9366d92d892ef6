#include "core/phantom/calibration_captures.h"

#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/base/file_util.h"
#include "core/calib/render.h"
#include "core/io/image_io.h"

namespace resectar::phantom {
namespace {

Eigen::Isometry3d Iso(const Eigen::Vector3d& rotation, const Eigen::Vector3d& t) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (rotation.norm() > 0) T.linear() = Eigen::AngleAxisd(rotation.norm(), rotation.normalized()).toRotationMatrix();
  T.translation() = t;
  return T;
}

std::string Text4x4(const Eigen::Isometry3d& T) {
  std::ostringstream s;
  s.precision(10);
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) s << T.matrix()(r, c) << (c < 3 ? " " : "\n");
  }
  return s.str();
}

nlohmann::json Json4x4(const Eigen::Isometry3d& T) {
  nlohmann::json m = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) m.push_back({T.matrix()(r, 0), T.matrix()(r, 1), T.matrix()(r, 2), T.matrix()(r, 3)});
  return m;
}

}  // namespace

std::vector<std::string> WriteCalibrationCaptures(const std::filesystem::path& dir, const io::Calibration& calibration,
                                                  const CaptureOptions& o) {
  std::vector<std::string> written;
  std::mt19937 rng(o.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  // The scope's marker sits on its shaft ~16 cm behind the camera, turned about the axis.
  const Eigen::Isometry3d X = Iso({0.05, -0.08, 0.6}, {12.0, -38.0, -160.0});      // hand_from_camera
  const Eigen::Isometry3d Y = Iso({2.8, 0.3, -0.2}, {-250.0, 140.0, -1350.0});     // tracker_from_board
  const calib::Pattern patterns[2] = {calib::Pattern::Parse("chessboard:9x6:10"), calib::Pattern::Parse("dots:25x18:5")};
  const char* names[2] = {"chessboard", "dots"};
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  if (calibration.is_stereo()) {
    right_from_left.linear() = calibration.stereo->right_from_left_R;
    right_from_left.translation() = calibration.stereo->right_from_left_t;
  }
  const double f = calibration.left.fx();
  // Board poses in the left camera: the board's centre on a ray through a spread of image
  // points, at a distance where the board fills about half the image width, tilted up to 30°.
  std::vector<Eigen::Isometry3d> camera_from_board;
  for (int i = 0; i < o.views; ++i) {
    const double tilt = 0.52 * std::sqrt(std::abs(uni(rng)));
    const double az = M_PI * uni(rng);
    const Eigen::Vector3d axis(std::cos(az), std::sin(az), 0.0);
    const double spin = 0.35 * uni(rng);
    Eigen::Isometry3d C = Iso(tilt * axis, Eigen::Vector3d::Zero());
    C.linear() = C.linear() * Eigen::AngleAxisd(spin, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    const double depth = 150.0 * f / (0.55 * calibration.left.width) * (1.0 + 0.12 * uni(rng));  // ~195 mm at 70°
    const double ux = 0.18 * calibration.left.width * uni(rng), uy = 0.15 * calibration.left.height * uni(rng);
    C.translation() = Eigen::Vector3d(ux / f * depth, uy / f * depth, depth);
    camera_from_board.push_back(C);
  }
  const std::filesystem::path tracking = dir / "tracking", truth_dir = dir / "truth";
  std::filesystem::create_directories(tracking);
  std::filesystem::create_directories(truth_dir);
  for (int k = 0; k < 2; ++k) {
    const calib::Pattern& p = patterns[k];
    // The centre of the pattern's points is where camera_from_board puts the origin.
    cv::Point3f lo(1e9f, 1e9f, 0), hi(-1e9f, -1e9f, 0);
    for (int id = 0; id < p.num_points(); ++id) {
      const cv::Point3f q = p.ObjectPoint(id);
      lo.x = std::min(lo.x, q.x), lo.y = std::min(lo.y, q.y), hi.x = std::max(hi.x, q.x), hi.y = std::max(hi.y, q.y);
    }
    const Eigen::Isometry3d centre = Iso(Eigen::Vector3d::Zero(), -0.5 * Eigen::Vector3d(lo.x + hi.x, lo.y + hi.y, 0.0));
    calib::RenderSettings rs;
    rs.noise_sigma = o.image_noise;
    const cv::Mat printed = calib::DrawPattern(p, rs.px_per_mm);
    std::filesystem::create_directories(dir / names[k] / "left");
    if (calibration.is_stereo()) std::filesystem::create_directories(dir / names[k] / "right");
    for (int i = 0; i < o.views; ++i) {
      const Eigen::Isometry3d C = camera_from_board[i] * centre;
      auto render = [&](const io::CameraIntrinsics& cam, const Eigen::Isometry3d& T, std::uint32_t seed) {
        cv::Matx33d R;
        cv::Vec3d t;
        for (int a = 0; a < 3; ++a) {
          for (int b = 0; b < 3; ++b) R(a, b) = T.linear()(a, b);
          t[a] = T.translation()[a];
        }
        calib::RenderSettings s = rs;
        s.seed = seed;
        return calib::RenderPatternView(p, cam, R, t, s, printed);
      };
      char name[64];
      std::snprintf(name, sizeof name, "left-%02d.png", i);
      io::WriteImageAtomic(dir / names[k] / "left" / name, render(calibration.left, C, o.seed * 1000 + 10 * i + k));
      written.push_back(std::string(names[k]) + "/left/" + name);
      if (calibration.is_stereo()) {
        std::snprintf(name, sizeof name, "right-%02d.png", i);
        io::WriteImageAtomic(dir / names[k] / "right" / name, render(*calibration.right, right_from_left * C, o.seed * 1000 + 10 * i + k + 5));
        written.push_back(std::string(names[k]) + "/right/" + name);
      }
    }
  }
  // The tracker: H_i X C_i = Y for the true poses (the board frame of the chessboard captures;
  // the dot grid's views share the camera poses, so its board frame differs by `centre`).
  for (int i = 0; i < o.views; ++i) {
    const Eigen::Isometry3d C = camera_from_board[i];
    const Eigen::Isometry3d H = Y * C.inverse() * X.inverse();
    const Eigen::Vector3d dr(gauss(rng), gauss(rng), gauss(rng)), dt(gauss(rng), gauss(rng), gauss(rng));
    const Eigen::Isometry3d measured = H * Iso(dr * (o.noise_deg * M_PI / 180.0), dt * o.noise_mm);
    char name[64];
    std::snprintf(name, sizeof name, "tracking.%02d.txt", i);
    base::WriteFileAtomic(tracking / name, Text4x4(measured));
    base::WriteFileAtomic(truth_dir / name, Text4x4(H));
    written.push_back(std::string("tracking/") + name);
    written.push_back(std::string("truth/") + name);
  }
  nlohmann::json j;
  j["conventions"] = "b_from_a: 4×4 maps points in frame a to frame b, mm. tracking/*.txt: tracker_from_hand (the scope's marker), "
                     "as reported (true · per-axis error); truth/*.txt: the true ones. The board does not move.";
  j["patterns"] = {{"chessboard", patterns[0].ToString()}, {"dots", patterns[1].ToString()}};
  j["views"] = o.views;
  j["hand_from_camera_left"] = Json4x4(X);
  if (calibration.is_stereo()) j["hand_from_camera_right"] = Json4x4(X * right_from_left.inverse());
  j["tracker_noise"] = {{"mm_per_axis", o.noise_mm}, {"deg_per_axis", o.noise_deg}};
  j["note"] = "the calibration's truth is the case's calibration/camera.yml";
  base::WriteFileAtomic(dir / "truth.json", j.dump(2) + "\n");
  written.push_back("truth.json");
  return written;
}

}  // namespace resectar::phantom
