// Calibration (issue 18): pattern parsing and detection against rendered truth, mono and stereo
// calibration against the true camera, import round trips and the stereo direction check, the
// calibrate stage's outputs and its refusals, and the shared real sets (skipped when absent).
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>

#include <set>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/calib/calibrate.h"
#include "core/calib/handeye.h"
#include "core/calib/image_set.h"
#include "core/calib/import.h"
#include "core/calib/pattern.h"
#include "core/calib/render.h"
#include "core/phantom/calibration_captures.h"
#include "core/phantom/phantom.h"
#include "core/pipeline/calibrate_stage.h"
#include "tests/test_util.h"

namespace resectar::calib {
namespace {

using test::TempDir;

io::CameraIntrinsics TrueCamera() {
  io::CameraIntrinsics c;
  c.width = 800;
  c.height = 600;
  c.K << 700.0, 0.0, 405.0, 0.0, 705.0, 295.0, 0.0, 0.0, 1.0;
  c.distortion.resize(5);
  c.distortion << -0.25, 0.08, 0.001, -0.0005, 0.0;
  return c;
}

cv::Matx33d Rotation(double ax, double ay, double az) {
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(ax, ay, az), R);
  return cv::Matx33d(R);
}

// The board's centre (board frame) of the part that carries points.
cv::Vec3d BoardCentre(const Pattern& p) {
  cv::Point3f lo(1e9f, 1e9f, 0), hi(-1e9f, -1e9f, 0);
  for (int id = 0; id < p.num_points(); ++id) {
    const cv::Point3f o = p.ObjectPoint(id);
    lo.x = std::min(lo.x, o.x);
    lo.y = std::min(lo.y, o.y);
    hi.x = std::max(hi.x, o.x);
    hi.y = std::max(hi.y, o.y);
  }
  return {0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), 0.0};
}

struct Pose {
  cv::Matx33d R;
  cv::Vec3d t;
};

// Views spread over tilts, in-plane turns and image positions; `distance` [mm] to the board.
std::vector<Pose> Poses(const Pattern& p, int n, double distance, double spread_mm) {
  std::vector<Pose> out;
  const cv::Vec3d bc = BoardCentre(p);
  for (int i = 0; i < n; ++i) {
    const double ax = 0.45 * std::sin(1.3 * i + 0.4), ay = 0.45 * std::cos(0.9 * i), az = 0.3 * std::sin(2.1 * i);
    const cv::Matx33d R = Rotation(ax, ay, az);
    const cv::Vec3d C(spread_mm * std::sin(1.7 * i), 0.7 * spread_mm * std::cos(1.1 * i), distance + 0.15 * distance * std::sin(i));
    out.push_back({R, C - R * bc});
  }
  return out;
}

std::vector<Detection> DetectAll(const Pattern& p, const io::CameraIntrinsics& cam, const std::vector<Pose>& poses,
                                 std::vector<std::vector<cv::Point2f>>* truth = nullptr) {
  const RenderSettings rs;
  const cv::Mat printed = DrawPattern(p, rs.px_per_mm);
  std::vector<Detection> out;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    RenderSettings s = rs;
    s.seed = static_cast<std::uint32_t>(i + 1);
    const cv::Mat img = RenderPatternView(p, cam, poses[i].R, poses[i].t, s, printed);
    out.push_back(Detect(p, img));
    if (truth) truth->push_back(ProjectPattern(p, cam, poses[i].R, poses[i].t));
  }
  return out;
}

// The largest distance of a detection's points from their true projections [px].
double MaxError(const Detection& d, const std::vector<cv::Point2f>& truth) {
  double e = 0.0;
  for (std::size_t i = 0; i < d.size(); ++i) e = std::max(e, static_cast<double>(cv::norm(d.pixels[i] - truth[d.ids[i]])));
  return e;
}

double RmsError(const Detection& d, const std::vector<cv::Point2f>& truth) {
  double s = 0.0;
  for (std::size_t i = 0; i < d.size(); ++i) s += std::pow(cv::norm(d.pixels[i] - truth[d.ids[i]]), 2);
  return d.size() ? std::sqrt(s / d.size()) : 0.0;
}

TEST(Pattern, ParsesTheThreeFormsAndNamesWhatIsWrong) {
  const Pattern c = Pattern::Parse("chessboard:14x10:3");
  EXPECT_EQ(c.kind, PatternKind::kChessboard);
  EXPECT_EQ(c.num_points(), 140);
  EXPECT_FLOAT_EQ(c.ObjectPoint(15).x, 3.0f);  // row 1, column 1
  EXPECT_FLOAT_EQ(c.ObjectPoint(15).y, 3.0f);
  const Pattern a = Pattern::Parse("charuco:7x5:14:10:DICT_5X5_100:legacy");
  EXPECT_EQ(a.kind, PatternKind::kCharuco);
  EXPECT_TRUE(a.legacy);
  EXPECT_EQ(a.num_points(), 24);
  EXPECT_FLOAT_EQ(a.ObjectPoint(0).x, 14.0f);  // the first inner corner
  EXPECT_EQ(Pattern::Parse(a.ToString()).ToString(), a.ToString());
  const Pattern d = Pattern::Parse("dots:25x18:5");
  EXPECT_EQ(d.num_points(), 450);
  for (const char* bad : {"chessboard:14:3", "chessboard:14x10:-3", "chessboard:1x10:3", "charuco:7x5:14:15:DICT_5X5_100",
                          "charuco:7x5:14:10:DICT_9X9_1", "charuco:30x30:14:10:DICT_4X4_50", "circles:4x11:20", ""}) {
    EXPECT_THROW(Pattern::Parse(bad), base::InputError) << bad;
  }
  try {
    Pattern::Parse("charuco:7x5:14:10:DICT_9X9_1");
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("DICT_9X9_1"), std::string::npos) << e.what();
  }
}

TEST(Pattern, ChessboardCornersMatchTheRenderedTruth) {
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const io::CameraIntrinsics cam = TrueCamera();
  std::vector<std::vector<cv::Point2f>> truth;
  const auto d = DetectAll(p, cam, Poses(p, 6, 230, 40), &truth);
  int found = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    if (!d[i].found) continue;
    ++found;
    // Sub-pixel corners on a blurred, noisy render (σ 2 grey levels): 0.12 px RMS, 0.5 px at worst.
    EXPECT_LT(RmsError(d[i], truth[i]), 0.12) << "view " << i << " " << d[i].message;
    EXPECT_LT(MaxError(d[i], truth[i]), 0.5) << "view " << i << " " << d[i].message;
    // The 180° relabelling puts the board's x axis to the right.
    EXPECT_GT(BoardXDirection(p, d[i])[0], 0.0f);
  }
  EXPECT_GE(found, 5);
}

