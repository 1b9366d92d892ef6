// The safety volume's pieces (safety.h) and `safety-volume` end to end on a stereo phantom
// (issue 19 item 2; seed 000): precision and recall of the area as seed 000 §3 measures them,
// the volume against the true surface and the gauge against the true instrument tips.
#include "core/track/safety.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/eval/evaluate.h"
#include "core/io/case_manifest.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/io/calibration.h"
#include "core/eval/safety_truth.h"
#include "core/phantom/phantom.h"
#include "core/track/safety_case.h"
#include "core/track/safety_layer.h"
#include "tests/core/track/live_stereo_phantom.h"
#include "tests/test_util.h"

namespace resectar::track {
namespace {

namespace fs = std::filesystem;

TEST(SafetyVolume, EllipsoidDistanceMatchesADenseSampling) {
  const Eigen::Vector3d radii(12.0, 7.0, 2.5);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-30.0, 30.0);
  // The surface sampled finely (0.1° steps would be 6.5M points; 0.5° gives ≤ 0.06 mm spacing).
  std::vector<Eigen::Vector3d> surface;
  for (double th = 0; th <= 180.0; th += 0.5)
    for (double ph = 0; ph < 360.0; ph += 0.5) {
      const double t = th * M_PI / 180, p = ph * M_PI / 180;
      surface.emplace_back(radii.x() * std::sin(t) * std::cos(p), radii.y() * std::sin(t) * std::sin(p), radii.z() * std::cos(t));
    }
  for (int k = 0; k < 20; ++k) {
    const Eigen::Vector3d q(u(rng), u(rng), u(rng) / 3.0);
    double brute = 1e9;
    for (const auto& s : surface) brute = std::min(brute, (s - q).norm());
    const bool inside = q.cwiseQuotient(radii).squaredNorm() <= 1.0;
    const double d = DistanceToEllipsoid(radii, q);
    if (inside) {
      EXPECT_EQ(d, 0.0);
    } else {
      EXPECT_NEAR(d, brute, 0.05) << q.transpose();  // the sampling's own spacing
    }
  }
}

// A curved tissue patch (a sphere cap of radius 40 mm, 20 mm across, 70 mm away) as the depth
// map's back-projection gives it.
AreaSurface Cap(int n, std::mt19937& rng, double sigma = 0.2) {
  AreaSurface s;
  std::normal_distribution<double> noise(0.0, sigma);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const double x = -10.0 + 20.0 * i / (n - 1), y = -10.0 + 20.0 * j / (n - 1);
      const double z = 70.0 + (40.0 - std::sqrt(40.0 * 40.0 - x * x - y * y));
      s.points.emplace_back(x, y, z + (sigma > 0 ? noise(rng) : 0.0));
    }
  return s;
}

TEST(SafetyVolume, StereoOutliersBehindTheAreaAreDropped) {
  std::mt19937 rng(5);
  AreaSurface s = Cap(40, rng);
  const std::size_t tissue = s.points.size();
  // A third more points along the rays 40–200 mm behind (a highlight's wrong disparities).
  std::uniform_real_distribution<double> behind(40.0, 200.0);
  std::uniform_int_distribution<std::size_t> pick(0, tissue - 1);
  for (std::size_t k = 0; k < tissue / 3; ++k) {
    const Eigen::Vector3d p = s.points[pick(rng)];
    s.points.push_back(p * (1.0 + behind(rng) / p.z()));
  }
  const int removed = RejectSurfaceOutliers(&s, 1.5);
  // All outliers go, and at most 2 % of the tissue (its 0.2 mm noise against a ≥ 1.5 mm band).
  EXPECT_GE(removed, static_cast<int>(tissue / 3));
  EXPECT_LE(removed, static_cast<int>(tissue / 3 + tissue / 50));
  for (const auto& p : s.points) EXPECT_LT(p.z(), 75.0);
}

