// The thin-plate spline against OpenCV's ThinPlateSplineShapeTransformer, and ESM's convergence
// basin (seed 001 §2.3) on a textured image warped by a known smooth deformation: control points
// perturbed by σ = 1–10 px, gain/gamma changes with SCV against plain SSD, a region tracked
// through a sequence with an instrument crossing it and a blackout.
#include "core/track/roi_tracker.h"
#include "core/track/stereo_roi.h"

#include <cmath>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/shape.hpp>

namespace resectar::track {
namespace {

// Tissue-like texture: blobs at two scales plus vessels, grey 40–220.
cv::Mat Texture(int w, int h, unsigned seed) {
  cv::RNG rng(seed);
  cv::Mat a(h, w, CV_32F), b(h, w, CV_32F);
  rng.fill(a, cv::RNG::NORMAL, 0, 1);
  rng.fill(b, cv::RNG::NORMAL, 0, 1);
  cv::GaussianBlur(a, a, cv::Size(), 1.5);
  cv::GaussianBlur(b, b, cv::Size(), 7.0);
  cv::Mat t = a * 40.0 + b * 40.0 + 130.0;
  for (int i = 0; i < 12; ++i) {
    cv::Point p0(rng.uniform(0, w), rng.uniform(0, h)), p1(rng.uniform(0, w), rng.uniform(0, h));
    cv::line(t, p0, p1, cv::Scalar(70), rng.uniform(1, 4), cv::LINE_AA);
  }
  cv::GaussianBlur(t, t, cv::Size(), 0.8);
  cv::Mat out;
  t.convertTo(out, CV_8U);
  return out;
}

// A smooth forward deformation of the plane: affine + a Gaussian bump [px].
struct Deformation {
  double a11 = 1, a12 = 0, a21 = 0, a22 = 1, tx = 0, ty = 0;
  Eigen::Vector2d bump_center{320, 180};
  Eigen::Vector2d bump{0, 0};
  double bump_sigma = 40;
  Eigen::Vector2d operator()(const Eigen::Vector2d& x) const {
    const double g = std::exp(-(x - bump_center).squaredNorm() / (2 * bump_sigma * bump_sigma));
    return Eigen::Vector2d(a11 * x.x() + a12 * x.y() + tx, a21 * x.x() + a22 * x.y() + ty) + g * bump;
  }
};

// The image of `ref` under the forward deformation f (the inverse found by fixed point per pixel),
// then grey' = 255·gain·(grey/255)^gamma, plus noise.
cv::Mat Deform(const cv::Mat& ref, const Deformation& f, double gain = 1.0, double gamma = 1.0, double noise = 1.0,
               unsigned seed = 3) {
  cv::Mat mx(ref.size(), CV_32F), my(ref.size(), CV_32F);
  for (int y = 0; y < ref.rows; ++y)
    for (int x = 0; x < ref.cols; ++x) {
      const Eigen::Vector2d p(x, y);
      Eigen::Vector2d q = p;
      for (int k = 0; k < 12; ++k) q -= f(q) - p;
      mx.at<float>(y, x) = static_cast<float>(q.x());
      my.at<float>(y, x) = static_cast<float>(q.y());
    }
  cv::Mat warped, f32;
  cv::remap(ref, warped, mx, my, cv::INTER_CUBIC, cv::BORDER_REFLECT);
  warped.convertTo(f32, CV_32F, 1.0 / 255.0);
  cv::pow(f32, gamma, f32);
  f32 *= 255.0 * gain;
  cv::Mat n(ref.size(), CV_32F);
  cv::RNG(seed).fill(n, cv::RNG::NORMAL, 0, noise);
  f32 += n;
  cv::Mat out;
  f32.convertTo(out, CV_8U);
  return out;
}

// The RMS over a 9×9 grid of the region's points of the warp's error against the truth [px]:
// what a user sees (the warped grid on the tissue), and defined whether or not the TPS of a few
// control points can represent the deformation exactly.
double RegionError(const RoiTracker& tracker, const Eigen::MatrixX2d& h, const Deformation& f) {
  const std::vector<Eigen::Vector2d>& c = tracker.spline().control();
  Eigen::Vector2d lo = c[0], hi = c[0];
  for (const auto& p : c) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const Eigen::Vector2d mid = 0.5 * (lo + hi);
  const double half = 0.5 * tracker.options().size;
  double s = 0;
  for (int j = 0; j < 9; ++j)
    for (int i = 0; i < 9; ++i) {
      const Eigen::Vector2d x = mid + Eigen::Vector2d((i - 4) / 4.0 * half * 0.95, (j - 4) / 4.0 * half * 0.95);
      s += (tracker.spline().Warp(x, h) - f(x)).squaredNorm();
    }
  return std::sqrt(s / 81.0);
}

TEST(ThinPlateSpline, MatchesOpenCvShapeTransformer) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 160), d(-12, 12);
  for (int n : {4, 9, 16}) {
    std::vector<Eigen::Vector2d> c;
    std::vector<cv::Point2f> src, dst;
    Eigen::MatrixX2d h(n, 2);
    for (int i = 0; i < n; ++i) {
      c.emplace_back(u(rng), u(rng));
      h.row(i) << c[i].x() + 20 + d(rng), c[i].y() - 5 + d(rng);
      src.emplace_back(static_cast<float>(c[i].x()), static_cast<float>(c[i].y()));
      dst.emplace_back(static_cast<float>(h(i, 0)), static_cast<float>(h(i, 1)));
    }
    const ThinPlateSpline tps(c);
    auto tr = cv::createThinPlateSplineShapeTransformer(0.0);
    std::vector<cv::DMatch> matches;
    for (int i = 0; i < n; ++i) matches.emplace_back(i, i, 0.0f);
    // applyTransformation maps the transforming shape's plane onto the target's (warpImage goes the
    // other way).
    tr->estimateTransformation(cv::Mat(src).reshape(2, 1), cv::Mat(dst).reshape(2, 1), matches);
    std::vector<cv::Point2f> probe;
    for (int k = 0; k < 200; ++k) probe.emplace_back(static_cast<float>(u(rng)), static_cast<float>(u(rng)));
    cv::Mat out;
    tr->applyTransformation(cv::Mat(probe).reshape(2, 1), out);
    double worst = 0;
    for (int k = 0; k < 200; ++k) {
      const Eigen::Vector2d ours = tps.Warp(Eigen::Vector2d(probe[k].x, probe[k].y), h);
      const cv::Point2f theirs = out.at<cv::Point2f>(0, k);
      worst = std::max(worst, (ours - Eigen::Vector2d(theirs.x, theirs.y)).norm());
    }
    std::printf("TPS n=%d: worst difference to OpenCV over 200 points %.2e px\n", n, worst);
    EXPECT_LT(worst, 1e-2) << n << " control points";  // OpenCV solves in float: 2e-4–8e-3 px
    // Interpolation and the affine part.
    for (int i = 0; i < n; ++i) EXPECT_LT((tps.Warp(c[i], h) - h.row(i).transpose()).norm(), 1e-9);
  }
}