TEST(Pattern, CharucoInBothLayouts) {
  const io::CameraIntrinsics cam = TrueCamera();
  for (const char* spec : {"charuco:7x5:14:10:DICT_5X5_100", "charuco:7x6:12:9:DICT_5X5_100:legacy"}) {
    const Pattern p = Pattern::Parse(spec);
    std::vector<std::vector<cv::Point2f>> truth;
    const auto d = DetectAll(p, cam, Poses(p, 4, 230, 30), &truth);
    for (std::size_t i = 0; i < d.size(); ++i) {
      ASSERT_TRUE(d[i].found) << spec << " view " << i << ": " << d[i].message;
      EXPECT_GE(static_cast<int>(d[i].size()), p.num_points() * 8 / 10) << spec;
      // The refinement window must stay inside the markers' white margin: smaller than a
      // chessboard's, so a little noisier.
      EXPECT_LT(RmsError(d[i], truth[i]), 0.35) << spec << " view " << i;
      EXPECT_LT(MaxError(d[i], truth[i]), 0.8) << spec << " view " << i;
    }
  }
  // A legacy board read as a current one: its markers sit in the other squares, so the corners
  // are not where that layout puts them (or nothing is found).
  const Pattern legacy = Pattern::Parse("charuco:7x6:12:9:DICT_5X5_100:legacy");
  Pattern current = legacy;
  current.legacy = false;
  const auto poses = Poses(legacy, 2, 230, 30);
  const cv::Mat img = RenderPatternView(legacy, cam, poses[0].R, poses[0].t, RenderSettings());
  const Detection wrong = Detect(current, img);
  if (wrong.found) {
    EXPECT_GT(MaxError(wrong, ProjectPattern(legacy, cam, poses[0].R, poses[0].t)), 3.0);
  }
}

TEST(Pattern, DotGridEveryVisibleDotIdentified) {
  const Pattern p = Pattern::Parse("dots:25x18:5");
  const io::CameraIntrinsics cam = TrueCamera();
  std::vector<std::vector<cv::Point2f>> truth;
  // Close enough that the grid overflows the image: the partly seen case findCirclesGrid fails.
  const auto poses = Poses(p, 5, 170, 25);
  const auto d = DetectAll(p, cam, poses, &truth);
  for (std::size_t i = 0; i < d.size(); ++i) {
    ASSERT_TRUE(d[i].found) << "view " << i << ": " << d[i].message;
    // No dot carries another's id: each within 1 px of its own projection.
    EXPECT_LT(MaxError(d[i], truth[i]), 1.0) << "view " << i;
    int visible = 0;
    const double margin = 12.0;  // a dot cut by the image border is not "visible"
    for (const auto& q : truth[i]) {
      visible += q.x > margin && q.y > margin && q.x < cam.width - margin && q.y < cam.height - margin;
    }
    EXPECT_GE(static_cast<double>(d[i].size()), 0.97 * visible) << "view " << i << ": " << d[i].size() << " of " << visible;
  }
  // The 180° twin: asking for the board's x axis to point left gives the rotated labelling.
  const cv::Mat img = RenderPatternView(p, cam, poses[0].R, poses[0].t, RenderSettings());
  const Detection flipped = Detect(p, img, cv::Vec2f(-1.0f, 0.0f));
  ASSERT_TRUE(flipped.found);
  EXPECT_LT(BoardXDirection(p, flipped)[0], 0.0f);
}

TEST(Calibrate, MonoRecoversTheTrueCamera) {
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const io::CameraIntrinsics cam = TrueCamera();
  const auto d = DetectAll(p, cam, Poses(p, 12, 230, 40));
  const EyeCalibration e = CalibrateEye(p, d, {cam.width, cam.height}, CalibrationSettings());
  // The phantom target: intrinsics within 0.3 %.
  EXPECT_NEAR(e.camera.fx(), cam.fx(), 0.003 * cam.fx());
  EXPECT_NEAR(e.camera.fy(), cam.fy(), 0.003 * cam.fy());
  EXPECT_NEAR(e.camera.cx(), cam.cx(), 2.0);
  EXPECT_NEAR(e.camera.cy(), cam.cy(), 2.0);
  EXPECT_NEAR(e.camera.distortion[0], cam.distortion[0], 0.02);
  EXPECT_LT(e.rms_px, 0.3);
  EXPECT_GE(e.views.size(), 8u);
  ASSERT_EQ(e.std_dev.size(), 9u);  // fx fy cx cy k1 k2 p1 p2 k3
  EXPECT_GT(e.std_dev[0], 0.0);
  EXPECT_LT(e.std_dev[0], 0.01 * cam.fx());
}

TEST(Calibrate, AViewThatDoesNotFitIsDropped) {
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const io::CameraIntrinsics cam = TrueCamera();
  auto d = DetectAll(p, cam, Poses(p, 10, 230, 40));
  int victim = -1;
  for (int i = 0; i < static_cast<int>(d.size()); ++i)
    if (d[i].found) victim = i;
  ASSERT_GE(victim, 0);
  // A view whose corners were detected on another board: shifted rows.
  for (std::size_t k = 0; k + p.cols < d[victim].size(); ++k) d[victim].pixels[k] += cv::Point2f(0.0f, 6.0f * (k % 3));
  const EyeCalibration e = CalibrateEye(p, d, {cam.width, cam.height}, CalibrationSettings());
  bool dropped = false;
  for (const auto& [i, rms] : e.dropped) dropped |= i == victim && rms > 1.0;
  EXPECT_TRUE(dropped);
  EXPECT_LT(e.rms_px, 0.3);
  EXPECT_NEAR(e.camera.fx(), cam.fx(), 0.003 * cam.fx());
}

TEST(Calibrate, TooFewViewsIsAnError) {
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const io::CameraIntrinsics cam = TrueCamera();
  const auto d = DetectAll(p, cam, Poses(p, 2, 230, 20));
  try {
    CalibrateEye(p, d, {cam.width, cam.height}, CalibrationSettings());
    FAIL() << "two views calibrated";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("usable view"), std::string::npos) << e.what();
  }
}

struct StereoRig {
  io::CameraIntrinsics left = TrueCamera(), right = TrueCamera();
  cv::Matx33d R = Rotation(0.004, -0.02, 0.003);
  cv::Vec3d T{-4.8, 0.12, 0.3};
  StereoRig() {
    right.K(0, 2) = 395.0;  // principal points that differ between the eyes
    right.K(0, 0) = 702.0;
    right.distortion[0] = -0.23;
  }
};

