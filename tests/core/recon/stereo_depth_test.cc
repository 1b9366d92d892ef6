// The stereo depth module (issue 19 item 1) against rendered truth — a textured tissue sheet
// seen by a distorted stereo laparoscope (phantom/stereo_scene.h) — and on the shared real
// pairs: the UCL laparoscope's board frame against its triangulated corners, the interlaced
// UCL pair, and the Hamlyn heart.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <vector>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/calib/import.h"
#include "core/calib/image_set.h"
#include "core/calib/pattern.h"
#include "core/phantom/stereo_scene.h"
#include "core/recon/stereo_depth.h"
#include "tests/test_util.h"
#include "tests/ucl_frame.h"

namespace resectar::recon {
namespace {

namespace fs = std::filesystem;

struct Errors {
  double median = 0, p95 = 0, valid = 0;
};

Errors Summarise(std::vector<double> e, long long asked) {
  Errors r;
  r.valid = asked ? static_cast<double>(e.size()) / asked : 0.0;
  if (e.empty()) return r;
  std::sort(e.begin(), e.end());
  r.median = e[e.size() / 2];
  r.p95 = e[static_cast<std::size_t>(0.95 * (e.size() - 1))];
  return r;
}

std::ostream& operator<<(std::ostream& os, const Errors& e) {
  return os << "median " << e.median << " mm, p95 " << e.p95 << " mm, valid " << e.valid;
}

// |z − z_true| over the raw pixels in `mask` with a true depth; valid = the fraction with a depth.
Errors DepthErrors(const cv::Mat& depth, const cv::Mat& truth, const cv::Mat& mask) {
  std::vector<double> e;
  long long asked = 0;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      if (!mask.empty() && !mask.at<unsigned char>(y, x)) continue;
      const float t = truth.at<float>(y, x);
      if (!(t > 0)) continue;
      ++asked;
      if (depth.at<float>(y, x) > 0) e.push_back(std::abs(depth.at<float>(y, x) - t));
    }
  return Summarise(e, asked);
}

// Distances of the cloud's points to the plane n·x = c.
Errors PlaneErrors(const io::PointCloud& cloud, const Eigen::Vector3d& n, double c, long long asked) {
  std::vector<double> e;
  for (int i = 0; i < cloud.size(); ++i) e.push_back(std::abs(n.dot(cloud.points.row(i).transpose()) - c));
  return Summarise(e, asked);
}

// The central ellipse of the view: the region a surgeon would draw.
cv::Mat CentralMask(cv::Size size) {
  cv::Mat m = cv::Mat::zeros(size, CV_8U);
  cv::ellipse(m, cv::Point(size.width / 2, size.height / 2), cv::Size(size.width * 3 / 10, size.height * 3 / 10), 0, 0,
              360, cv::Scalar(255), cv::FILLED);
  return m;
}

struct Compared {
  Errors refined, census, sgbm;
};

Compared CompareOnScene(const phantom::StereoScene& scene, StereoDepthOptions o) {
  const StereoRectifier rig(scene.calibration, scene.left.size(), o.height);
  const cv::Mat mask = CentralMask(scene.left.size());
  Compared c;
  c.refined = DepthErrors(ComputeStereoDepth(scene.left, scene.right, rig, mask, o).depth, scene.depth, mask);
  o.refine = false;
  c.census = DepthErrors(ComputeStereoDepth(scene.left, scene.right, rig, mask, o).depth, scene.depth, mask);
  o.matcher = StereoMatcher::kSgbm;
  c.sgbm = DepthErrors(ComputeStereoDepth(scene.left, scene.right, rig, mask, o).depth, scene.depth, mask);
  return c;
}

// Issue 19's targets on the stereo phantom: median ≤ 0.5 mm, ≥ 98 % valid inside the mask after
// refinement, and the refined census ahead of plain SGBM in median, p95 and holes.
TEST(StereoDepth, RefinedCensusMeetsTheTargetsAndBeatsSgbmOnTheStereoPhantom) {
  const phantom::StereoScene scene = phantom::RenderStereoScene({});
  const Compared c = CompareOnScene(scene, {});
  std::cout << "[stereo phantom 640x360 at 288 px] census+refine " << c.refined << " | census " << c.census << " | sgbm "
            << c.sgbm << "\n";
  EXPECT_LE(c.refined.median, 0.5);
  EXPECT_GE(c.refined.valid, 0.98);
  EXPECT_LT(c.refined.median, c.sgbm.median);
  EXPECT_LT(c.refined.p95, c.sgbm.p95);
  EXPECT_GT(c.refined.valid, c.sgbm.valid);
  EXPECT_LE(c.refined.p95, c.census.p95);  // the refinement does not add gross errors
}

// An interlaced camera (one field per eye: fy = fx/2), principal points 30 px apart, and the
// 8-coefficient rational model: all honoured, the same accuracy.
TEST(StereoDepth, NonSquarePixelsOffsetPrincipalPointsAndRationalDistortion) {
  phantom::StereoSceneOptions so;
  so.width = 640;
  so.height = 180;
  so.pixel_aspect = 0.5;
  so.right_cx_offset_px = 30.0;
  so.distortion = Eigen::VectorXd::Zero(8);
  so.distortion << -0.2, 0.08, 0.0005, -0.0003, -0.01, 0.05, -0.02, 0.01;
  const phantom::StereoScene scene = phantom::RenderStereoScene(so);
  StereoDepthOptions o;
  o.height = 0;
  const Compared c = CompareOnScene(scene, o);
  std::cout << "[interlaced-like 640x180, cx offset 30 px, rational] census+refine " << c.refined << " | sgbm " << c.sgbm
            << "\n";
  EXPECT_LE(c.refined.median, 0.5);
  EXPECT_GE(c.refined.valid, 0.98);
}

TEST(StereoDepth, RefusesCalibrationsItCannotUse) {
  const phantom::StereoScene scene = phantom::RenderStereoScene({});
  io::Calibration mono = scene.calibration;
  mono.right.reset();
  mono.stereo.reset();
  EXPECT_THROW(StereoRectifier(mono, scene.left.size(), 0), base::InputError);
  io::Calibration swapped = scene.calibration;
  swapped.stereo->right_from_left_t.x() = 5.0;
  try {
    StereoRectifier r(swapped, scene.left.size(), 0);
    ADD_FAILURE() << "swapped eyes accepted";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("swapped"), std::string::npos) << e.what();
  }
  // Another aspect ratio than the calibration's is not the same camera.
  EXPECT_THROW(StereoRectifier(scene.calibration, cv::Size(640, 480), 0), base::InputError);
  // The same image at half the size is: the intrinsics scale.
  EXPECT_NO_THROW(StereoRectifier(scene.calibration, cv::Size(320, 180), 0));
  const StereoRectifier rig(scene.calibration, scene.left.size(), 0);
  cv::Mat small;
  cv::resize(scene.right, small, cv::Size(320, 180));
  EXPECT_THROW(ComputeStereoDepth(scene.left, small, rig, {}, {}), base::InputError);
}

