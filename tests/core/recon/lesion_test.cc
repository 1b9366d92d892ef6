// Lesion localisation by colour (issue 18 item 6, seed 002 §4.3): the rays' point, the colour
// parser, and end to end on a phantom with a dye mark — with its SfM poses and with the true ones.
#include "core/recon/lesion.h"

#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/eval/evaluate.h"
#include "core/io/pose_csv.h"
#include "core/phantom/phantom.h"
#include "core/recon/reconstruct.h"
#include "tests/test_util.h"

namespace resectar::recon {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

TEST(Lesion, NearestPointToRaysIsExactForMeetingRaysAndRefusesParallelOnes) {
  const Eigen::Vector3d X(3, -2, 40);
  std::vector<Eigen::Vector3d> c{{0, 0, 0}, {10, 0, 0}, {0, 8, 5}}, d;
  for (const auto& ci : c) d.push_back((X - ci).normalized());
  Eigen::Vector3d p;
  ASSERT_TRUE(NearestPointToRays(c, d, &p));
  EXPECT_LT((p - X).norm(), 1e-9);
  EXPECT_FALSE(NearestPointToRays({{0, 0, 0}, {1, 0, 0}}, {{0, 0, 1}, {0, 0, 1}}, &p));
}

TEST(Lesion, ColourRangesAndTheirErrors) {
  EXPECT_DOUBLE_EQ(ParseColourRange("blue").h_min_deg, 200);
  const ColourRange c = ParseColourRange("hsv:340-20,80,50");  // a red that wraps through 0°
  EXPECT_DOUBLE_EQ(c.h_min_deg, 340);
  EXPECT_DOUBLE_EQ(c.h_max_deg, 20);
  EXPECT_EQ(c.s_min, 80);
  for (const char* bad : {"purple", "hsv:10-20", "hsv:10-400,1,1", "hsv:a-b,c,d", "hsv:10-20,1,1x"}) {
    try {
      ParseColourRange(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const base::InputError& e) {
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
    }
  }
}

// A 640×360 kidney phantom with a 4 mm dye mark, reconstructed by COLMAP. Measured: 1.42 and
// 1.76 mm against the truth after the keyframe cameras' similarity alignment, median 0.61 and
// 0.74 mm in the keyframes' own cameras; with the true keyframe poses 0.26 mm (the method's own
// error).
TEST(Lesion, ADyeMarkOnAPhantomIsPlacedFromTheKeyframes) {
  test::TempDir dir;
  const fs::path c = dir / "case";
  phantom::PhantomOptions o;
  o.deformation_model = phantom::PhantomOptions::DeformationModel::kAnalytic;
  o.width = 640;
  o.height = 360;
  o.exploration_s = 8;
  o.live_s = 2;
  o.lesion_radius_mm = 4;
  phantom::GeneratePhantom(c, o);
  const json truth = json::parse(base::ReadFileBytes(c / "ground_truth" / "truth.json"));
  ASSERT_TRUE(truth.contains("lesion"));
  // No keyframes yet: refused by name.
  try {
    RunLocalize(c, {});
    ADD_FAILURE() << "localize ran without keyframes";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("keyframes.json"), std::string::npos) << e.what();
  }
  ASSERT_TRUE(RunReconstruct(c, {}).ok);
  // A colour that is not there: a failed result naming it, and no lesion/.
  LocalizeOptions green;
  green.colour = "green";
  const LocalizeResult none = RunLocalize(c, green);
  EXPECT_FALSE(none.ok);
  EXPECT_NE(none.message.find("green"), std::string::npos) << none.message;
  EXPECT_FALSE(fs::exists(c / "lesion"));

  const LocalizeResult r = RunLocalize(c, {});
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_TRUE(fs::exists(c / "lesion" / "check.png"));
  EXPECT_GE(r.metrics["views_used"].get<int>(), 6);
  const eval::EvaluateResult e = eval::RunEvaluate(c, {});
  ASSERT_TRUE(e.metrics.contains("lesion_error_mm")) << e.message;
  const double aligned = e.metrics["lesion_error_mm"], in_cameras = e.metrics["lesion_error_keyframes_mm"]["median"];
  std::cout << "[lesion, SfM poses] " << r.metrics["views_used"] << " views, reprojection " << r.metrics["reprojection_rms_px"]
            << " px; error " << aligned << " mm aligned, " << in_cameras << " mm median in the keyframe cameras\n";
  EXPECT_LE(aligned, 2.5);  // the SfM poses' own error (keyframe APE ~0.7 mm) dominates
  EXPECT_LE(in_cameras, 1.2);  // measured 0.61 and 0.74 mm (COLMAP varies run to run)

  // The same keyframes with their true poses (world = the scene, in mm): the method alone.
  json kj = json::parse(base::ReadFileBytes(c / "keyframes" / "keyframes.json"));
  std::map<int, Eigen::Isometry3d> poses;
  for (const io::PoseRow& row : io::ReadPoseCsv(c / "ground_truth" / "exploration_camera_from_scene.csv"))
    poses[row.frame] = row.camera_from_scene;
  for (json& k : kj["keyframes"]) {
    const Eigen::Matrix4d T = poses.at(k["frame"].get<int>()).matrix();
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) k["camera_from_world"][a][b] = T(a, b);
  }
  std::ofstream(c / "keyframes" / "keyframes.json") << kj.dump(1);
  const LocalizeResult t = RunLocalize(c, {});
  ASSERT_TRUE(t.ok) << t.message;
  const auto& tc = truth["lesion"]["centre_mm"];
  const double method = (t.centre_world - Eigen::Vector3d(tc[0], tc[1], tc[2])).norm();
  std::cout << "[lesion, true poses] " << t.metrics["views_used"] << " views, error " << method << " mm\n";
  EXPECT_LE(method, 0.5);
}

}  // namespace
}  // namespace resectar::recon