// Writes rendered stereo pairs to dir/left, dir/right; returns the poses.
std::vector<Pose> WriteStereoSet(const fs::path& dir, const Pattern& p, const StereoRig& rig, int n) {
  fs::create_directories(dir / "left");
  fs::create_directories(dir / "right");
  const auto poses = Poses(p, n, 230, 35);
  const RenderSettings rs;
  const cv::Mat printed = DrawPattern(p, rs.px_per_mm);
  for (int i = 0; i < n; ++i) {
    const cv::Mat l = RenderPatternView(p, rig.left, poses[i].R, poses[i].t, rs, printed);
    const cv::Mat r = RenderPatternView(p, rig.right, rig.R * poses[i].R, rig.R * poses[i].t + rig.T, rs, printed);
    cv::imwrite((dir / "left" / ("left-" + std::to_string(10 * i) + ".png")).string(), l);
    cv::imwrite((dir / "right" / ("right-" + std::to_string(10 * i) + ".png")).string(), r);
  }
  return poses;
}

TEST(Calibrate, StereoRecoversTheBaseline) {
  TempDir tmp;
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const StereoRig rig;
  WriteStereoSet(tmp.path(), p, rig, 10);
  std::vector<Detection> l, r;
  for (const auto& pair : ListStereoPairs(tmp.path())) {
    l.push_back(Detect(p, cv::imread(pair.left.string())));
    r.push_back(Detect(p, cv::imread(pair.right.string()), BoardXDirection(p, l.back())));
  }
  // Both eyes refined with R, T (the default) against each eye's own calibration kept fixed:
  // the fixed eyes' focal errors (0.1 %) turn into a depth offset of T (0.57 mm in t_z here).
  const StereoCalibration s = CalibrateStereo(p, l, r, {800, 600}, CalibrationSettings());
  EXPECT_FALSE(s.intrinsics_fixed);
  EXPECT_NEAR(s.extrinsics.baseline_mm(), cv::norm(rig.T), 0.05);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(s.extrinsics.right_from_left_t[i], rig.T[i], 0.1) << i;
  CalibrationSettings fixed;
  fixed.fix_intrinsics = true;
  const StereoCalibration f = CalibrateStereo(p, l, r, {800, 600}, fixed);
  EXPECT_TRUE(f.intrinsics_fixed);
  EXPECT_NEAR(f.extrinsics.baseline_mm(), cv::norm(rig.T), 0.15);
  EXPECT_NEAR(s.right.camera.cx(), 395.0, 2.0);
  EXPECT_LT(s.epipolar_rms_px, 0.3);
  EXPECT_LT(s.rms_px, 0.3);
  EXPECT_GT(s.baseline_jackknife_std_mm, 0.0);
}

TEST(ImageSet, NaturalOrderAndStereoPairing) {
  EXPECT_TRUE(NaturalLess("img2.png", "img10.png"));
  EXPECT_FALSE(NaturalLess("img10.png", "img2.png"));
  EXPECT_TRUE(NaturalLess("a-007.png", "a-8.png"));
  TempDir tmp;
  for (const char* f : {"v10.png", "v2.png", "v1.jpg", "notes.txt"}) test::WriteBytes(tmp / f, "x");
  std::vector<fs::path> skipped;
  const auto list = ListImages(tmp.path(), &skipped);
  ASSERT_EQ(list.size(), 3u);
  EXPECT_EQ(list[0].filename(), "v1.jpg");
  EXPECT_EQ(list[2].filename(), "v10.png");
  ASSERT_EQ(skipped.size(), 1u);
  // One folder, eyes by name (the Viking layout), paired by the last number.
  TempDir s;
  for (const char* f : {"calib.left.images.0.png", "calib.right.images.0.png", "calib.left.images.1.png", "calib.right.images.1.png"})
    test::WriteBytes(s / f, "x");
  const auto pairs = ListStereoPairs(s.path());
  ASSERT_EQ(pairs.size(), 2u);
  EXPECT_EQ(pairs[1].right.filename(), "calib.right.images.1.png");
  test::WriteBytes(s / "calib.left.images.2.png", "x");
  try {
    ListStereoPairs(s.path());
    FAIL() << "an unpaired left image was accepted";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("calib.left.images.2.png"), std::string::npos) << e.what();
  }
}

io::Calibration StereoCalibrationOf(const StereoRig& rig) {
  io::Calibration c;
  c.left = rig.left;
  c.right = rig.right;
  io::StereoExtrinsics e;
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) e.right_from_left_R(a, b) = rig.R(a, b);
    e.right_from_left_t[a] = rig.T[a];
  }
  c.stereo = e;
  return c;
}

std::string MatrixText(const Eigen::MatrixXd& m) {
  std::ostringstream s;
  s.precision(17);
  for (int r = 0; r < m.rows(); ++r) {
    for (int c = 0; c < m.cols(); ++c) s << m(r, c) << (c + 1 < m.cols() ? " " : "\n");
  }
  return s.str();
}

void ExpectSame(const io::Calibration& a, const io::Calibration& b) {
  EXPECT_LT((a.left.K - b.left.K).norm(), 1e-9);
  ASSERT_EQ(a.left.distortion.size(), b.left.distortion.size());
  EXPECT_LT((a.left.distortion - b.left.distortion).norm(), 1e-12);
  EXPECT_EQ(a.left.width, b.left.width);
  EXPECT_EQ(a.left.height, b.left.height);
  ASSERT_EQ(a.is_stereo(), b.is_stereo());
  if (!a.is_stereo()) return;
  EXPECT_LT((a.right->K - b.right->K).norm(), 1e-9);
  EXPECT_LT((a.stereo->right_from_left_R - b.stereo->right_from_left_R).norm(), 1e-9);
  EXPECT_LT((a.stereo->right_from_left_t - b.stereo->right_from_left_t).norm(), 1e-9);
}

