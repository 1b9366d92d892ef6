// The AR overlay on a synthetic scene with a known answer: a spherical organ with a tumour under
// its top, the ring from a port straight above, seen from the side so that half of the ring is
// behind the organ. Checks the safety rule (nothing of the model without confidence), where the
// ring is drawn, which of its parts are marked hidden, the blended tumour, and the rings' file.
#include "core/guide/overlay.h"

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/geometry/rasterizer.h"
#include "core/geometry/shapes.h"

namespace resectar::guide {
namespace {

struct Scene {
  OverlayScene scene;
  io::CameraIntrinsics camera;
  Eigen::Isometry3d camera_from_reference;
  Eigen::Vector3d eye;
  Scene() {
    scene.organ = geometry::MakeIcosphere(5, 40);
    OverlayTumour t;
    t.name = "T1";
    t.tumour = geometry::MakeIcosphere(3, 5, Eigen::Vector3d(0, 0, 28));
    t.margin = geometry::MakeIcosphere(3, 10, Eigen::Vector3d(0, 0, 28));
    t.margin_mm = 5;
    scene.tumours.push_back(t);
    scene.rings = ComputeRings(scene.organ, scene.tumours, {{"top", {0, 0, 200}}});
    camera.width = 640;
    camera.height = 480;
    camera.K << 500, 0, 319.5, 0, 500, 239.5, 0, 0, 1;
    camera.distortion = Eigen::VectorXd::Zero(5);
    // From the side, a little above the sphere's top: the ring (around the top, radius ~10 mm)
    // faces the camera on its near part and is hidden behind the crest on its far part.
    eye = Eigen::Vector3d(160, 0, 50);
    camera_from_reference = geometry::CameraLookingAt(eye, Eigen::Vector3d(0, 0, 30));
  }
};

cv::Mat Background(const io::CameraIntrinsics& c) {
  return cv::Mat(c.height, c.width, CV_8UC3, cv::Scalar(60, 60, 140));
}

TEST(Overlay, NothingOfTheModelIsDrawnWithoutConfidence) {
  Scene s;
  ASSERT_EQ(s.scene.rings.size(), 1u);
  ASSERT_EQ(s.scene.rings[0].ring.status, RingStatus::kOk) << s.scene.rings[0].ring.message;
  OverlayRenderer renderer(s.scene, s.camera);
  const cv::Mat before = Background(s.camera);
  cv::Mat frame = before.clone();
  renderer.Draw(&frame, s.camera_from_reference, OverlayStatus{false, "tracking lost"});
  // Only the status box in the bottom-left corner changes; it says so in red.
  cv::Mat diff;
  cv::absdiff(frame, before, diff);
  cv::Mat changed;
  cv::cvtColor(diff, changed, cv::COLOR_BGR2GRAY);
  const cv::Rect status_box(0, s.camera.height - 60, s.camera.width, 60);
  cv::Mat outside = changed.clone();
  outside(status_box).setTo(0);
  EXPECT_EQ(cv::countNonZero(outside), 0);
  EXPECT_GT(cv::countNonZero(changed(status_box)), 500);
  const cv::Vec3b box = frame.at<cv::Vec3b>(s.camera.height - 12, 10);
  EXPECT_GT(box[2], 120);
  EXPECT_LT(box[1], 60);
}

TEST(Overlay, RingIsDrawnWhereItProjectsAndItsFarHalfIsMarkedHidden) {
  Scene s;
  OverlayRenderer renderer(s.scene, s.camera);
  const auto loops = renderer.ProjectRings(s.camera_from_reference);
  ASSERT_EQ(loops.size(), 1u);
  const RingLoop& ring = s.scene.rings[0].ring.loops[0];
  ASSERT_EQ(loops[0].px.size(), ring.size());
  // Visibility against the sphere's analytic answer: a point is seen when its outward normal
  // faces the camera; points within ~9° of the silhouette are left out (the depth test's
  // tolerance: 2 mm plus the slope within a quarter-resolution pixel).
  int agree = 0, counted = 0, visible = 0, hidden = 0;
  for (std::size_t i = 0; i < ring.size(); ++i) {
    const Eigen::Vector3d n = ring[i].normalized();
    const double facing = n.dot((s.eye - ring[i]).normalized());
    if (std::abs(facing) < 0.15) continue;
    ++counted;
    const bool expect = facing > 0;
    agree += (loops[0].visible[i] == 1) == expect;
    (expect ? visible : hidden) += 1;
  }
  ASSERT_GT(visible, 20);
  ASSERT_GT(hidden, 10);
  EXPECT_EQ(agree, counted);
  // Projection: the pinhole projection (no distortion here).
  const geometry::PinholeCamera pin =
      geometry::PinholeCamera::FromK(s.camera.K, s.camera.width, s.camera.height);
  for (std::size_t i = 0; i < ring.size(); i += 7) {
    const Eigen::Vector2d q = pin.Project(s.camera_from_reference * ring[i]);
    EXPECT_NEAR(loops[0].px[i].x, q.x(), 0.01);
    EXPECT_NEAR(loops[0].px[i].y, q.y(), 0.01);
  }
  // Drawn: the visible part in the tumour's colour at its projected pixels.
  cv::Mat frame = Background(s.camera);
  OverlayOptions o;
  o.legend = false;
  OverlayRenderer plain(s.scene, s.camera, o);
  plain.Draw(&frame, s.camera_from_reference, OverlayStatus{true, "tracking"});
  const cv::Scalar colour = OverlayRenderer::TumourColour(0);
  int on_colour = 0, tested = 0;
  for (std::size_t i = 0; i < ring.size(); ++i) {
    if (loops[0].visible[i] != 1) continue;
    const cv::Point p(static_cast<int>(std::lround(loops[0].px[i].x)),
                      static_cast<int>(std::lround(loops[0].px[i].y)));
    const cv::Vec3b v = frame.at<cv::Vec3b>(p);
    ++tested;
    on_colour += std::abs(v[0] - colour[0]) < 40 && std::abs(v[1] - colour[1]) < 40 &&
                 std::abs(v[2] - colour[2]) < 40;
  }
  EXPECT_GE(on_colour, 0.9 * tested) << on_colour << " of " << tested;
}

TEST(Overlay, TumourIsBlendedNotOpaque) {
  Scene s;
  OverlayOptions o;
  o.legend = false;
  o.organ_wireframe = o.margin_wireframe = false;
  OverlayRenderer renderer(s.scene, s.camera, o);
  cv::Mat frame = Background(s.camera);
  renderer.Draw(&frame, s.camera_from_reference, OverlayStatus{true, "tracking"});
  const geometry::PinholeCamera pin =
      geometry::PinholeCamera::FromK(s.camera.K, s.camera.width, s.camera.height);
  const Eigen::Vector2d c = pin.Project(s.camera_from_reference * Eigen::Vector3d(0, 0, 28));
  const cv::Vec3b v = frame.at<cv::Vec3b>(static_cast<int>(std::lround(c.y())),
                                          static_cast<int>(std::lround(c.x())));
  const cv::Scalar t = OverlayRenderer::TumourColour(0), bg(60, 60, 140);
  // Between the video and the tumour colour on every channel where they differ (α = 0.55).
  for (int ch = 0; ch < 3; ++ch) {
    if (std::abs(t[ch] - bg[ch]) < 30) continue;
    const double a = (v[ch] - bg[ch]) / (t[ch] - bg[ch]);
    EXPECT_GT(a, 0.25) << "channel " << ch;
    EXPECT_LT(a, 0.75) << "channel " << ch;
  }
}

TEST(Overlay, RingsFileRoundTripsAndNamesBadFields) {
  Scene s;
  const nlohmann::json j = RingsToJson(s.scene.rings, s.scene.tumours, "reference");
  const std::vector<OverlayRing> back = RingsFromJson(j, {"T1"}, "rings.json");
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].port, "top");
  EXPECT_EQ(back[0].ring.status, RingStatus::kOk);
  ASSERT_EQ(back[0].ring.loops.size(), s.scene.rings[0].ring.loops.size());
  EXPECT_NEAR((back[0].ring.loops[0][3] - s.scene.rings[0].ring.loops[0][3]).norm(), 0.0, 1e-9);
  try {
    RingsFromJson(j, {"T7"}, "rings.json");
    FAIL() << "an unknown tumour must be rejected";
  } catch (const base::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("rings[0].tumour"), std::string::npos) << e.what();
  }
  nlohmann::json bad = j;
  bad["rings"][0]["status"] = "maybe";
  EXPECT_THROW(RingsFromJson(bad, {"T1"}, "rings.json"), base::FormatError);
}

}  // namespace
}  // namespace resectar::guide