TEST(ThinPlateSpline, ReproducesAffineMapsWithZeroBendingEnergy) {
  const std::vector<Eigen::Vector2d> c = GridControlPoints({100, 100}, 80, 9);
  const ThinPlateSpline tps(c);
  Eigen::MatrixX2d h(9, 2);
  for (int i = 0; i < 9; ++i) h.row(i) << 1.1 * c[i].x() - 0.2 * c[i].y() + 5, 0.1 * c[i].x() + 0.9 * c[i].y() - 3;
  EXPECT_NEAR(tps.BendingEnergy(h), 0.0, 1e-9);
  EXPECT_NEAR(NonAffineRms(c, h), 0.0, 1e-9);
  const Eigen::Vector2d x(83.5, 121.25);
  EXPECT_NEAR(tps.Warp(x, h).x(), 1.1 * x.x() - 0.2 * x.y() + 5, 1e-9);
  EXPECT_NEAR(tps.Warp(x, h).y(), 0.1 * x.x() + 0.9 * x.y() - 3, 1e-9);
  // The basis gradient against central differences.
  Eigen::RowVectorXd bx, by;
  tps.BasisGradient(x, &bx, &by);
  const double e = 1e-5;
  EXPECT_LT((bx - (tps.Basis(x + Eigen::Vector2d(e, 0)) - tps.Basis(x - Eigen::Vector2d(e, 0))) / (2 * e)).norm(), 1e-6);
  EXPECT_LT((by - (tps.Basis(x + Eigen::Vector2d(0, e)) - tps.Basis(x - Eigen::Vector2d(0, e))) / (2 * e)).norm(), 1e-6);
  h(4, 0) += 3.0;  // the centre point moves alone: bending
  EXPECT_GT(tps.BendingEnergy(h), 1e-4);
  EXPECT_GT(NonAffineRms(c, h), 0.5);
  EXPECT_THROW(ThinPlateSpline({{0, 0}, {1, 1}, {2, 2}, {3, 3}}), std::invalid_argument);
}