TEST(Import, SciKitSurgeryLayoutsRoundTrip) {
  const StereoRig rig;
  const io::Calibration truth = StereoCalibrationOf(rig);
  Eigen::Matrix4d right_from_left = Eigen::Matrix4d::Identity();
  right_from_left.block<3, 3>(0, 0) = truth.stereo->right_from_left_R;
  right_from_left.block<3, 1>(0, 3) = truth.stereo->right_from_left_t;
  const Eigen::Matrix4d left_from_right = right_from_left.inverse();
  auto intrinsics = [&](const TempDir& d, const char* suffix) {
    test::WriteBytes(d / (std::string("calib.left.intrinsic") + suffix), MatrixText(truth.left.K));
    test::WriteBytes(d / "calib.left.distortion.txt", MatrixText(truth.left.distortion.transpose()));
    test::WriteBytes(d / (std::string("calib.right.intrinsic") + suffix), MatrixText(truth.right->K));
    test::WriteBytes(d / "calib.right.distortion.txt", MatrixText(truth.right->distortion.transpose()));
  };
  {  // r2l as 4×4 (the UCL chessboard set)
    TempDir d;
    intrinsics(d, ".txt");
    test::WriteBytes(d / "calib.r2l.txt", MatrixText(left_from_right));
    const ImportedCalibration imp = ImportCalibration({d.path()}, {800, 600});
    EXPECT_EQ(imp.layout, "scikit-surgery");
    ExpectSame(imp.calibration, truth);
  }
  {  // l2r as 3×3 R then t (the Viking set), intrinsics with an s
    TempDir d;
    intrinsics(d, "s.txt");
    test::WriteBytes(d / "calib.l2r.txt", MatrixText(truth.stereo->right_from_left_R) + MatrixText(truth.stereo->right_from_left_t.transpose()));
    ExpectSame(ImportCalibration({d.path()}, {800, 600}).calibration, truth);
  }
  {  // r2l rotation + translation as OpenCV XML (the interlaced set), a 4×4 l2r file ignored
    TempDir d;
    intrinsics(d, ".txt");
    auto xml = [&](const fs::path& path, const char* node, const Eigen::MatrixXd& m) {
      cv::Mat cm(static_cast<int>(m.rows()), static_cast<int>(m.cols()), CV_64F);
      for (int r = 0; r < m.rows(); ++r)
        for (int c = 0; c < m.cols(); ++c) cm.at<double>(r, c) = m(r, c);
      cv::FileStorage fs(path.string(), cv::FileStorage::WRITE);
      fs << node << cm;
    };
    xml(d / "calib.r2l.rotation.xml", "calib_r2l_rotation", left_from_right.block<3, 3>(0, 0));
    xml(d / "calib.r2l.translation.xml", "calib_r2l_translation", left_from_right.block<3, 1>(0, 3));
    ExpectSame(ImportCalibration({d.path()}, {800, 600}).calibration, truth);
  }
  {  // OpenCV's stereo sample (M1 D1 M2 D2 R T) and the project's own camera.yml
    TempDir d;
    cv::FileStorage fs((d / "stereo.yml").string(), cv::FileStorage::WRITE);
    auto mat = [](const Eigen::MatrixXd& m) {
      cv::Mat cm(static_cast<int>(m.rows()), static_cast<int>(m.cols()), CV_64F);
      for (int r = 0; r < m.rows(); ++r)
        for (int c = 0; c < m.cols(); ++c) cm.at<double>(r, c) = m(r, c);
      return cm;
    };
    fs << "M1" << mat(truth.left.K) << "D1" << mat(truth.left.distortion.transpose()) << "M2" << mat(truth.right->K) << "D2"
       << mat(truth.right->distortion.transpose()) << "R" << mat(truth.stereo->right_from_left_R) << "T"
       << mat(truth.stereo->right_from_left_t);
    fs.release();
    const ImportedCalibration imp = ImportCalibration({d / "stereo.yml"}, {800, 600});
    EXPECT_EQ(imp.layout, "opencv-stereo-sample");
    ExpectSame(imp.calibration, truth);
    io::WriteCalibration(d / "camera.yml", truth);
    ExpectSame(ImportCalibration({d / "camera.yml"}).calibration, truth);
  }
  {  // Bad input: no size anywhere, a non-rotation, a 3-number K
    TempDir d;
    intrinsics(d, ".txt");
    test::WriteBytes(d / "calib.r2l.txt", MatrixText(left_from_right));
    EXPECT_THROW(ImportCalibration({d.path()}), base::InputError);
    Eigen::Matrix4d bad = left_from_right;
    bad(0, 0) = 2.0;
    test::WriteBytes(d / "calib.r2l.txt", MatrixText(bad));
    EXPECT_THROW(ImportCalibration({d.path()}, {800, 600}), base::FormatError);
    test::WriteBytes(d / "calib.r2l.txt", MatrixText(left_from_right));
    test::WriteBytes(d / "calib.left.intrinsic.txt", "700 0 400");
    EXPECT_THROW(ImportCalibration({d.path()}, {800, 600}), base::FormatError);
  }
}

TEST(Import, TheDirectionCheckTurnsAWrongWayTransformRound) {
  TempDir tmp;
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const StereoRig rig;
  WriteStereoSet(tmp.path(), p, rig, 3);
  io::Calibration c = StereoCalibrationOf(rig);
  const auto pairs = ListStereoPairs(tmp.path());
  DirectionCheck right_way = CheckStereoDirection(p, pairs, &c);
  ASSERT_TRUE(right_way.done) << right_way.message;
  EXPECT_FALSE(right_way.inverted);
  EXPECT_LT(right_way.rms_as_read_px, 0.5);
  // The same transform read the wrong way round.
  io::Calibration wrong = c;
  Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
  X.linear() = c.stereo->right_from_left_R;
  X.translation() = c.stereo->right_from_left_t;
  wrong.stereo->right_from_left_R = X.inverse().linear();
  wrong.stereo->right_from_left_t = X.inverse().translation();
  const DirectionCheck check = CheckStereoDirection(p, pairs, &wrong);
  EXPECT_TRUE(check.inverted) << check.message;
  EXPECT_LT((wrong.stereo->right_from_left_t - c.stereo->right_from_left_t).norm(), 1e-9);
}