TEST(SafetyVolume, EllipsoidsEncloseTheAreaAndPcaFollowsIt) {
  std::mt19937 rng(6);
  for (VolumeShape shape : {VolumeShape::kEllipsoid, VolumeShape::kPca}) {
    SafetyVolumeOptions o;
    o.shape = shape;
    o.trim = 0.0;
    const AreaSurface cap = Cap(30, rng, 0.0);
    const SafetyVolume v(cap, o);
    for (const auto& p : cap.points) EXPECT_LT(v.DistanceToVolume(p), 1e-6) << ToString(shape);
    // The camera-axis ellipsoid's third axis is z; the PCA one's is the cap's normal (z). The
    // smallest ellipsoid of the extents' proportions that holds them is at most √3 times the
    // 10 mm half-side (the corners of the box); the thin axis stays thin.
    EXPECT_GT(std::abs(v.axes().col(2).z()), 0.99) << ToString(shape);
    EXPECT_LT(v.radii().maxCoeff(), 10.0 * std::sqrt(3.0) + 3.0) << ToString(shape);
    EXPECT_LT(v.radii().minCoeff(), 5.0) << ToString(shape);
    // A tool tip 5 mm in front of the cap's centre: the surface is 5 mm away, the volume nearer.
    const Eigen::Vector3d tip(0, 0, 65.0);
    EXPECT_NEAR(v.DistanceToSurface(tip), 5.0, 0.3);
    EXPECT_LT(v.DistanceToVolume(tip), 5.0);
  }
}

TEST(SafetyVolume, OffsetSurfaceIsTheSurfaceGrownByItsMargin) {
  std::mt19937 rng(7);
  SafetyVolumeOptions o;
  o.shape = VolumeShape::kOffset;
  o.offset_mm = 3.0;
  AreaSurface cap = Cap(30, rng);
  const SafetyVolume v(cap, o);
  EXPECT_NEAR(v.DistanceToVolume(Eigen::Vector3d(0, 0, 60.0)), 7.0, 0.4);   // 10 mm off the surface
  EXPECT_EQ(v.DistanceToVolume(Eigen::Vector3d(0, 0, 68.0)), 0.0);          // 2 mm: inside the margin
}