TEST(StereoDepth, CensusBitsCompareWithTheWindowMean) {
  cv::Mat flat(20, 20, CV_8U, cv::Scalar(100));
  const cv::Mat c = CensusTransform(flat, 9, 7);
  EXPECT_EQ(CensusBits(c, 10, 10), 0u);  // nothing above the mean
  cv::Mat ramp(20, 20, CV_8U);
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 20; ++x) ramp.at<unsigned char>(y, x) = static_cast<unsigned char>(10 * x);
  const cv::Mat r = CensusTransform(ramp, 9, 7);
  // Right half of each 9-wide row above the mean: 4 bits per row, 7 rows.
  EXPECT_EQ(__builtin_popcountll(CensusBits(r, 10, 10)), 28);
  EXPECT_EQ(CensusBits(r, 10, 10), CensusBits(r, 10, 11));  // a ramp looks the same everywhere
}

TEST(StereoDepth, RefinementFillsHolesFromTheirSuperpixelsPlane) {
  // A slanted plane of disparity on a textured image, with a 12-px hole and 5 % outliers.
  cv::Mat image(120, 160, CV_8UC3);
  cv::randu(image, cv::Scalar::all(60), cv::Scalar::all(200));
  cv::GaussianBlur(image, image, cv::Size(5, 5), 1.5);
  cv::Mat disp(120, 160, CV_32F);
  for (int y = 0; y < 120; ++y)
    for (int x = 0; x < 160; ++x) disp.at<float>(y, x) = static_cast<float>(30 + 0.05 * x + 0.02 * y);
  const cv::Mat truth = disp.clone();
  cv::RNG rng(3);
  for (int i = 0; i < 960; ++i) disp.at<float>(rng.uniform(0, 120), rng.uniform(0, 160)) += 8.0f;
  disp(cv::Rect(70, 50, 12, 12)).setTo(std::numeric_limits<float>::quiet_NaN());
  const cv::Mat region(120, 160, CV_8U, cv::Scalar(255));
  RefineDisparity(image, region, 20, 50, {}, &disp);
  double worst = 0;
  for (int y = 0; y < 120; ++y)
    for (int x = 0; x < 160; ++x) {
      ASSERT_TRUE(std::isfinite(disp.at<float>(y, x))) << x << "," << y;
      // The smoothing's image border is a zero-gradient one: it bends a slanted plane there.
      if (x < 8 || y < 8 || x >= 152 || y >= 112) continue;
      worst = std::max(worst, static_cast<double>(std::abs(disp.at<float>(y, x) - truth.at<float>(y, x))));
    }
  EXPECT_LT(worst, 0.1);  // px: holes and outliers replaced by the plane, smoothing keeps it
}