// The stage: outputs beside --out, the report, and nothing written on failure.
TEST(CalibrateStage, WritesTheCalibrationAndItsReportAndRefusesBadInput) {
  TempDir tmp;
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const io::CameraIntrinsics cam = TrueCamera();
  const auto poses = Poses(p, 10, 230, 40);
  fs::create_directories(tmp / "views");
  for (std::size_t i = 0; i < poses.size(); ++i) {
    cv::imwrite((tmp / "views" / ("view" + std::to_string(i) + ".png")).string(),
                RenderPatternView(p, cam, poses[i].R, poses[i].t, RenderSettings()));
  }
  test::WriteBytes(tmp / "views" / "notes.txt", "board printed 2026-12-01");
  pipeline::CalibrateOptions o;
  o.images = (tmp / "views").string();
  o.pattern = p.ToString();
  o.out = (tmp / "out" / "camera.yml").string();
  const auto r = pipeline::RunCalibrate(o);
  ASSERT_TRUE(r.ok()) << r.message;
  const io::Calibration c = io::ReadCalibration(tmp / "out" / "camera.yml");
  EXPECT_NEAR(c.left.fx(), cam.fx(), 0.003 * cam.fx());
  EXPECT_EQ(c.left.width, 800);
  for (const char* f : {"calibration_coverage.png", "calibration_errors.png", "calibration_views.csv", "reports/calibrate.json"}) {
    EXPECT_TRUE(fs::exists(tmp / "out" / f)) << f;
  }
  const auto report = nlohmann::json::parse(base::ReadFileBytes(tmp / "out" / "reports" / "calibrate.json"));
  EXPECT_EQ(report["metrics"]["mode"], "mono");
  EXPECT_EQ(report["metrics"]["skipped_files"][0], "notes.txt");
  EXPECT_GT(report["metrics"]["coverage_fraction"].get<double>(), 0.2);

  // An existing calibration is kept without --force.
  const std::string before = base::ReadFileBytes(tmp / "out" / "camera.yml");
  const auto again = pipeline::RunCalibrate(o);
  EXPECT_FALSE(again.ok());
  EXPECT_NE(again.message.find("--force"), std::string::npos) << again.message;
  EXPECT_EQ(base::ReadFileBytes(tmp / "out" / "camera.yml"), before);

  // No pattern in the views: a message naming the folder and the pattern, nothing written.
  fs::create_directories(tmp / "blank");
  for (int i = 0; i < 4; ++i) cv::imwrite((tmp / "blank" / ("b" + std::to_string(i) + ".png")).string(), cv::Mat(300, 400, CV_8UC3, cv::Scalar(128, 128, 128)));
  o.images = (tmp / "blank").string();
  o.out = (tmp / "blank-out" / "camera.yml").string();
  const auto none = pipeline::RunCalibrate(o);
  EXPECT_FALSE(none.ok());
  EXPECT_NE(none.message.find("was found in none"), std::string::npos) << none.message;
  EXPECT_FALSE(fs::exists(tmp / "blank-out" / "camera.yml"));

  // Stereo with an image missing from one eye.
  TempDir s;
  WriteStereoSet(s.path(), p, StereoRig(), 3);
  fs::remove(s / "right" / "right-10.png");
  o.images = s.path().string();
  o.stereo = true;
  o.out = (s / "camera.yml").string();
  const auto unpaired = pipeline::RunCalibrate(o);
  EXPECT_FALSE(unpaired.ok());
  EXPECT_NE(unpaired.message.find("without a partner"), std::string::npos) << unpaired.message;
  EXPECT_FALSE(fs::exists(s / "camera.yml"));
}

// --- The shared real sets --------------------------------------------------------------------

std::vector<cv::Point2f> ReadPoints(const fs::path& path) {
  std::ifstream in(path);
  std::vector<cv::Point2f> out;
  for (float x, y; in >> x >> y;) out.push_back({x, y});
  return out;
}

TEST(SharedData, UclLaparoscopeRecalibrated) {
  RESECTAR_REQUIRE_SHARED(dir, "ucl-stereo-lap-calib");
  const Pattern p = Pattern::Parse("chessboard:14x10:3");
  std::vector<Detection> l, r;
  std::vector<std::vector<cv::Point3f>> obj;
  std::vector<std::vector<cv::Point2f>> theirs;
  for (const auto& pair : ListStereoPairs(dir)) {
    l.push_back(Detect(p, cv::imread(pair.left.string())));
    r.push_back(Detect(p, cv::imread(pair.right.string()), BoardXDirection(p, l.back())));
    const auto pts = ReadPoints(pair.left.string() + ".points.txt");
    if (pts.size() == 140u) {
      theirs.push_back(pts);
      obj.emplace_back();
      for (int i = 0; i < 140; ++i) obj.back().push_back(p.ObjectPoint(i));
    }
  }
  ASSERT_EQ(l.size(), 9u);
  for (std::size_t i = 0; i < l.size(); ++i) EXPECT_TRUE(l[i].found && r[i].found) << "pair " << i;
  const EyeCalibration mono = CalibrateEye(p, l, {1920, 1080}, CalibrationSettings());
  // fx within 0.5 % of the reference's 2012.19 px.
  EXPECT_NEAR(mono.camera.fx(), 2012.19, 0.005 * 2012.19);
  // RMS no worse than calibrateCamera on the set's own corners (same model, k5).
  cv::Mat K, D;
  std::vector<cv::Mat> rv, tv;
  const double their_rms = cv::calibrateCamera(obj, theirs, {1920, 1080}, K, D, rv, tv);
  EXPECT_LE(mono.rms_px, their_rms + 1e-6) << "ours " << mono.rms_px << " px, theirs " << their_rms << " px";
  std::printf("UCL left eye: fx %.2f px (reference 2012.19), RMS %.3f px (calibrateCamera on the set's corners %.3f px)\n",
              mono.camera.fx(), mono.rms_px, their_rms);
  // The baseline within 0.1 mm of the reference's 4.818 mm with each eye's intrinsics fixed
  // (measured 4.752 mm); refining both eyes (the default) gives 4.662 mm, with a third of the
  // epipolar error.
  CalibrationSettings fixed;
  fixed.fix_intrinsics = true;
  const StereoCalibration s = CalibrateStereo(p, l, r, {1920, 1080}, fixed);
  EXPECT_NEAR(s.extrinsics.baseline_mm(), 4.818, 0.1);
  EXPECT_LT(s.epipolar_rms_px, 1.0);
  const StereoCalibration refined = CalibrateStereo(p, l, r, {1920, 1080}, CalibrationSettings());
  EXPECT_NEAR(refined.extrinsics.baseline_mm(), 4.818, 0.2);
  EXPECT_LT(refined.epipolar_rms_px, s.epipolar_rms_px);
  std::printf("UCL stereo: baseline %.3f mm fixed, %.3f mm refined (reference 4.818); epipolar %.3f / %.3f px\n",
              s.extrinsics.baseline_mm(), refined.extrinsics.baseline_mm(), s.epipolar_rms_px, refined.epipolar_rms_px);
}

