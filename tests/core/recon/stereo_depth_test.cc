// The stereo depth module (issue 19 item 1) against rendered truth: a textured tissue sheet seen
// by a distorted stereo laparoscope (phantom/stereo_scene.h), and the pieces on their own.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/phantom/stereo_scene.h"
#include "core/recon/stereo_depth.h"

namespace resectar::recon {
namespace {

struct Errors {
  double median = 0, p95 = 0, valid = 0;
  long long n = 0;
};

// |z − z_true| over the raw pixels in `mask` that have both; valid = the fraction with a depth.
Errors DepthErrors(const cv::Mat& depth, const cv::Mat& truth, const cv::Mat& mask) {
  std::vector<double> e;
  long long asked = 0;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      if (!mask.empty() && !mask.at<unsigned char>(y, x)) continue;
      const float t = truth.at<float>(y, x);
      if (!(t > 0)) continue;
      ++asked;
      const float z = depth.at<float>(y, x);
      if (z > 0) e.push_back(std::abs(z - t));
    }
  Errors r;
  r.n = static_cast<long long>(e.size());
  r.valid = asked ? static_cast<double>(e.size()) / asked : 0.0;
  if (e.empty()) return r;
  std::sort(e.begin(), e.end());
  r.median = e[e.size() / 2];
  r.p95 = e[static_cast<std::size_t>(0.95 * (e.size() - 1))];
  return r;
}

// The central 60 % of the view: the region a surgeon would draw.
cv::Mat CentralMask(cv::Size size) {
  cv::Mat m = cv::Mat::zeros(size, CV_8U);
  cv::ellipse(m, cv::Point(size.width / 2, size.height / 2), cv::Size(size.width * 3 / 10, size.height * 3 / 10), 0, 0,
              360, cv::Scalar(255), cv::FILLED);
  return m;
}

TEST(StereoDepth, CensusRefinedIsWithinHalfAMillimetreAndFillsTheMask) {
  const phantom::StereoScene scene = phantom::RenderStereoScene({});
  const StereoRectifier rig(scene.calibration, scene.left.size(), 0);
  const cv::Mat mask = CentralMask(scene.left.size());
  StereoDepthOptions o;
  const StereoDepthResult census = ComputeStereoDepth(scene.left, scene.right, rig, mask, o);
  const Errors ec = DepthErrors(census.depth, scene.depth, mask);
  o.refine = false;
  const Errors raw = DepthErrors(ComputeStereoDepth(scene.left, scene.right, rig, mask, o).depth, scene.depth, mask);
  o.matcher = StereoMatcher::kSgbm;
  const Errors sgbm = DepthErrors(ComputeStereoDepth(scene.left, scene.right, rig, mask, o).depth, scene.depth, mask);
  std::cout << "[stereo scene 640x360] census+refine median " << ec.median << " p95 " << ec.p95 << " valid " << ec.valid
            << " | census raw median " << raw.median << " p95 " << raw.p95 << " valid " << raw.valid << " | sgbm median "
            << sgbm.median << " p95 " << sgbm.p95 << " valid " << sgbm.valid << " | highlights "
            << census.highlight_pixels << " ms match " << census.ms_match << " refine " << census.ms_refine << "\n";
  // Issue 19's targets: median ≤ 0.5 mm, ≥ 98 % valid inside the mask after refinement.
  EXPECT_LE(ec.median, 0.5);
  EXPECT_GE(ec.valid, 0.98);
  EXPECT_NEAR(census.valid_fraction(), ec.valid, 0.01);
  EXPECT_EQ(census.cloud.size(), census.valid_pixels);
}
}  // namespace
}  // namespace resectar::recon