// A textured image moved by a known similarity per frame: the tracked polygon follows it.
TEST(AreaTracker, FollowsAMovingAreaAndFindsItAgainAfterABlackout) {
  cv::Mat texture(480, 640, CV_8U);
  cv::RNG rng(11);
  rng.fill(texture, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(texture, texture, cv::Size(0, 0), 2.0);
  cv::normalize(texture, texture, 0, 255, cv::NORM_MINMAX);
  auto view = [&](double a, double tx, double ty, double s) {
    const cv::Mat M = cv::getRotationMatrix2D(cv::Point2f(320, 240), a, s);
    cv::Mat m = M.clone();
    m.at<double>(0, 2) += tx;
    m.at<double>(1, 2) += ty;
    cv::Mat out;
    cv::warpAffine(texture, out, m, texture.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
    for (int r = 0; r < 2; ++r)
      for (int c = 0; c < 3; ++c) H(r, c) = m.at<double>(r, c);
    return std::make_pair(out, H);
  };
  const std::vector<Eigen::Vector2d> polygon{{280, 200}, {370, 210}, {360, 290}, {290, 280}};
  auto [first, H0] = view(0, 0, 0, 1);
  AreaTracker tracker(first, polygon);
  auto error = [&](const AreaTrackFrame& f, const Eigen::Matrix3d& H) {
    double e = 0;
    const auto truth = MapPolygon(H, polygon);
    for (std::size_t i = 0; i < truth.size(); ++i) e = std::max(e, (truth[i] - f.polygon[i]).norm());
    return e;
  };
  for (int k = 1; k <= 40; ++k) {
    auto [img, H] = view(0.4 * k, 1.5 * k, -0.8 * k, 1.0 + 0.004 * k);
    const AreaTrackFrame f = tracker.Track(img);
    ASSERT_EQ(f.status, AreaStatus::kTracked) << "frame " << k;
    EXPECT_LT(error(f, H), 1.5) << "frame " << k;
  }
  // Ten black frames (the lens-cleaning blackout): lost, never a polygon.
  for (int k = 0; k < 10; ++k) EXPECT_EQ(tracker.Track(cv::Mat::zeros(480, 640, CV_8U)).status, AreaStatus::kLost);
  auto [back, Hb] = view(25.0, -30.0, 20.0, 1.15);
  const AreaTrackFrame f = tracker.Track(back);
  ASSERT_EQ(f.status, AreaStatus::kRedetected);
  EXPECT_LT(error(f, Hb), 2.0);
}

TEST(AreaTracker, RefusesAnAreaWithoutTexture) {
  const cv::Mat flat(240, 320, CV_8U, cv::Scalar(120));
  EXPECT_THROW(AreaTracker(flat, {{100, 100}, {200, 100}, {200, 200}}), base::InputError);
  EXPECT_THROW(AreaTracker(flat, {{100, 100}, {200, 100}}), base::InputError);
}

TEST(SafetyFiles, MalformedAreaAndToolTipsNameTheFile) {
  const test::TempDir tmp;
  const fs::path area = tmp / "area.json";
  std::ofstream(area) << R"({"frame": 3, "polygon": [[1, 2], [3, 4]]})";
  try {
    ReadSafetyArea(area);
    FAIL();
  } catch (const base::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("area.json"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("3 vertices"), std::string::npos);
  }
  std::ofstream(area) << R"({"frame": 3, "polygon": [[1, 2], [3, 4], [5, 6]]})";
  EXPECT_EQ(ReadSafetyArea(area).polygon.size(), 3u);
  const fs::path tips = tmp / "tips.csv";
  std::ofstream(tips) << "frame,tool,x_mm,y_mm,z_mm\n1,1,0,0,50\n2,1,0,nan,50\n";
  try {
    ReadToolTips(tips);
    FAIL();
  } catch (const base::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("tips.csv"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("line 3"), std::string::npos);
  }
  EXPECT_THROW(ReadSafetyArea(tmp / "missing.json"), base::IoError);
}

// End to end on the stereo phantom's live video: the camera moving over the organ, two 3D
// instruments dipping to 1 mm of the area, the organ leaving the view, the blackout.
TEST(SafetyCase, TracksReconstructsAndGaugesTheAreaOnAStereoPhantom) {
  const test::TempDir tmp;
  const fs::path dir = tmp / "case";
  phantom::GeneratePhantom(dir, test::LiveStereoPhantom());
  ASSERT_TRUE(fs::exists(dir / "ground_truth" / "tool_tips.csv"));
  // The operator's area: the true tissue patch (8 mm) nearest the image centre of frame 0.
  const io::Calibration cal = io::ReadCalibration(dir / "calibration" / "camera.yml");
  const geometry::TriMesh organ = io::ReadMesh(dir / "ground_truth" / "organ.vtp").mesh;
  const auto live = io::ReadPoseCsv(dir / "ground_truth" / "live_camera_from_scene.csv");
  eval::SafetyTruth truth(organ, cal);
  SafetyArea area;
  area.polygon = truth.SimulateArea(live[0].camera_from_scene, 8.0);
  ASSERT_GE(area.polygon.size(), 3u);
  SafetyCaseOptions so;
  so.area = "area.json";
  so.tool_tips = (dir / "ground_truth" / "tool_tips.csv").string();
  so.reconstruct_every = 1;  // repeatable: every frame on the loop's thread
  so.realtime = false;
  const LiveResult r = RunSafetyVolume(dir, area, so);
  ASSERT_TRUE(r.ok) << r.message;
  for (const char* f : {"safety/track.csv", "safety/area.json", "safety/safety.json", "safety/overlay.avi"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  EXPECT_GT(r.metrics["frames_warning"].get<int>() + r.metrics["frames_danger"].get<int>(), 10);
  const eval::EvaluateResult e = eval::RunEvaluate(dir, {});
  const auto& m = e.metrics;
  ASSERT_TRUE(m.contains("safety_precision")) << m.dump();
  // Measured 1.00 / 0.96 / 0.46 mm / 0.98 mm on this phantom (seed 000: precision 0.898, recall
  // 0.932; the clinical requirement it cites, < 5 mm); the bounds leave room for other machines'
  // decoders.
  EXPECT_GE(m["safety_precision"].get<double>(), 0.95);
  EXPECT_GE(m["safety_recall"].get<double>(), 0.85);
  EXPECT_LE(m["safety_volume_error_mm"]["median"].get<double>(), 1.0);
  ASSERT_TRUE(m.contains("safety_gauge_error_mm"));
  EXPECT_LE(m["safety_gauge_error_mm"]["median"].get<double>(), 2.0);
  // The area is not shown where it is not visible (out of view, blackout) more than once.
  EXPECT_LE(m["safety_frames_shown_not_visible"].get<int>(), 2);
  // The layer read back from safety/ (overlay --safety, the Live AR step) draws what the loop
  // showed: over a frame in the danger band, both eyes are tinted red at the volume's centre.
  SafetyLayer layer(dir);
  EXPECT_EQ(layer.first_frame(), 0);
  EXPECT_EQ(layer.last_frame(), r.metrics["frames"].get<int>() - 1);
  std::map<int, SafetyTrackRow> rows;
  for (const SafetyTrackRow& row : ReadSafetyTrack(dir / "safety" / "track.csv")) rows[row.frame] = row;
  int danger = -1;
  for (const auto& [f, row] : rows) {
    if (layer.Level(f) == "danger") {
      danger = f;
      break;
    }
  }
  ASSERT_GE(danger, 0);
  EXPECT_LT(layer.Distance(danger), 2.0);
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  right_from_left.linear() = cal.stereo->right_from_left_R;
  right_from_left.translation() = cal.stereo->right_from_left_t;
  const cv::Mat grey(360, 640, CV_8UC3, cv::Scalar(128, 128, 128));
  cv::Mat left = grey.clone(), right = grey.clone();
  ASSERT_TRUE(layer.Draw(danger, &left, &right));
  auto red_at = [](const cv::Mat& img, const Eigen::Vector3d& p, const io::CameraIntrinsics& cam) {
    std::vector<cv::Point2f> px;
    cv::projectPoints(std::vector<cv::Point3f>{cv::Point3f(p.x(), p.y(), p.z())}, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0),
                      io::CameraMatrix(cam), io::DistortionRow(cam), px);
    const cv::Vec3b c = img.at<cv::Vec3b>(cv::Point(px[0]));
    return c[2] > c[1] + 20;
  };
  EXPECT_TRUE(red_at(left, rows[danger].centre, cal.left));
  EXPECT_TRUE(red_at(right, right_from_left * rows[danger].centre, *cal.right));
  cv::Mat untouched = grey.clone();
  EXPECT_FALSE(layer.Draw(10000, &untouched));
  EXPECT_EQ(cv::norm(untouched, grey, cv::NORM_INF), 0.0);
  // `overlay --safety` on the case, which has no registration: the safety layer alone, both
  // eyes side by side.
  OverlayCaseOptions oo;
  oo.overlay.safety = true;
  oo.frames = {danger};
  oo.write_video = false;
  const LiveResult ov = RunOverlay(dir, oo);
  ASSERT_TRUE(ov.ok) << ov.message;
  EXPECT_EQ(ov.metrics["eyes"].get<int>(), 2);
  char png[64];
  std::snprintf(png, sizeof(png), "frame_%06d.png", danger);
  const cv::Mat shown = cv::imread((dir / "overlay" / png).string());
  EXPECT_EQ(shown.cols, 1280);
  EXPECT_EQ(shown.rows, 360);
  // A second run replaces safety/ as a whole; a bad area leaves it as it was.
  const std::string before = base::ReadFileBytes(dir / "safety" / "track.csv");
  SafetyArea off = area;
  for (auto& p : off.polygon) p.x() += 5000;
  EXPECT_THROW(RunSafetyVolume(dir, off, so), base::InputError);
  EXPECT_EQ(base::ReadFileBytes(dir / "safety" / "track.csv"), before);
}

// roi-track's deformation alarm, read back from roi/track.csv: the banner on the alarmed
// frames only, and not when the layer is switched off.
TEST(GuidanceLayers, DeformationAlarmBannerOnTheAlarmedFramesOnly) {
  const test::TempDir tmp;
  fs::create_directories(tmp / "roi");
  std::string csv =
      "frame,time_s,status_left,status_right,poi_x_mm,poi_y_mm,poi_z_mm,poi_left_u,poi_left_v,poi_right_u,poi_right_v,"
      "residual_left,residual_right,iterations_left,iterations_right,non_affine,alarm,patch_strain\n";
  for (int f = 0; f < 6; ++f) {
    const bool alarm = f == 3 || f == 4;
    csv += std::to_string(f) + "," + std::to_string(f / 15.0) + ",tracked,tracked,1,2,60,100,100,90,100,0.1,0.1,3,3," +
           (alarm ? "0.031" : "0.004") + "," + (alarm ? "1" : "0") + ",0.01\n";
  }
  base::WriteFileAtomic(tmp / "roi" / "track.csv", csv);
  ASSERT_TRUE(DeformationAlarm::Available(tmp.path()));
  const DeformationAlarm alarm(tmp.path());
  EXPECT_EQ(alarm.raised_frames(), 2);
  double non_affine = 0.0;
  EXPECT_TRUE(alarm.Raised(3, &non_affine));
  EXPECT_NEAR(non_affine, 0.031, 1e-9);
  EXPECT_FALSE(alarm.Raised(2));
  const GuidanceLayers layers(tmp.path(), /*safety=*/false, /*deformation_alarm=*/true);
  ASSERT_TRUE(layers.alarm());
  const cv::Mat grey(360, 640, CV_8UC3, cv::Scalar(128, 128, 128));
  for (int f : {2, 3}) {
    cv::Mat img = grey.clone();
    layers.Draw(f, &img);
    // The banner is orange across the top: B low, R high at its left end.
    const cv::Vec3b c = img.at<cv::Vec3b>(2, 2);
    EXPECT_EQ(f == 3, c[2] > 200 && c[0] < 100) << "frame " << f;
  }
  cv::Mat off = grey.clone();
  layers.Draw(3, &off, nullptr, true, /*alarm=*/false);
  EXPECT_EQ(cv::norm(off, grey, cv::NORM_INF), 0.0);
  // --safety on a case without a safety-volume result is refused by name.
  try {
    GuidanceLayers(tmp.path(), true, true, /*require_safety=*/true);
    ADD_FAILURE() << "no error";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("safety/track.csv"), std::string::npos) << e.what();
  }
}

TEST(SafetyCase, RefusesAMonoCase) {
  const test::TempDir tmp;
  const fs::path dir = tmp / "case";
  phantom::PhantomOptions o;
  o.deformation_model = phantom::PhantomOptions::DeformationModel::kAnalytic;
  o.width = 320;
  o.height = 180;
  o.exploration_s = 2.0;
  o.live_s = 2.0;
  phantom::GeneratePhantom(dir, o);
  SafetyArea area;
  area.polygon = {{100, 60}, {140, 60}, {140, 100}};
  SafetyCaseOptions so;
  so.area = "area.json";
  try {
    RunSafetyVolume(dir, area, so);
    FAIL();
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("stereo calibration"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "safety"));
}

}  // namespace
}  // namespace resectar::track