TEST(SharedData, UclImportDirectionConfirmed) {
  RESECTAR_REQUIRE_SHARED(dir, "ucl-stereo-lap-calib");
  ImportedCalibration imp = ImportCalibration({dir / "calib"}, {1920, 1080});
  EXPECT_NEAR(imp.calibration.stereo->baseline_mm(), 4.818, 0.001);
  const auto pairs = ListStereoPairs(dir);
  const DirectionCheck check = CheckStereoDirection(Pattern::Parse("chessboard:14x10:3"), pairs, &imp.calibration, 3);
  ASSERT_TRUE(check.done) << check.message;
  EXPECT_FALSE(check.inverted);
  EXPECT_LT(check.rms_as_read_px, 3.0);
  EXPECT_GT(check.rms_inverted_px, 20.0);
  // The extras' l2r 4×4 is the inverse of r2l: the same right-from-left transform.
  const ImportedCalibration extras = ImportCalibration({dir / "frame1095_extras"}, {1920, 1080});
  EXPECT_LT((extras.calibration.stereo->right_from_left_t - imp.calibration.stereo->right_from_left_t).norm(), 0.05);
}

TEST(SharedData, VikingDotGridDetectedInEveryView) {
  RESECTAR_REQUIRE_SHARED(dir, "viking-stereo-handeye");
  const Pattern p = Pattern::Parse("dots:25x18:5");
  const auto pairs = ListStereoPairs(dir / "10_54_44");
  ASSERT_EQ(pairs.size(), 5u);
  for (const auto& pair : pairs) {
    const Detection l = Detect(p, cv::imread(pair.left.string()));
    ASSERT_TRUE(l.found) << pair.left << ": " << l.message;
    const Detection r = Detect(p, cv::imread(pair.right.string()), BoardXDirection(p, l));
    ASSERT_TRUE(r.found) << pair.right << ": " << r.message;
    // Most of the ~400 dots in view (the grid overflows the image).
    EXPECT_GE(l.size(), 300u) << pair.left;
    EXPECT_GE(r.size(), 300u) << pair.right;
    // Every dot in view: each grid dot the detections' homography puts ≥ 40 px inside the image
    // (clear of the dots the border cuts, whose centres would be biased) is identified. Before
    // the board's white was divided out, 1–6 dots per view were missed in the vignetted and
    // shadowed left part of the board.
    for (const auto& [file, det] : {std::pair{pair.left, l}, std::pair{pair.right, r}}) {
      std::vector<cv::Point2f> board;
      for (int id : det.ids) board.push_back({p.ObjectPoint(id).x, p.ObjectPoint(id).y});
      const cv::Mat H = cv::findHomography(board, det.pixels, cv::RANSAC, 5.0);
      const std::set<int> seen(det.ids.begin(), det.ids.end());
      const cv::Size size = cv::imread(file.string()).size();
      int inside = 0, missed = 0;
      for (int id = 0; id < p.num_points(); ++id) {
        std::vector<cv::Point2f> b{{p.ObjectPoint(id).x, p.ObjectPoint(id).y}}, q;
        cv::perspectiveTransform(b, q, H);
        if (q[0].x < 40 || q[0].y < 40 || q[0].x > size.width - 40 || q[0].y > size.height - 40) continue;
        ++inside;
        missed += !seen.count(id);
      }
      EXPECT_EQ(missed, 0) << file << ": " << missed << " of the " << inside << " dots inside the image not identified";
    }
  }
}

}  // namespace
}  // namespace resectar::calib

namespace resectar::calib {
namespace {

Eigen::Isometry3d Iso(const Eigen::Vector3d& rot, const Eigen::Vector3d& t) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (rot.norm() > 0) T.linear() = Eigen::AngleAxisd(rot.norm(), rot.normalized()).toRotationMatrix();
  T.translation() = t;
  return T;
}

Eigen::Isometry3d ToIso(const Pose& p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) T.linear()(a, b) = p.R(a, b);
    T.translation()[a] = p.t[a];
  }
  return T;
}

double RotDeg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180.0 / M_PI;
}

// A tracked scope looking at a static board: H_i = Y C_i⁻¹ X⁻¹.
struct HandEyeTruth {
  Eigen::Isometry3d X = Iso({0.2, -0.1, 0.5}, {20, -35, 150});   // hand_from_camera
  Eigen::Isometry3d Y = Iso({0.1, 2.9, 0.2}, {-300, 120, -1400});  // tracker_from_board
  std::vector<Eigen::Isometry3d> C, H;
  HandEyeTruth(const Pattern& p, int n, double noise_mm, double noise_deg, std::uint32_t seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> g(0.0, 1.0);
    for (const Pose& pose : Poses(p, n, 230, 35)) {
      C.push_back(ToIso(pose));
      Eigen::Isometry3d h = Y * C.back().inverse() * X.inverse();
      // The tracker's noise: per axis σ, as an optical tracker's marker error.
      const Eigen::Vector3d dr(g(rng), g(rng), g(rng)), dt(g(rng), g(rng), g(rng));
      h = h * Iso(dr * (noise_deg * M_PI / 180.0), dt * noise_mm);
      H.push_back(h);
    }
  }
};

TEST(HandEye, ExactPosesRecoverX) {
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const HandEyeTruth truth(p, 10, 0.0, 0.0, 1);
  for (int method : {cv::CALIB_HAND_EYE_TSAI, cv::CALIB_HAND_EYE_PARK, cv::CALIB_HAND_EYE_HORAUD, cv::CALIB_HAND_EYE_DANIILIDIS}) {
    const Eigen::Isometry3d X = HandEyeFromPoses(truth.H, truth.C, method);
    EXPECT_LT((X.matrix() - truth.X.matrix()).cwiseAbs().maxCoeff(), 1e-6) << "method " << method;
  }
}

TEST(HandEye, RenderedViewsWithTrackerNoiseWithinTheTargets) {
  // 0.25 mm / 0.1° tracker noise (the issue's phantom), 12 rendered views of a chessboard
  // through the true camera; the target: X within 0.5° and 1 mm.
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  const io::CameraIntrinsics cam = TrueCamera();
  const HandEyeTruth truth(p, 12, 0.25, 0.1, 7);
  io::Calibration c;
  c.left = cam;
  std::vector<HandEyeCapture> captures;
  const RenderSettings rs;
  const cv::Mat printed = DrawPattern(p, rs.px_per_mm);
  cv::Vec2f prefer(1, 0);
  for (std::size_t i = 0; i < truth.C.size(); ++i) {
    cv::Matx33d R;
    cv::Vec3d t;
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) R(a, b) = truth.C[i].linear()(a, b);
      t[a] = truth.C[i].translation()[a];
    }
    HandEyeCapture cap;
    cap.name = std::to_string(i);
    cap.tracker_from_hand = truth.H[i];
    cap.left = Detect(p, RenderPatternView(p, cam, R, t, rs, printed), prefer);
    captures.push_back(cap);
  }
  const HandEyeResult r = SolveHandEye(p, captures, c);
  ASSERT_GE(r.used.size(), 10u);
  const Eigen::Isometry3d& X = r.best().hand_from_camera;
  EXPECT_LT(RotDeg(X, truth.X), 0.5);
  EXPECT_LT((X.translation() - truth.X.translation()).norm(), 1.0);
  EXPECT_EQ(r.best().method, "refined");
  EXPECT_EQ(r.leave_one_out_px.size(), r.used.size());
  std::printf("hand-eye on rendered views, 0.25 mm / 0.1° tracker noise: %.3f° / %.3f mm (Tsai %.3f° / %.3f mm)\n", RotDeg(X, truth.X),
              (X.translation() - truth.X.translation()).norm(), RotDeg(r.solutions[0].hand_from_camera, truth.X),
              (r.solutions[0].hand_from_camera.translation() - truth.X.translation()).norm());
}

