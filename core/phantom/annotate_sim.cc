#include "core/phantom/annotate_sim.h"

#include "core/base/option_set.h"

#include <algorithm>
#include <cmath>
#include <random>

#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/options.h"
#include "core/geometry/rasterizer.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"

namespace resectar::phantom {

namespace fs = std::filesystem;
using nlohmann::json;

void SimulateAnnotationOptions::Declare(base::OptionSet& set) {
  set.Seed("seed", seed, "random seed of the simulated operator");
  set.IntList("keyframes", keyframes, "frames to annotate, e.g. 0,30,60 (default: keyframes/keyframes.json)",
              base::AtLeast(0));
  set.Int("contour-keyframes", contour_keyframes, "", "keyframes that get strokes", {1, 64});
  set.Double("stroke-offset", stroke_offset_px, "px", "how far strokes stray from the silhouette", {0, 30});
  set.Int("init-pairs", init_pairs, "", "initialisation correspondences", {4, 50});
  set.Double("init-pixel-noise", init_pixel_noise_px, "px", "image error of each correspondence, per axis",
             base::AtLeast(0));
  set.Double("init-model-noise", init_model_noise_mm, "mm", "model error of each correspondence, per axis",
             base::AtLeast(0));
  set.Double("lasso-margin", lasso_margin_px, "px", "surroundings kept by the crop lasso", {0, 400});
}

bool SimulateAnnotationOptions::Check() const {
  RESECTAR_CHECK_OPTION(contour_keyframes >= 1 && contour_keyframes <= 64);
  RESECTAR_CHECK_OPTION(stroke_offset_px >= 0 && stroke_offset_px <= 30);
  RESECTAR_CHECK_OPTION(stroke_gap_fraction >= 0 && stroke_gap_fraction < 0.9);
  RESECTAR_CHECK_OPTION(init_pairs >= 4 && init_pairs <= 50);
  RESECTAR_CHECK_OPTION(init_pixel_noise_px >= 0 && init_model_noise_mm >= 0);
  RESECTAR_CHECK_OPTION(lasso_margin_px >= 0 && lasso_margin_px <= 400);
  return true;
}

namespace {

struct View {
  int frame = 0;
  Eigen::Isometry3d camera_from_scene;
  geometry::RenderBuffers buffers;
  cv::Mat mask;  // organ covered, CV_8U 0/255
};

// Whether a person sees the silhouette at pixel p: inside the image with a border, and inside
// the scope's circular field stop (the phantom's: radius 0.58 of the width).
bool Drawable(const cv::Point& p, int w, int h) {
  constexpr int kBorder = 12;
  if (p.x < kBorder || p.y < kBorder || p.x >= w - kBorder || p.y >= h - kBorder) return false;
  return std::hypot(p.x - 0.5 * w, p.y - 0.5 * h) < 0.58 * w - 20;
}

}  // namespace

SimulatedAnnotations SimulateAnnotations(const fs::path& case_dir, const SimulateAnnotationOptions& o) {
  base::CheckOptions(o, "annotate --simulate");
  const io::CaseManifest m = io::LoadCase(case_dir);
  if (m.ground_truth.empty()) {
    throw base::InputError((case_dir / "case.json").string() +
                           ": the case has no ground_truth; --simulate works on phantoms only");
  }
  std::vector<int> keyframes = o.keyframes;
  if (keyframes.empty()) {
    const io::AnnotationContext c = io::CaseAnnotationContext(case_dir);
    keyframes.assign(c.keyframes.begin(), c.keyframes.end());
  }
  if (keyframes.empty()) {
    throw base::InputError(case_dir.string() + ": no keyframes to annotate (run reconstruct, or name them with --keyframes)");
  }
  std::sort(keyframes.begin(), keyframes.end());
  keyframes.erase(std::unique(keyframes.begin(), keyframes.end()), keyframes.end());
  const fs::path gt = case_dir / m.ground_truth;
  const std::vector<io::PoseRow> poses = io::ReadPoseCsv(gt / "exploration_camera_from_scene.csv");
  for (int f : keyframes) {
    if (f < 0 || f >= static_cast<int>(poses.size())) {
      throw base::InputError("keyframe " + std::to_string(f) + " is not an exploration frame (the video has " +
                             std::to_string(poses.size()) + ")");
    }
  }
  const io::MeshFile organ_file = io::ReadMesh(gt / "organ.vtp");
  const geometry::TriMesh& organ = organ_file.mesh;
  const auto preop = organ_file.point_data.find("preop_position");
  if (preop == organ_file.point_data.end() || preop->second.cols() != 3) {
    throw base::FormatError((gt / "organ.vtp").string(), "has no 3-component point data 'preop_position' (a phantom of an older version?)");
  }
  const io::Calibration calibration = io::ReadCalibration(case_dir / m.calibration);
  const geometry::PinholeCamera cam = io::ToPinhole(calibration.left);
  const int w = cam.width, h = cam.height;
  // The reference keyframe: the one ports.json names when it is a keyframe (the ports enter the
  // reference frame through it), else the first.
  int reference = keyframes.front();
  if (!m.ports.empty() && fs::exists(case_dir / m.ports)) {
    const json ports = json::parse(base::ReadFileBytes(case_dir / m.ports), nullptr, false);
    if (ports.is_object() && ports.contains("frame") && ports["frame"].is_number_integer() &&
        std::binary_search(keyframes.begin(), keyframes.end(), ports["frame"].get<int>())) {
      reference = ports["frame"].get<int>();
    }
  }

  std::mt19937 rng(o.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  auto render = [&](int frame) {
    View v;
    v.frame = frame;
    v.camera_from_scene = poses[frame].camera_from_scene;
    geometry::RasterOptions ro;
    ro.cull_back_faces = true;
    geometry::Rasterize(organ, v.camera_from_scene, cam, &v.buffers, ro);
    v.mask = cv::Mat::zeros(h, w, CV_8U);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        if (v.buffers.covered(x, y)) v.mask.at<unsigned char>(y, x) = 255;
    return v;
  };

  SimulatedAnnotations out;
  // ---- Contour strokes: in the keyframes with the most drawable silhouette.
  std::vector<std::pair<int, int>> scored;  // (drawable silhouette pixels, frame)
  std::vector<std::vector<std::vector<cv::Point>>> contours_of(keyframes.size());
  for (std::size_t k = 0; k < keyframes.size(); ++k) {
    const View v = render(keyframes[k]);
    cv::Mat m8 = v.mask.clone();
    cv::findContours(m8, contours_of[k], cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
    int drawable = 0;
    for (const auto& c : contours_of[k])
      for (const auto& p : c) drawable += Drawable(p, w, h);
    scored.emplace_back(drawable, static_cast<int>(k));
  }
  std::sort(scored.begin(), scored.end(), [](auto& a, auto& b) { return a.first != b.first ? a.first > b.first : a.second < b.second; });
  const int n_contour = std::min<int>(o.contour_keyframes, static_cast<int>(scored.size()));
  std::vector<int> chosen;
  for (int i = 0; i < n_contour; ++i) {
    if (scored[i].first > 0) chosen.push_back(scored[i].second);
  }
  std::sort(chosen.begin(), chosen.end());
  int strokes_total = 0, stroke_points = 0;
  double drawn_px = 0, visible_px = 0;
  for (int k : chosen) {
    io::ContourKeyframe ck;
    ck.frame = keyframes[k];
    for (const auto& c : contours_of[k]) {
      const int n = static_cast<int>(c.size());
      if (n < 30) continue;
      // Runs of drawable pixels along the (closed) contour, starting just after an undrawable one.
      int start = 0;
      while (start < n && Drawable(c[start], w, h)) ++start;
      const bool all_drawable = start == n;
      if (all_drawable) start = static_cast<int>(uniform(rng) * n);
      int i = 0;
      while (i < n) {
        // Skip undrawable pixels.
        while (i < n && !Drawable(c[(start + i) % n], w, h)) ++i;
        int run_end = i;
        while (run_end < n && Drawable(c[(start + run_end) % n], w, h)) ++run_end;
        visible_px += run_end - i;
        // Within a run: strokes of 60-220 px with gaps, so that about gap_fraction is left out.
        int j = i;
        while (j < run_end) {
          const int len = 60 + static_cast<int>(uniform(rng) * 160);
          const int gap = static_cast<int>(len * o.stroke_gap_fraction / (1.0 - o.stroke_gap_fraction) * (0.5 + uniform(rng)));
          const int a = j, b = std::min(run_end, j + len);
          j = b + gap;
          if (b - a < 25) continue;
          // A person's stroke: a smooth offset along the normal plus a small tremor.
          const double amp = o.stroke_offset_px * (0.5 + uniform(rng)), phase = 2 * M_PI * uniform(rng);
          const double wavelength = 80.0 + 120.0 * uniform(rng);
          io::Polyline2d stroke;
          for (int s = a; s < b; s += 6) {
            const cv::Point p = c[(start + s) % n];
            const cv::Point p0 = c[(start + s + n - 3) % n], p1 = c[(start + s + 3) % n];
            Eigen::Vector2d t(p1.x - p0.x, p1.y - p0.y);
            if (t.norm() < 1e-9) continue;
            t.normalize();
            const Eigen::Vector2d normal(t.y(), -t.x());
            const double off = amp * std::sin(2 * M_PI * (s - a) / wavelength + phase) + 0.4 * o.stroke_offset_px * gauss(rng) * 0.5;
            Eigen::Vector2d q = Eigen::Vector2d(p.x, p.y) + off * normal;
            q.x() = std::clamp(q.x(), 0.0, w - 1.0);
            q.y() = std::clamp(q.y(), 0.0, h - 1.0);
            stroke.push_back(q);
          }
          if (stroke.size() < 2) continue;
          drawn_px += b - a;
          stroke_points += static_cast<int>(stroke.size());
          ++strokes_total;
          ck.strokes.push_back(std::move(stroke));
        }
        i = run_end;
      }
    }
    if (!ck.strokes.empty()) out.contours.keyframes.push_back(std::move(ck));
  }
  if (out.contours.keyframes.empty()) {
    throw base::InputError("no keyframe shows enough of the organ's silhouette to draw strokes on");
  }

  // ---- Initialisation pairs in the reference keyframe: visible, well-spread surface points.
  const View ref = render(reference);
  const Eigen::MatrixX3d normals = geometry::VertexNormals(organ);
  std::vector<int> candidates;
  std::vector<Eigen::Vector2d> pixel_of;
  for (Eigen::Index v = 0; v < organ.V.rows(); ++v) {
    const Eigen::Vector3d pc = ref.camera_from_scene * Eigen::Vector3d(organ.V.row(v).transpose());
    if (pc.z() <= 1.0) continue;
    const Eigen::Vector3d n = ref.camera_from_scene.linear() * normals.row(v).transpose();
    if (n.dot(-pc.normalized()) < 0.35) continue;  // facing the camera, not grazing
    const Eigen::Vector2d px = cam.Project(pc);
    const int x = static_cast<int>(std::lround(px.x())), y = static_cast<int>(std::lround(px.y()));
    if (!Drawable(cv::Point(x, y), w, h) || x < 30 || y < 30 || x >= w - 30 || y >= h - 30) continue;
    if (ref.buffers.depth[ref.buffers.index(x, y)] < pc.z() - 0.5) continue;  // hidden
    candidates.push_back(static_cast<int>(v));
    pixel_of.push_back(px);
  }
  if (static_cast<int>(candidates.size()) < o.init_pairs) {
    throw base::InputError("reference keyframe " + std::to_string(reference) + " shows too little of the organ for " +
                           std::to_string(o.init_pairs) + " initialisation points");
  }
  // Farthest-point sampling in the image, from a random start: spread like a person's picks.
  std::vector<int> picked = {static_cast<int>(uniform(rng) * candidates.size())};
  std::vector<double> dist(candidates.size(), 1e18);
  while (static_cast<int>(picked.size()) < o.init_pairs) {
    const Eigen::Vector2d last = pixel_of[picked.back()];
    for (std::size_t i = 0; i < candidates.size(); ++i) dist[i] = std::min(dist[i], (pixel_of[i] - last).norm());
    picked.push_back(static_cast<int>(std::max_element(dist.begin(), dist.end()) - dist.begin()));
  }
  out.init.frame = reference;
  for (int i : picked) {
    io::InitPair p;
    const int v = candidates[i];
    p.pixel = pixel_of[i] + o.init_pixel_noise_px * Eigen::Vector2d(gauss(rng), gauss(rng));
    p.pixel.x() = std::clamp(p.pixel.x(), 0.0, w - 1.0);
    p.pixel.y() = std::clamp(p.pixel.y(), 0.0, h - 1.0);
    p.model_mm = preop->second.row(v).transpose() + o.init_model_noise_mm * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng));
    p.label = "point " + std::to_string(out.init.pairs.size() + 1);
    out.init.pairs.push_back(p);
  }

  // ---- Crop lasso in the reference keyframe: the organ grown by the margin, drawn roughly.
  cv::Mat grown;
  const int r = static_cast<int>(std::lround(o.lasso_margin_px));
  if (r > 0) {
    cv::dilate(ref.mask, grown, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * r + 1, 2 * r + 1)));
  } else {
    grown = ref.mask.clone();
  }
  std::vector<std::vector<cv::Point>> outer;
  cv::findContours(grown, outer, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  if (outer.empty()) throw base::InputError("the organ is not in view in reference keyframe " + std::to_string(reference));
  const auto& biggest = *std::max_element(outer.begin(), outer.end(), [](auto& a, auto& b) { return cv::contourArea(a) < cv::contourArea(b); });
  std::vector<cv::Point> rough;
  cv::approxPolyDP(biggest, rough, 8.0, true);
  io::CropLasso lasso;
  lasso.frame = reference;
  for (const cv::Point& p : rough) {
    lasso.polygon.emplace_back(std::clamp(p.x + 4.0 * gauss(rng), 0.0, w - 1.0), std::clamp(p.y + 4.0 * gauss(rng), 0.0, h - 1.0));
  }
  if (io::PolygonSelfIntersects(lasso.polygon) || lasso.polygon.size() < 3) {
    std::vector<cv::Point> hull;
    cv::convexHull(biggest, hull);
    lasso.polygon.clear();
    for (const cv::Point& p : hull) lasso.polygon.emplace_back(p.x, p.y);
  }
  out.crop.lassos.push_back(std::move(lasso));

  out.metrics["keyframes_available"] = static_cast<int>(keyframes.size());
  out.metrics["contour_keyframes"] = static_cast<int>(out.contours.keyframes.size());
  out.metrics["strokes"] = strokes_total;
  out.metrics["stroke_points"] = stroke_points;
  out.metrics["silhouette_drawn_fraction"] = visible_px > 0 ? drawn_px / visible_px : 0.0;
  out.metrics["init_pairs"] = static_cast<int>(out.init.pairs.size());
  out.metrics["reference_keyframe"] = reference;
  out.metrics["lasso_vertices"] = static_cast<int>(out.crop.lassos[0].polygon.size());
  return out;
}

}  // namespace resectar::phantom