struct Basin {
  int trials = 0, ok = 0;
  double median_error = 0;
};

// ESM from the truth perturbed by N(0, σ²) per coordinate; success = every control point within
// 0.5 px of the truth.
Basin RunBasin(const cv::Mat& ref, const cv::Mat& cur, const Deformation& f, const Eigen::Vector2d& center,
               RoiTrackerOptions o, double sigma, int trials, unsigned seed) {
  o.redetect = false;
  const RoiTracker tracker(ref, center, o);
  std::vector<Eigen::Vector2d> truth;  // the control points' true images
  for (int i = 0; i < tracker.h_ref().rows(); ++i) truth.push_back(f(tracker.h_ref().row(i).transpose()));
  std::mt19937 rng(seed);
  std::normal_distribution<double> nd(0, sigma);
  Basin b;
  std::vector<double> errs;
  for (int t = 0; t < trials; ++t) {
    Eigen::MatrixX2d h0(truth.size(), 2);
    for (size_t i = 0; i < truth.size(); ++i) h0.row(i) << truth[i].x() + nd(rng), truth[i].y() + nd(rng);
    const RoiFrame fr = tracker.Align(cur, h0);
    const double e = RegionError(tracker, fr.h, f);
    errs.push_back(e);
    ++b.trials;
    if (e < 0.5) ++b.ok;
  }
  std::sort(errs.begin(), errs.end());
  b.median_error = errs[errs.size() / 2];
  return b;
}

TEST(RoiTracker, ConvergenceBasinUnderControlPointPerturbation) {
  const cv::Mat ref = Texture(640, 360, 11);
  // An affine motion (which 4 control points represent exactly) for the seed's default region,
  // and the same with a 4 px bump of σ 35 px for the 168 px region with 16 control points.
  Deformation f;
  f.a11 = 1.04, f.a12 = 0.05, f.a21 = -0.03, f.a22 = 0.97, f.tx = 6, f.ty = -4;
  f.bump_center = {300, 170}, f.bump_sigma = 35;
  Deformation fb = f;
  fb.bump = {3.0, -2.5};
  const cv::Mat cur = Deform(ref, f), curb = Deform(ref, fb);
  // The ESM core: no shading normalisation (its effect is measured on the sequences below and
  // on the stereo phantom's live video).
  RoiTrackerOptions small, big;
  small.shading_sigma = big.shading_sigma = 0.0;
  big.size = 168;
  big.control_points = 16;
  std::printf("σ [px] | 80 px, 4 cp, affine: converged, median region RMS | 168 px, 16 cp, bump\n");
  for (double sigma : {1.0, 2.0, 5.0, 10.0}) {
    const Basin a = RunBasin(ref, cur, f, {300, 170}, small, sigma, 20, 5);
    const Basin b = RunBasin(ref, curb, fb, {300, 170}, big, sigma, 20, 6);
    std::printf("%5.0f | %2d/%2d  %.3f px | %2d/%2d  %.3f px\n", sigma, a.ok, a.trials, a.median_error, b.ok, b.trials,
                b.median_error);
    if (sigma <= 5.0) {
      EXPECT_GE(a.ok, 19) << "80 px / 4 cp at σ " << sigma;
      EXPECT_GE(b.ok, 19) << "168 px / 16 cp at σ " << sigma;
    } else {
      EXPECT_GE(a.ok, 16) << "80 px / 4 cp at σ " << sigma;
    }
    EXPECT_LT(a.median_error, 0.1) << "σ " << sigma;
    EXPECT_LT(b.median_error, 0.35) << "σ " << sigma;
  }
}

