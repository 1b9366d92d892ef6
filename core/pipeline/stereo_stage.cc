#include "core/pipeline/stereo_stage.h"

#include <cstdio>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/calibration.h"
#include "core/io/image_io.h"
#include "core/io/point_cloud.h"
#include "core/pipeline/stages.h"

namespace resectar::pipeline {
namespace {

std::string Fmt(const char* f, double a, double b = 0, double c = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, f, a, b, c);
  return buf;
}

cv::Mat ReadImage(const std::string& p, int flags, const char* what) {
  std::error_code ec;
  if (!fs::exists(p, ec)) throw base::IoError(p, std::string("no such file (") + what + ")");
  cv::Mat img = cv::imread(p, flags);
  if (img.empty()) throw base::FormatError(p, std::string("cannot be decoded as an image (") + what + ")");
  if (img.depth() != CV_8U) throw base::FormatError(p, std::string("is not an 8-bit image (") + what + ")");
  return img;
}

// Depth as a person reads it: turbo from near (red) to far (blue) over the 2–98 % range, black
// where none.
cv::Mat DepthPreview(const cv::Mat& depth) {
  std::vector<float> z;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x)
      if (depth.at<float>(y, x) > 0) z.push_back(depth.at<float>(y, x));
  cv::Mat out = cv::Mat::zeros(depth.size(), CV_8UC3);
  if (z.empty()) return out;
  std::sort(z.begin(), z.end());
  const float lo = z[z.size() / 50], hi = std::max(lo + 1e-3f, z[z.size() * 49 / 50]);
  cv::Mat grey(depth.size(), CV_8U, cv::Scalar(0));
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      const float v = depth.at<float>(y, x);
      if (v > 0) grey.at<unsigned char>(y, x) = cv::saturate_cast<unsigned char>(255.0 * (hi - v) / (hi - lo));
    }
  cv::applyColorMap(grey, out, cv::COLORMAP_TURBO);
  out.setTo(cv::Scalar::all(0), depth <= 0);
  return out;
}

}  // namespace

void StereoOptions::Declare(base::OptionSet& set) {
  set.Path("left", left, "the left image", true);
  set.Path("right", right, "the right image", true);
  set.Path("calibration", calibration, "the stereo camera.yml (calibrate --import converts other layouts)", true);
  set.Path("out", out, "the point cloud to write (.ply); depth.tiff and depth.png go beside it", true);
  set.Path("mask", mask, "where to reconstruct: an image of the left view's raw pixels, non-zero = here");
  set.Enum("matcher", matcher, {{recon::StereoMatcher::kCensus, "census"}, {recon::StereoMatcher::kSgbm, "sgbm"}},
           "census: modified census block matching (seed 000); sgbm: OpenCV's semi-global matching");
  set.NoFlag("refine", refine, "the EnViSoRS refinement: superpixel planes fill the holes, Gauss-Seidel smooths");
  set.Int("height", height, "px", "match at this image height (seed 000 §2.3: 288, the default); 0 = the images' own", base::Range{0, 8192});
  set.String("z-range", z_range, "MIN,MAX depth range in mm: the disparity search range");
  set.Flag("force", force, "replace existing outputs");
}

bool StereoOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(height == 0 || height >= 32, "--height: 0 (the images' own) or at least 32 px");
  double a = 0, b = 0;
  char extra = 0;
  RESECTAR_CHECK_OPTION_MSG(std::sscanf(z_range.c_str(), "%lf,%lf%c", &a, &b, &extra) == 2 && a > 0 && b > a,
                            "--z-range: MIN,MAX in mm with 0 < MIN < MAX, e.g. 15,250");
  return true;
}