// The least-squares plane n·x = c through `points`, and the median distance of the points to it.
struct Plane {
  Eigen::Vector3d n = Eigen::Vector3d::UnitZ();
  double c = 0.0, flatness = 0.0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
};
Plane FitPlane(const std::vector<Eigen::Vector3d>& points) {
  Plane p;
  for (const auto& q : points) p.mean += q / static_cast<double>(points.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const auto& q : points) C += (q - p.mean) * (q - p.mean).transpose();
  p.n = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(C).eigenvectors().col(0);
  p.c = p.n.dot(p.mean);
  std::vector<double> d;
  for (const auto& q : points) d.push_back(std::abs(p.n.dot(q) - p.c));
  std::sort(d.begin(), d.end());
  p.flatness = d[d.size() / 2];
  return p;
}

// The convex hull of `pixels` filled, as a mask of `size`.
template <typename Point>
cv::Mat HullMask(cv::Size size, const std::vector<Point>& pixels) {
  std::vector<cv::Point> pts, hull;
  for (const auto& p : pixels) pts.emplace_back(static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
  cv::convexHull(pts, hull);
  cv::Mat mask = cv::Mat::zeros(size, CV_8U);
  cv::fillConvexPoly(mask, hull, cv::Scalar(255));
  return mask;
}

// The refined census (`o` as given) and plain SGBM on one pair, against a plane.
struct AgainstPlane {
  Errors refined, sgbm;
  StereoDepthResult refined_result;
};
AgainstPlane CompareAgainstPlane(const cv::Mat& left, const cv::Mat& right, const io::Calibration& calibration,
                                 const cv::Mat& mask, StereoDepthOptions o, const Plane& plane) {
  const StereoRectifier rig(calibration, left.size(), o.height);
  AgainstPlane a;
  a.refined_result = ComputeStereoDepth(left, right, rig, mask, o);
  a.refined = PlaneErrors(a.refined_result.cloud, plane.n, plane.c, a.refined_result.mask_pixels);
  o.matcher = StereoMatcher::kSgbm;
  o.refine = false;
  const StereoDepthResult sgbm = ComputeStereoDepth(left, right, rig, mask, o);
  a.sgbm = PlaneErrors(sgbm.cloud, plane.n, plane.c, sgbm.mask_pixels);
  return a;
}

// Frame 1095 of the UCL laparoscope (undistorted pair, 140 detected corners per eye): the dense
// depth inside the board against the plane through its triangulated corners (0.13 mm median
// flatness). This rig's rectified rows disagree by −0.5…+0.8 px across the board, and its edges
// run 38° from the rows, so every matcher carries ~0.3 px of disparity error (0.4 mm) here.
TEST(SharedData, UclBoardFrameRefinedCensusAheadOfSgbm) {
  RESECTAR_REQUIRE_SHARED(dir, "ucl-stereo-lap-calib");
  const test::UclFrame1095 ucl = test::LoadUclFrame1095(dir);
  const io::Calibration& calibration = ucl.calibration;
  const cv::Mat& left = ucl.left;
  const cv::Mat& right = ucl.right;
  ASSERT_FALSE(left.empty());
  ASSERT_FALSE(right.empty());
  auto as_cv = [](const std::vector<Eigen::Vector2d>& v) {
    std::vector<cv::Point2d> out;
    for (const auto& p : v) out.emplace_back(p.x(), p.y());
    return out;
  };
  const auto l = as_cv(ucl.left_corners);
  const auto r = as_cv(ucl.right_corners);
  ASSERT_EQ(l.size(), 140u);
  ASSERT_EQ(r.size(), 140u);
  // The reference: the corners triangulated with the same calibration, and their plane.
  cv::Mat Pl = cv::Mat::zeros(3, 4, CV_64F), Pr(3, 4, CV_64F), X;
  Eigen::Matrix<double, 3, 4> Rt;
  Rt << calibration.stereo->right_from_left_R, calibration.stereo->right_from_left_t;
  const Eigen::Matrix<double, 3, 4> PR = calibration.right->K * Rt;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) {
      if (j < 3) Pl.at<double>(i, j) = calibration.left.K(i, j);
      Pr.at<double>(i, j) = PR(i, j);
    }
  cv::triangulatePoints(Pl, Pr, l, r, X);
  std::vector<Eigen::Vector3d> corners;
  for (int i = 0; i < X.cols; ++i) {
    corners.emplace_back(X.at<double>(0, i) / X.at<double>(3, i), X.at<double>(1, i) / X.at<double>(3, i),
                         X.at<double>(2, i) / X.at<double>(3, i));
  }
  const Plane plane = FitPlane(corners);
  ASSERT_LT(plane.flatness, 0.3) << "the triangulated corners are not a plane";
  const cv::Mat mask = HullMask(left.size(), l);  // the region: the hull of the left corners
  for (int height : {288, 540}) {
    StereoDepthOptions o;
    o.height = height;
    o.z_min_mm = 80;
    o.z_max_mm = 250;
    const AgainstPlane a = CompareAgainstPlane(left, right, calibration, mask, o, plane);
    const Errors &er = a.refined, &es = a.sgbm;
    std::cout << "[ucl board frame 1095 at " << height << " px, corner plane flat to " << plane.flatness
              << " mm] census+refine " << er << " (rows corrected by " << a.refined_result.row_offset[0] << " px on "
              << a.refined_result.row_matches << " corners) | sgbm " << es << "\n";
    EXPECT_LE(er.median, 1.0);  // calibration-limited (see above); the phantom holds the 0.5 mm target
    EXPECT_GE(er.valid, 0.98);
    EXPECT_LT(er.median, es.median);
    EXPECT_LT(er.p95, es.p95);
    EXPECT_GT(er.valid, es.valid);
  }
}