TEST(RoiTracker, ScvHoldsUnderGainAndGammaWhereSsdFails) {
  const cv::Mat ref = Texture(640, 360, 12);
  Deformation f;
  f.a11 = 0.98, f.a12 = -0.04, f.a21 = 0.04, f.a22 = 0.98, f.tx = -5, f.ty = 3;
  f.bump_center = {330, 190};
  std::printf("gain gamma | reverse SCV (default) | SCV (seed eq. 2.6) | SSD: converged, median region RMS (σ 3 px)\n");
  int scv_total = 0, ssd_total = 0, trials_total = 0;
  for (auto [gain, gamma] : {std::pair{1.0, 1.0}, {1.3, 1.0}, {0.7, 1.0}, {1.0, 0.7}, {1.2, 1.4}}) {
    const cv::Mat cur = Deform(ref, f, gain, gamma);
    RoiTrackerOptions rscv, scv, ssd;  // the similarities alone: the shading normalisation off
    rscv.shading_sigma = scv.shading_sigma = ssd.shading_sigma = 0.0;
    rscv.similarity = RoiTrackerOptions::Similarity::kReverseScv;
    ssd.similarity = RoiTrackerOptions::Similarity::kSsd;
    const Basin a = RunBasin(ref, cur, f, {330, 190}, rscv, 3.0, 15, 9);
    const Basin c = RunBasin(ref, cur, f, {330, 190}, scv, 3.0, 15, 9);
    const Basin b = RunBasin(ref, cur, f, {330, 190}, ssd, 3.0, 15, 9);
    std::printf("%.1f  %.1f | %2d/%2d %.3f px | %2d/%2d %.3f px | %2d/%2d %.3f px\n", gain, gamma, a.ok, a.trials,
                a.median_error, c.ok, c.trials, c.median_error, b.ok, b.trials, b.median_error);
    EXPECT_GE(a.ok, 14) << "reverse SCV at gain " << gain << " gamma " << gamma;
    EXPECT_GE(c.ok, 14) << "SCV at gain " << gain << " gamma " << gamma;
    scv_total += c.ok, ssd_total += b.ok, trials_total += a.trials;
  }
  EXPECT_GT(scv_total, ssd_total + trials_total / 5) << "SCV must hold where SSD loses the region";
}

struct SequenceResult {
  int tracked = 0, recovered = 0, lost_in_blackout = 0, lost_in_occlusion = 0;
  RoiStatus after_blackout = RoiStatus::kLost;
  double worst = 0;
};

// 60 frames of affine motion (up to 6 px per frame) with lighting drift, an instrument shaft
// across a third of the region in frames 20–25 and a blackout in 38–41.
SequenceResult RunSequence(RoiTrackerOptions::Similarity similarity, double shading_sigma) {
  const cv::Mat ref = Texture(640, 360, 13);
  const Eigen::Vector2d center(320, 180);
  RoiTrackerOptions o;
  o.similarity = similarity;
  o.shading_sigma = shading_sigma;
  RoiTracker tracker(ref, center, o);
  SequenceResult res;
  for (int k = 1; k <= 60; ++k) {
    const double t = k / 60.0;
    Deformation f;
    f.tx = 40 * std::sin(2 * M_PI * t), f.ty = 15 * std::sin(4 * M_PI * t);  // up to 6 px per frame
    f.a11 = 1 + 0.06 * std::sin(2 * M_PI * t), f.a22 = 1 - 0.04 * std::sin(2 * M_PI * t);
    f.a12 = 0.03 * std::sin(4 * M_PI * t);
    cv::Mat cur = Deform(ref, f, 1.0 + 0.15 * std::sin(2 * M_PI * t), 1.0, 1.5, k);
    const Eigen::Vector2d at = f(center);
    if (k >= 20 && k < 26) {  // an instrument shaft across a third of the region
      cv::line(cur, cv::Point(static_cast<int>(at.x()) - 200, static_cast<int>(at.y()) - 30 + 4 * (k - 20)),
               cv::Point(static_cast<int>(at.x()) + 200, static_cast<int>(at.y()) + 10 + 4 * (k - 20)),
               cv::Scalar(35), 26);
    }
    const bool blackout = k >= 38 && k < 42;  // the lens is being cleaned
    if (blackout) cur.setTo(cv::Scalar(4));
    const RoiFrame fr = tracker.Track(cur);
    if (blackout) {
      if (fr.status == RoiStatus::kLost) ++res.lost_in_blackout;
      continue;
    }
    if (k == 42) res.after_blackout = fr.status;
    if (fr.status == RoiStatus::kLost) {
      if (k >= 20 && k < 26) ++res.lost_in_occlusion;
      continue;
    }
    fr.status == RoiStatus::kTracked ? ++res.tracked : ++res.recovered;
    res.worst = std::max(res.worst, RegionError(tracker, fr.h, f));
  }
  return res;
}