StageResult RunStereo(const StereoOptions& options, const base::ProgressCallback& progress,
                      const base::CancellationToken& cancel) {
  StageSpec spec{"stereo", {}, {}};
  spec.needs_case = false;
  const fs::path out_path = options.out.empty() ? fs::path() : fs::absolute(options.out);
  const fs::path out_dir = out_path.empty() ? fs::current_path() : out_path.parent_path();
  return RunDeclaredStage(spec, options, out_dir, progress, cancel, [&](const OpenedCase&, const base::Progress& p) {
    if (base::LowerExtension(out_path) != "ply") throw base::InputError("--out " + options.out + ": write a .ply point cloud");
    const fs::path depth_path = out_dir / "depth.tiff", preview_path = out_dir / "depth.png";
    std::error_code ec;
    for (const fs::path& f : {out_path, depth_path, preview_path})
      if (fs::exists(f, ec) && !options.force) throw base::InputError(f.string() + ": exists; give --force to replace it");
    p.Report(0.0, "reading the pair");
    const cv::Mat left = ReadImage(options.left, cv::IMREAD_COLOR, "left image");
    const cv::Mat right = ReadImage(options.right, cv::IMREAD_COLOR, "right image");
    if (left.size() != right.size()) {
      throw base::InputError(options.left + " is " + std::to_string(left.cols) + "x" + std::to_string(left.rows) + " but " +
                             options.right + " is " + std::to_string(right.cols) + "x" + std::to_string(right.rows));
    }
    cv::Mat mask;
    if (!options.mask.empty()) {
      mask = ReadImage(options.mask, cv::IMREAD_GRAYSCALE, "mask");
      if (mask.size() != left.size()) {
        throw base::InputError(options.mask + ": the mask is " + std::to_string(mask.cols) + "x" + std::to_string(mask.rows) +
                               " but the left image is " + std::to_string(left.cols) + "x" + std::to_string(left.rows));
      }
      mask = mask > 0;
      if (cv::countNonZero(mask) == 0) throw base::InputError(options.mask + ": the mask is empty (no non-zero pixel)");
    }
    const io::Calibration calibration = io::ReadCalibration(options.calibration);
    recon::StereoDepthOptions so;
    so.matcher = options.matcher;
    so.refine = options.refine;
    so.height = options.height;
    std::sscanf(options.z_range.c_str(), "%lf,%lf", &so.z_min_mm, &so.z_max_mm);
    p.Report(0.1, "rectifying");
    std::unique_ptr<recon::StereoRectifier> rig;
    try {
      rig = std::make_unique<recon::StereoRectifier>(calibration, left.size(), options.height);
    } catch (const base::InputError& e) {
      throw base::InputError(options.calibration + ": " + e.what());
    }
    p.ThrowIfCancelled();
    p.Report(0.2, std::string("matching (") + recon::ToString(so.matcher) + (so.refine ? ", refined)" : ")"));
    const recon::StereoDepthResult r = recon::ComputeStereoDepth(left, right, *rig, mask, so);
    if (r.valid_pixels == 0) {
      throw base::InputError(options.left + ": no pixel has a depth (" + std::to_string(r.d_min) + "–" +
                             std::to_string(r.d_max) + " px disparities searched for " + options.z_range +
                             " mm): check the calibration, the eyes' order and --z-range");
    }
    p.ThrowIfCancelled();
    p.Report(0.9, "writing");
    io::WritePointCloud(out_path, r.cloud);
    io::WriteImageAtomic(depth_path, r.depth);
    io::WriteImageAtomic(preview_path, DepthPreview(r.depth));
    StageOutcome out;
    out.inputs = {fs::absolute(options.left).string(), fs::absolute(options.right).string(),
                  fs::absolute(options.calibration).string()};
    if (!options.mask.empty()) out.inputs.push_back(fs::absolute(options.mask).string());
    out.outputs = {out_path.filename().string(), depth_path.filename().string(), preview_path.filename().string()};
    std::vector<float> zs;
    for (int i = 0; i < r.cloud.size(); ++i) zs.push_back(static_cast<float>(r.cloud.points(i, 2)));
    std::sort(zs.begin(), zs.end());
    out.metrics = {{"matcher", recon::ToString(so.matcher)},
                   {"refine", so.refine},
                   {"matching_size", {rig->rect_size().width, rig->rect_size().height}},
                   {"baseline_mm", rig->baseline_mm()},
                   {"disparity_range_px", {r.d_min, r.d_max}},
                   {"mask_pixels", r.mask_pixels},
                   {"valid_pixels", r.valid_pixels},
                   {"valid_fraction", r.valid_fraction()},
                   {"valid_fraction_before_refinement", r.valid_fraction_before_refinement},
                   {"highlight_pixels", r.highlight_pixels},
                   {"points", r.cloud.size()},
                   {"depth_median_mm", zs[zs.size() / 2]},
                   {"ms", {{"rectify", r.ms_rectify}, {"match", r.ms_match}, {"refine", r.ms_refine}, {"output", r.ms_output}}}};
    out.summary.push_back(Fmt("%.1f %% of the ", 100.0 * r.valid_fraction()) +
                          (mask.empty() ? "image's" : "mask's") + " pixels have a depth" +
                          Fmt(" (%.1f %% matched before refinement)", 100.0 * r.valid_fraction_before_refinement));
    out.summary.push_back(std::to_string(r.cloud.size()) + " points, median depth " + Fmt("%.1f mm", zs[zs.size() / 2]) +
                          ", " + std::to_string(r.highlight_pixels) + " highlight pixels masked");
    out.summary.push_back(Fmt("matched at %.0fx%.0f", rig->rect_size().width, rig->rect_size().height) +
                          Fmt(" in %.0f ms (refinement %.0f ms)", r.ms_match, r.ms_refine));
    out.message = Fmt("%.1f %% valid", 100.0 * r.valid_fraction());
    return out;
  });
}

}  // namespace resectar::pipeline
