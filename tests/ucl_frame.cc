#include "tests/ucl_frame.h"

#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "core/calib/import.h"

namespace resectar::test {

UclFrame1095 LoadUclFrame1095(const std::filesystem::path& dir) {
  const std::filesystem::path e = dir / "frame1095_extras";
  UclFrame1095 f;
  f.calibration = calib::ImportCalibration({e}, {1920, 1080}).calibration;
  f.left = cv::imread((e / "left-1095-undistorted.png").string(), cv::IMREAD_COLOR);
  f.right = cv::imread((e / "right-1095-undistorted.png").string(), cv::IMREAD_COLOR);
  auto read_points = [](const std::filesystem::path& p) {
    std::vector<Eigen::Vector2d> v;
    std::ifstream in(p);
    for (double x, y; in >> x >> y;) v.emplace_back(x, y);
    return v;
  };
  f.left_corners = read_points(e / "left-1095-undistorted.png.points.txt");
  f.right_corners = read_points(e / "right-1095-undistorted.png.points.txt");
  return f;
}

}  // namespace resectar::test