TEST(HandEye, TooLittleRotationIsRefused) {
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  HandEyeTruth truth(p, 4, 0.0, 0.0, 1);
  io::Calibration c;
  c.left = TrueCamera();
  std::vector<HandEyeCapture> captures;
  for (std::size_t i = 0; i < truth.C.size(); ++i) {
    HandEyeCapture cap;
    cap.tracker_from_hand = truth.H[0];  // the scope never moved
    captures.push_back(cap);
  }
  EXPECT_THROW(SolveHandEye(p, captures, c), base::InputError);  // no board poses either
}

}  // namespace
}  // namespace resectar::calib

namespace resectar::calib {
namespace {

// The Viking captures end to end: calibrate the stereo scope on its dot grid, then hand-eye.
// The upstream reference hand-eye cannot be matched (see the note in handeye.h); what is
// asserted is that the board's implied pose agrees across the captures and the eyes close.
TEST(SharedData, VikingHandEyeConsistent) {
  RESECTAR_REQUIRE_SHARED(dir, "viking-stereo-handeye");
  TempDir tmp;
  pipeline::CalibrateOptions co;
  co.images = (dir / "10_54_44").string();
  co.pattern = "dots:25x18:5";
  co.stereo = true;
  co.out = (tmp / "camera.yml").string();
  ASSERT_TRUE(pipeline::RunCalibrate(co).ok());
  pipeline::HandEyeOptions ho;
  ho.images = co.images;
  ho.poses = co.images;
  ho.pattern = co.pattern;
  ho.calibration = co.out;
  ho.stereo = true;
  ho.out = (tmp / "handeye.json").string();
  const auto r = pipeline::RunHandEye(ho);
  ASSERT_TRUE(r.ok()) << r.message;
  const auto j = nlohmann::json::parse(base::ReadFileBytes(tmp / "handeye.json"));
  const auto& tsai = j["solutions"][0];
  EXPECT_EQ(tsai["method"], "tsai");
  EXPECT_LT(tsai["board_rotation_spread_deg"].get<double>(), 0.5);
  EXPECT_LT(tsai["board_translation_spread_mm"].get<double>(), 1.0);
  EXPECT_LT(j["closure_rotation_deg"].get<double>(), 0.5);
  EXPECT_LT(j["closure_translation_mm"].get<double>(), 1.0);
  EXPECT_EQ(j["captures_used"].size(), 5u);
  // The other convention (marker_from_tracker) does not fit: the files are tracker_from_marker.
  ho.poses_inverted = true;
  ho.force = true;
  ASSERT_TRUE(pipeline::RunHandEye(ho).ok());
  const auto k = nlohmann::json::parse(base::ReadFileBytes(tmp / "handeye.json"));
  EXPECT_GT(k["solutions"][0]["board_rotation_spread_deg"].get<double>(), 2.0);
}

}  // namespace
}  // namespace resectar::calib

namespace resectar::calib {
namespace {

Eigen::Isometry3d FromJson4x4(const nlohmann::json& m) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = m[r][c].get<double>();
    T.translation()[r] = m[r][3].get<double>();
  }
  return T;
}

// The phantom's captures through the commands: intrinsics within 0.3 %, hand-eye within 0.5°
// and 1 mm of the truth (the issue's phantom targets).
TEST(PhantomCaptures, CalibrateAndHandEyeAgainstTheTruth) {
  TempDir tmp;
  phantom::PhantomOptions po;
  po.stereo = true;
  const io::Calibration truth = phantom::PhantomCalibration(po);
  phantom::CaptureOptions co;
  co.views = 12;
  phantom::WriteCalibrationCaptures(tmp / "captures", truth, co);
  for (const char* kind : {"chessboard", "dots"}) {
    pipeline::CalibrateOptions o;
    o.images = (tmp / "captures" / kind).string();
    o.pattern = std::string(kind) == "dots" ? "dots:25x18:5" : "chessboard:9x6:10";
    o.stereo = true;
    o.out = (tmp / (std::string(kind) + "-camera.yml")).string();
    const auto r = pipeline::RunCalibrate(o);
    ASSERT_TRUE(r.ok()) << kind << ": " << r.message;
    const io::Calibration c = io::ReadCalibration(o.out);
    for (const auto& [got, want] : {std::make_pair(c.left, truth.left), std::make_pair(*c.right, *truth.right)}) {
      EXPECT_NEAR(got.fx(), want.fx(), 0.003 * want.fx()) << kind;
      EXPECT_NEAR(got.fy(), want.fy(), 0.003 * want.fy()) << kind;
      EXPECT_NEAR(got.cx(), want.cx(), 3.0) << kind;
      EXPECT_NEAR(got.cy(), want.cy(), 3.0) << kind;
    }
    EXPECT_NEAR(c.stereo->baseline_mm(), truth.stereo->baseline_mm(), 0.05) << kind;
    std::printf("phantom %s: fx %.2f (true %.2f), right fx %.2f (true %.2f), baseline %.3f mm (true %.3f)\n", kind, c.left.fx(),
                truth.left.fx(), c.right->fx(), truth.right->fx(), c.stereo->baseline_mm(), truth.stereo->baseline_mm());
  }
  pipeline::HandEyeOptions h;
  h.images = (tmp / "captures" / "chessboard").string();
  h.poses = (tmp / "captures" / "tracking").string();
  h.pattern = "chessboard:9x6:10";
  h.calibration = (tmp / "chessboard-camera.yml").string();
  h.stereo = true;
  h.out = (tmp / "handeye.json").string();
  const auto r = pipeline::RunHandEye(h);
  ASSERT_TRUE(r.ok()) << r.message;
  const auto j = nlohmann::json::parse(base::ReadFileBytes(tmp / "handeye.json"));
  const auto t = nlohmann::json::parse(base::ReadFileBytes(tmp / "captures" / "truth.json"));
  const Eigen::Isometry3d X = FromJson4x4(j["hand_from_camera_left"]), Xt = FromJson4x4(t["hand_from_camera_left"]);
  EXPECT_LT(RotDeg(X, Xt), 0.5);
  EXPECT_LT((X.translation() - Xt.translation()).norm(), 1.0);
  const Eigen::Isometry3d tsai = FromJson4x4(j["solutions"][0]["hand_from_camera_left"]);
  std::printf("phantom hand-eye: refined %.3f° / %.3f mm, Tsai (left) %.3f° / %.3f mm\n", RotDeg(X, Xt),
              (X.translation() - Xt.translation()).norm(), RotDeg(tsai, Xt), (tsai.translation() - Xt.translation()).norm());
}

}  // namespace
}  // namespace resectar::calib

