// tracking/poses.csv as `track` writes it and `overlay`/`evaluate` read it: malformed rows are
// named by file and line.
#include "core/track/live.h"

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "tests/test_util.h"

namespace resectar::track {
namespace {

const char* kHeader =
    "frame,time_s,status,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz,inliers,reprojection_px,ransac_inliers,"
    "organ_inliers,matches,latency_ms\n";

TEST(TrackedPoses, ReadsRowsAndNamesBadLines) {
  const test::TempDir tmp;
  const auto path = tmp / "poses.csv";
  base::WriteFileAtomic(path, std::string(kHeader) +
                                  "0,0.000000,tracking,1,0,0,0,1,0,0,0,1,1.5,-2,80,412,0.8,120,300,500,9.1\n"
                                  "1,0.066667,lost,1,0,0,0,1,0,0,0,1,0,0,0,0,0,0,0,12,7.0\n");
  const std::vector<TrackedFrame> rows = ReadTrackedPoses(path);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].status, TrackStatus::kTracking);
  EXPECT_DOUBLE_EQ(rows[0].camera_from_reference.translation().z(), 80);
  EXPECT_EQ(rows[0].inliers, 412);
  EXPECT_EQ(rows[0].organ_inliers, 300);
  EXPECT_EQ(rows[1].status, TrackStatus::kLost);
  const auto message = [&](const std::string& row) {
    base::WriteFileAtomic(path, std::string(kHeader) + row);
    try {
      ReadTrackedPoses(path);
    } catch (const base::Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("0,0,tracking,2,0,0,0,1,0,0,0,1,0,0,0,1,1,1,1,1,1\n").find("line 2: the rotation"), std::string::npos);
  EXPECT_NE(message("0,0,maybe,1,0,0,0,1,0,0,0,1,0,0,0,1,1,1,1,1,1\n").find("unknown status"), std::string::npos);
  EXPECT_NE(message("0,0,tracking,1,0,0\n").find("columns"), std::string::npos);
  EXPECT_THROW(ReadTrackedPoses(tmp / "none.csv"), base::IoError);
}

}  // namespace
}  // namespace resectar::track