TEST(RoiTracker, TracksASequenceThroughAnOcclusionAndABlackout) {
  using S = RoiTrackerOptions::Similarity;
  const double kDefaultShading = RoiTrackerOptions().shading_sigma;
  for (double shading : {kDefaultShading, 0.0}) {
    for (S sim : {S::kReverseScv, S::kScv, S::kSsd}) {
      const SequenceResult r = RunSequence(sim, shading);
      std::printf("%-11s shading σ %4.1f: %d tracked, %d recovered of 56 visible frames, %d/6 lost under the instrument, "
                  "%d/4 blackout frames lost, worst %.3f px\n",
                  ToString(sim), shading, r.tracked, r.recovered, r.lost_in_occlusion, r.lost_in_blackout, r.worst);
      EXPECT_EQ(r.lost_in_blackout, 4) << "a black frame must not count as tracked";
      if (sim == S::kSsd) continue;  // SSD without the normalisation loses the region to the lighting drift
      EXPECT_NE(r.after_blackout, RoiStatus::kLost) << "the first frame after the blackout is found again";
      if (sim != S::kReverseScv) continue;
      EXPECT_LT(r.worst, 1.0) << "a frame reported tracked is where the truth is";
      // The default (shading divided out) gives the frames under the instrument up as lost and
      // finds the region again after it; without the normalisation the reverse SCV holds through.
      EXPECT_GE(r.tracked + r.recovered, shading > 0 ? 50 : 55);
    }
  }
}

double StereoAlarmDefault() { return StereoRoiOptions().alarm_non_affine; }

// The deformation alarm's measure: the warp's non-affine part (NonAffineRms of the control
// points / region side) stays near zero under affine motion and grows with a bump under the
// region. With 9 control points (the centre one sees the bump); with 4 corner-ish ones a bump
// inside the grid has no non-affine degree of freedom to show in (reported, not asserted).
TEST(RoiTracker, NonAffinePartGrowsWithDeformationOnly) {
  const cv::Mat ref = Texture(640, 360, 14);
  const Eigen::Vector2d center(320, 180);
  for (int cps : {9, 4}) {
    RoiTrackerOptions o;
    o.control_points = cps;
    RoiTracker tracker(ref, center, o);
    double affine_max = 0, bump_at_10 = 0;
    for (int k = 1; k <= 30; ++k) {
      Deformation f;
      f.tx = 0.4 * k, f.ty = -0.2 * k, f.a11 = 1 + 0.002 * k, f.a12 = 0.001 * k;
      f.bump_center = center, f.bump_sigma = 25;
      const bool bending = k > 15;
      // Up to 10 px under the centre: some 1.5 mm at 80 mm, the ring error the guidance allows.
      if (bending) f.bump = Eigen::Vector2d(0, (k - 15) * 10.0 / 15.0);
      const RoiFrame fr = tracker.Track(Deform(ref, f, 1.0, 1.0, 1.0, k));
      ASSERT_NE(fr.status, RoiStatus::kLost) << cps << " control points, frame " << k;
      const double part = fr.non_affine_px / o.size;
      if (!bending) affine_max = std::max(affine_max, part);
      if (k == 30) bump_at_10 = part;
    }
    const double alarm = StereoAlarmDefault();
    std::printf("%d control points: non-affine part under affine motion ≤ %.4f, with a 10 px bump %.4f (alarm at %.3f)\n",
                cps, affine_max, bump_at_10, alarm);
    if (cps == 9) {
      EXPECT_LT(affine_max, 0.005);
      EXPECT_GT(bump_at_10, alarm) << "the alarm must sound for a 10 px bump under an 80 px region";
    }
  }
}

}  // namespace
}  // namespace resectar::track