#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

namespace resectar::calib {
namespace {

// Calibration from a video: a slow sweep over the board with some frames blurred; the picker
// keeps sharp, spread views (at most --max-views) and the result matches the camera.
TEST(CalibrateStage, FromAVideoPicksSharpSpreadViews) {
  TempDir tmp;
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  io::CameraIntrinsics cam = TrueCamera();
  cam.distortion.setZero();  // the video codec's artefacts are the test here, not the lens
  const auto poses = Poses(p, 40, 230, 40);
  const fs::path video = tmp / "sweep.avi";
  cv::VideoWriter writer(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, cv::Size(cam.width, cam.height));
  ASSERT_TRUE(writer.isOpened());
  const RenderSettings rs;
  const cv::Mat printed = DrawPattern(p, rs.px_per_mm);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    cv::Mat frame = RenderPatternView(p, cam, poses[i].R, poses[i].t, rs, printed);
    if (i % 4 == 3) cv::GaussianBlur(frame, frame, cv::Size(), 4.0);  // motion blur
    writer.write(frame);
  }
  writer.release();
  pipeline::CalibrateOptions o;
  o.video = video.string();
  o.pattern = p.ToString();
  o.max_views = 12;
  o.out = (tmp / "camera.yml").string();
  const auto r = pipeline::RunCalibrate(o);
  ASSERT_TRUE(r.ok()) << r.message;
  const auto report = nlohmann::json::parse(base::ReadFileBytes(tmp / "reports" / "calibrate.json"));
  EXPECT_LE(report["metrics"]["views_total"].get<int>(), 12);
  EXPECT_GE(report["metrics"]["views_used"].get<int>(), 8);
  bool blurred_reported = false;
  for (const auto& line : r.summary) blurred_reported |= line.find("10 rejected as blurred") != std::string::npos;
  EXPECT_TRUE(blurred_reported) << (r.summary.empty() ? "" : r.summary[0]);
  const io::Calibration c = io::ReadCalibration(tmp / "camera.yml");
  EXPECT_NEAR(c.left.fx(), cam.fx(), 0.005 * cam.fx());
  // A file that is not a video: a message naming it, nothing written.
  test::WriteBytes(tmp / "not-a-video.avi", "plain text");
  o.video = (tmp / "not-a-video.avi").string();
  o.out = (tmp / "other.yml").string();
  const auto bad = pipeline::RunCalibrate(o);
  EXPECT_FALSE(bad.ok());
  EXPECT_NE(bad.message.find("not-a-video.avi"), std::string::npos) << bad.message;
  EXPECT_FALSE(fs::exists(tmp / "other.yml"));
}


// A stereo laparoscope's side-by-side video of the board (both eyes in each frame): the picker
// keeps views where both halves show it, and the stereo calibration recovers the rig.
TEST(CalibrateStage, FromASideBySideStereoVideo) {
  TempDir tmp;
  const Pattern p = Pattern::Parse("chessboard:9x6:10");
  StereoRig rig;
  rig.left.distortion.setZero();  // the codec's artefacts are the test here, not the lens
  rig.right.distortion.setZero();
  const auto poses = Poses(p, 30, 230, 35);
  const fs::path video = tmp / "stereo.avi";
  cv::VideoWriter writer(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0,
                         cv::Size(2 * rig.left.width, rig.left.height));
  ASSERT_TRUE(writer.isOpened());
  const RenderSettings rs;
  const cv::Mat printed = DrawPattern(p, rs.px_per_mm);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const cv::Mat l = RenderPatternView(p, rig.left, poses[i].R, poses[i].t, rs, printed);
    const cv::Mat r = RenderPatternView(p, rig.right, rig.R * poses[i].R, rig.R * poses[i].t + rig.T, rs, printed);
    cv::Mat both;
    cv::hconcat(l, r, both);
    writer.write(both);
  }
  writer.release();
  pipeline::CalibrateOptions o;
  o.video = video.string();
  o.stereo = true;
  o.pattern = p.ToString();
  o.max_views = 15;
  o.out = (tmp / "camera.yml").string();
  const auto r = pipeline::RunCalibrate(o);
  ASSERT_TRUE(r.ok()) << r.message;
  const io::Calibration c = io::ReadCalibration(tmp / "camera.yml");
  ASSERT_TRUE(c.is_stereo());
  std::cout << "[side-by-side stereo video] fx " << c.left.fx() << " / " << c.right->fx() << " (true " << rig.left.fx() << " / "
            << rig.right.fx() << "), baseline " << c.stereo->baseline_mm() << " mm (true " << cv::norm(rig.T) << ")\n";
  EXPECT_NEAR(c.left.fx(), rig.left.fx(), 0.005 * rig.left.fx());
  EXPECT_NEAR(c.right->fx(), rig.right.fx(), 0.005 * rig.right.fx());
  EXPECT_NEAR(c.stereo->baseline_mm(), cv::norm(rig.T), 0.1);
  // An odd width cannot be two eyes side by side: refused by name, nothing written.
  const fs::path odd = tmp / "odd.avi";
  cv::VideoWriter w2(odd.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, cv::Size(641, 480));
  ASSERT_TRUE(w2.isOpened());
  for (int i = 0; i < 3; ++i) w2.write(cv::Mat(480, 641, CV_8UC3, cv::Scalar(90, 90, 90)));
  w2.release();
  o.video = odd.string();
  o.out = (tmp / "odd.yml").string();
  const auto bad = pipeline::RunCalibrate(o);
  EXPECT_FALSE(bad.ok());
  EXPECT_NE(bad.message.find("odd.avi"), std::string::npos) << bad.message;
  EXPECT_FALSE(fs::exists(tmp / "odd.yml"));
}

}  // namespace
}  // namespace resectar::calib