// The interlaced UCL pair (1920×540 fields, fy ≈ fx/2, principal points 226 px apart): its
// board (13×10 inner corners) triangulated from the detected corners is the reference for the
// dense depth. The set's calib.r2l files, read as their name says (right → left), put the right
// camera on the left: the direction check against the board settles it (the import keeps the
// better direction).
TEST(SharedData, UclInterlacedPairDepthOnTheBoard) {
  RESECTAR_REQUIRE_SHARED(dir, "ucl-interlaced-stereo-calib");
  io::Calibration calibration = calib::ImportCalibration({dir}, {1920, 540}).calibration;
  const calib::Pattern pattern = calib::Pattern::Parse("chessboard:13x10:3");
  const calib::DirectionCheck check =
      calib::CheckStereoDirection(pattern, {calib::StereoPair{dir / "leftImage.png", dir / "rightImage.png", 1}}, &calibration, 1);
  std::cout << "[ucl interlaced] direction check: " << check.message << "\n";
  ASSERT_TRUE(check.done) << check.message;
  const cv::Mat left = cv::imread((dir / "leftImage.png").string(), cv::IMREAD_COLOR);
  const cv::Mat right = cv::imread((dir / "rightImage.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(left.empty());
  const calib::Detection dl = calib::Detect(pattern, left), dr = calib::Detect(pattern, right);
  ASSERT_TRUE(dl.found && dr.found);
  const StereoRectifier rig(calibration, left.size(), 0);  // the corners at full resolution
  const auto a = rig.RectifyPoints(dl.pixels, false), b = rig.RectifyPoints(dr.pixels, true);
  std::vector<Eigen::Vector3d> corners;
  for (std::size_t i = 0; i < a.size(); ++i) corners.push_back(rig.Point(a[i].x, a[i].y, a[i].x - b[i].x));
  const Plane plane = FitPlane(corners);
  StereoDepthOptions o;
  o.z_min_mm = 50;  // at the default 288 px: at the full 540 the census windows fall inside single squares
  o.z_max_mm = 200;
  const AgainstPlane against = CompareAgainstPlane(left, right, calibration, HullMask(left.size(), dl.pixels), o, plane);
  const Errors &er = against.refined, &es = against.sgbm;
  std::cout << "[ucl interlaced board, mean depth " << plane.mean.z() << " mm] census+refine " << er << " | sgbm " << es << "\n";
  EXPECT_LE(er.median, 1.0);
  EXPECT_GE(er.valid, 0.98);
  EXPECT_LT(er.median, es.median);
  EXPECT_LT(er.p95, es.p95);
}

// The Hamlyn heart phantom frame (360×288, its own mask): the valid fraction inside the mask.
TEST(SharedData, HamlynHeartFrameFilledInsideItsMask) {
  RESECTAR_REQUIRE_SHARED(dir, "hamlyn-heart-stereo");
  const io::Calibration calibration = calib::ImportCalibration({dir}, {360, 288}).calibration;
  const cv::Mat left = cv::imread((dir / "f7_dynamic_deint_L_0100.png").string(), cv::IMREAD_COLOR);
  const cv::Mat right = cv::imread((dir / "f7_dynamic_deint_R_0100.png").string(), cv::IMREAD_COLOR);
  const cv::Mat mask = cv::imread((dir / "f7_dynamic_deint_mask_0100.png").string(), cv::IMREAD_GRAYSCALE) > 0;
  ASSERT_FALSE(left.empty());
  const StereoRectifier rig(calibration, left.size(), 0);
  StereoDepthOptions o;
  const StereoDepthResult refined = ComputeStereoDepth(left, right, rig, mask, o);
  o.matcher = StereoMatcher::kSgbm;
  o.refine = false;
  const StereoDepthResult sgbm = ComputeStereoDepth(left, right, rig, mask, o);
  std::vector<double> z;
  for (int i = 0; i < refined.cloud.size(); ++i) z.push_back(refined.cloud.points(i, 2));
  std::sort(z.begin(), z.end());
  std::cout << "[hamlyn heart frame 100, " << refined.mask_pixels << " mask px] census+refine valid "
            << refined.valid_fraction() << " (before refinement " << refined.valid_fraction_before_refinement
            << "), median depth " << z[z.size() / 2] << " mm | sgbm valid " << sgbm.valid_fraction() << "\n";
  EXPECT_GE(refined.valid_fraction(), 0.95);
  EXPECT_GT(refined.valid_fraction(), sgbm.valid_fraction());
  EXPECT_GT(z[z.size() / 2], 30.0);  // a heart phantom some 4–9 cm from the scope
  EXPECT_LT(z[z.size() / 2], 120.0);
}

}  // namespace
}  // namespace resectar::recon
