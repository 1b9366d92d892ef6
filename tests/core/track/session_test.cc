// Recorded sessions (issue 10): what the recorder writes reads back exactly (the poses to the
// bit), the settings in force per frame follow the events, a half-written row is dropped, and a
// malformed row is named by its line.
#include "core/track/session.h"

#include <fstream>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "tests/test_util.h"

namespace resectar::track {
namespace {

namespace fs = std::filesystem;

SessionFrame Frame(int i) {
  SessionFrame f;
  f.frame = i;
  f.time_s = i / 15.0;
  f.wall_s = 0.01 * i;
  f.status = i % 3 == 0 ? TrackStatus::kLost : TrackStatus::kTracking;
  f.camera_from_reference = Eigen::Translation3d(0.1 * i, -2.0 / 3.0, 150.0 + 1.0 / 7.0) *
                            Eigen::AngleAxisd(0.3 + i * 1e-3, Eigen::Vector3d(1, 2, 3).normalized());
  f.inliers = 100 + i;
  f.organ_inliers = 50 + i;
  f.reprojection_px = 1.0 / 3.0;
  f.shown = 0x0123456789abcdefull + i;
  return f;
}

TEST(Session, RecordsAndReadsBackExactly) {
  test::TempDir tmp;
  SessionHeader h;
  h.video = "video/live.avi";
  h.video_sha256 = "ab";
  h.fps = 15;
  h.width = 64;
  h.height = 48;
  guide::OverlayOptions o;
  h.overlay = OverlaySettingsJson(o);
  fs::path dir;
  {
    SessionRecorder r(tmp.path(), h);
    dir = r.dir();
    for (int i = 0; i < 5; ++i) r.AddFrame(Frame(i));
    guide::OverlayOptions off = o;
    off.legend = false;
    r.AddEvent({0.05, 3, "settings", {{"overlay", OverlaySettingsJson(off)}, {"change", "legend off"}}});
    r.AddEvent({0.06, 4, "marker", {{"pixel", {10.5, 20.25}}, {"point_mm", {1, 2, 3}}, {"ring_distance_mm", 1.5}, {"tumour", "T1"}}});
    r.AddEvent({0.07, 4, "note", {{"text", "a note"}}});
    r.Finish();
  }
  EXPECT_EQ(dir.parent_path(), tmp.path() / "sessions");
  const RecordedSession s = ReadSession(dir);
  EXPECT_FALSE(s.cut_short);
  EXPECT_EQ(s.case_dir, tmp.path());
  EXPECT_EQ(s.header.frames, 5);
  ASSERT_EQ(s.frames.size(), 5u);
  for (int i = 0; i < 5; ++i) {
    const SessionFrame e = Frame(i);
    EXPECT_TRUE(s.frames[i].camera_from_reference.matrix() == e.camera_from_reference.matrix()) << i;  // bit for bit
    EXPECT_EQ(s.frames[i].shown, e.shown);
    EXPECT_EQ(s.frames[i].status, e.status);
    EXPECT_EQ(s.frames[i].reprojection_px, e.reprojection_px);
  }
  EXPECT_TRUE(s.SettingsAt(2).legend);
  EXPECT_FALSE(s.SettingsAt(3).legend);
  ASSERT_EQ(s.markers.size(), 1u);
  EXPECT_EQ(s.markers[0].frame, 4);
  EXPECT_EQ(s.markers[0].tumour, "T1");
  EXPECT_DOUBLE_EQ(s.markers[0].ring_distance_mm, 1.5);
  // A second session in the same second gets its own folder.
  SessionHeader again = h;
  again.started_utc = dir.filename().string();
  SessionRecorder r2(tmp.path(), again);
  EXPECT_NE(r2.dir(), dir);
}

TEST(Session, CutShortAndMalformed) {
  test::TempDir tmp;
  SessionHeader h;
  h.video = "v.avi";
  h.overlay = OverlaySettingsJson({});
  fs::path dir;
  {
    SessionRecorder r(tmp.path(), h);
    dir = r.dir();
    for (int i = 0; i < 3; ++i) r.AddFrame(Frame(i));
  }  // no Finish: as after a crash
  {
    std::ofstream(dir / "frames.csv", std::ios::app) << "3,0.2,0.03,track";  // half a row
  }
  const RecordedSession s = ReadSession(dir);
  EXPECT_TRUE(s.cut_short);
  EXPECT_EQ(s.frames.size(), 3u);
  ASSERT_FALSE(s.warnings.empty());
  {
    std::ofstream(dir / "frames.csv", std::ios::app) << "ing,1,2\n";
  }
  try {
    ReadSession(dir);
    FAIL() << "a malformed row was accepted";
  } catch (const base::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("frames.csv"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("line 5"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ReadSession(tmp.path() / "nothing"), base::IoError);
}

TEST(Session, FingerprintSeesOnePixel) {
  cv::Mat a(48, 64, CV_8UC3, cv::Scalar(10, 20, 30));
  cv::Mat b = a.clone();
  EXPECT_EQ(ImageFingerprint(a), ImageFingerprint(b));
  b.at<cv::Vec3b>(47, 63)[2] = 31;
  EXPECT_NE(ImageFingerprint(a), ImageFingerprint(b));
  EXPECT_NE(ImageFingerprint(a), ImageFingerprint(a(cv::Rect(0, 0, 32, 48)).clone()));
}

}  // namespace
}  // namespace resectar::track
