#include "core/pipeline/calibrate_stage.h"

#include <algorithm>
#include <cctype>
#include <map>
#include <set>
#include <cmath>
#include <cstdio>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/calib/calibrate.h"
#include "core/calib/handeye.h"
#include "core/calib/image_set.h"
#include "core/calib/import.h"
#include "core/io/image_io.h"
#include "core/io/video.h"
#include "core/pipeline/stages.h"

namespace resectar::pipeline {
namespace {

using nlohmann::json;

cv::Size ParseImageSize(const std::string& text) {
  int w = 0, h = 0;
  char extra = 0;
  if (std::sscanf(text.c_str(), "%dx%d%c", &w, &h, &extra) != 2 || w <= 0 || h <= 0 || w > 100000 || h > 100000) {
    throw base::InputError("--image-size " + text + ": expected WIDTHxHEIGHT in pixels, e.g. 1920x1080");
  }
  return {w, h};
}

cv::Mat ReadImage(const fs::path& p) {
  cv::Mat img = cv::imread(p.string(), cv::IMREAD_COLOR);
  if (img.empty()) throw base::FormatError(p.string(), "cannot be decoded as an image");
  return img;
}

// A view as the stage keeps it: its name(s) and detection(s).
struct ViewRecord {
  std::string name, right_name;
  calib::Detection left, right;
};

// The variance of the Laplacian on a 640-wide copy: the usual focus measure.
double Sharpness(const cv::Mat& bgr) {
  cv::Mat grey, small, lap;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  const double s = 640.0 / std::max(1, grey.cols);
  cv::resize(grey, small, cv::Size(), s, s, cv::INTER_AREA);
  cv::Laplacian(small, lap, CV_64F);
  cv::Scalar mean, dev;
  cv::meanStdDev(lap, mean, dev);
  return dev[0] * dev[0];
}

// A view's place in "pose space" for the video picker: where the board is, how big, and how it
// is foreshortened (the local affine map of board → image at the board's centre).
std::vector<double> PoseFeature(const calib::Pattern& pattern, const calib::Detection& d, cv::Size size) {
  cv::Point2f centre(0, 0);
  for (const auto& p : d.pixels) centre += p;
  centre *= 1.0f / d.pixels.size();
  std::vector<cv::Point> pts;
  for (const auto& p : d.pixels) pts.push_back(p);
  std::vector<cv::Point> hull;
  cv::convexHull(pts, hull);
  const double area = cv::contourArea(hull) / (double(size.width) * size.height);
  // Least-squares affine from board (mm) to pixels over the detection.
  std::vector<cv::Point2f> board;
  for (int id : d.ids) {
    const cv::Point3f o = pattern.ObjectPoint(id);
    board.push_back({o.x, o.y});
  }
  const cv::Mat A = cv::estimateAffine2D(board, d.pixels);
  double aniso = 0.0, angle = 0.0;
  if (!A.empty()) {
    cv::Mat w, u, vt;
    cv::SVD::compute(A(cv::Rect(0, 0, 2, 2)), w, u, vt);
    aniso = std::log(std::max(1e-9, w.at<double>(0)) / std::max(1e-9, w.at<double>(1)));
    angle = std::atan2(u.at<double>(1, 0), u.at<double>(0, 0));
  }
  return {centre.x / size.width, centre.y / size.height, std::sqrt(area), 0.5 * aniso * std::cos(2 * angle),
          0.5 * aniso * std::sin(2 * angle)};
}

// Views of a video: candidates spread over the video, the blurred ones (below half the median
// sharpness) rejected, the pattern detected, then up to max_views picked by farthest-point
// sampling in pose space, starting from the view that covers most of the image.
// With `stereo` every frame holds both eyes side by side (left half, right half): sharpness,
// the picker and the size are the left eye's, and the pattern is detected in both halves.
std::vector<ViewRecord> ViewsFromVideo(const fs::path& path, const calib::Pattern& pattern, int max_views, bool stereo,
                                       cv::Size* size, const base::Progress& p, std::vector<std::string>* summary) {
  io::VideoReader probe = io::VideoReader::OpenFile(path);
  const std::int64_t frames = probe.info().frame_count;
  const std::int64_t stride = std::max<std::int64_t>(1, frames > 0 ? frames / 240 : 1);
  std::vector<std::int64_t> index;
  std::vector<double> sharp;
  {
    io::VideoReader video = io::VideoReader::OpenFile(path);
    if (stereo && video.info().width % 2)
      throw base::InputError(path.string() + ": --stereo reads a side-by-side video (both eyes in one frame), but its width " +
                             std::to_string(video.info().width) + " is odd");
    cv::Mat both, frame;
    for (std::int64_t i = 0; video.Read(&both); ++i) {
      if (i % stride) continue;
      p.ThrowIfCancelled();
      frame = stereo ? both.colRange(0, both.cols / 2) : both;
      *size = frame.size();
      index.push_back(i);
      sharp.push_back(Sharpness(frame));
      if (frames > 0) p.Report(0.3 * i / frames, "measuring sharpness (frame " + std::to_string(i) + ")");
    }
  }
  if (index.empty()) throw base::FormatError(path.string(), "no frame could be decoded");
  std::vector<double> sorted = sharp;
  std::sort(sorted.begin(), sorted.end());
  const double median = sorted[sorted.size() / 2];
  std::vector<ViewRecord> candidates;
  std::vector<std::vector<double>> features;
  int blurred = 0;
  {
    io::VideoReader video = io::VideoReader::OpenFile(path);
    cv::Mat both, frame, right;
    std::size_t k = 0;
    for (std::int64_t i = 0; k < index.size() && video.Read(&both); ++i) {
      if (i != index[k]) continue;
      frame = stereo ? both.colRange(0, both.cols / 2) : both;
      if (stereo) right = both.colRange(both.cols / 2, both.cols);
      p.ThrowIfCancelled();
      if (sharp[k] < 0.5 * median) {
        ++blurred;
        ++k;
        continue;
      }
      p.Report(0.3 + 0.5 * k / index.size(), "detecting the pattern (frame " + std::to_string(i) + ")");
      ViewRecord v;
      v.name = "frame " + std::to_string(i) + (stereo ? " left" : "");
      v.left = calib::Detect(pattern, frame);
      if (stereo && v.left.found) {
        v.right_name = "frame " + std::to_string(i) + " right";
        v.right = calib::Detect(pattern, right, calib::BoardXDirection(pattern, v.left));
      }
      if (v.left.found && (!stereo || v.right.found)) {
        features.push_back(PoseFeature(pattern, v.left, frame.size()));
        candidates.push_back(v);
      }
      ++k;
    }
  }
  summary->push_back(std::to_string(index.size()) + " candidate frames (every " + std::to_string(stride) + "th), " +
                     std::to_string(blurred) + " rejected as blurred, the pattern found in " + std::to_string(candidates.size()) +
                     (stereo ? " (in both eyes)" : ""));
  if (static_cast<int>(candidates.size()) <= max_views) return candidates;
  std::vector<int> chosen;
  int first = 0;
  for (int i = 1; i < static_cast<int>(features.size()); ++i)
    if (features[i][2] > features[first][2]) first = i;
  chosen.push_back(first);
  std::vector<double> dist(features.size(), 1e30);
  while (static_cast<int>(chosen.size()) < max_views) {
    const auto& last = features[chosen.back()];
    int best = -1;
    for (int i = 0; i < static_cast<int>(features.size()); ++i) {
      double d2 = 0.0;
      for (std::size_t j = 0; j < last.size(); ++j) d2 += (features[i][j] - last[j]) * (features[i][j] - last[j]);
      dist[i] = std::min(dist[i], d2);
      if (best < 0 || dist[i] > dist[best]) best = i;
    }
    if (dist[best] <= 0.0) break;
    chosen.push_back(best);
  }
  std::sort(chosen.begin(), chosen.end());
  std::vector<ViewRecord> out;
  for (int i : chosen) out.push_back(candidates[i]);
  summary->push_back(std::to_string(out.size()) + " views picked for coverage and pose diversity");
  return out;
}

json EyeJson(const calib::EyeCalibration& e, const std::vector<ViewRecord>& views, bool right) {
  json j;
  j["rms_px"] = e.rms_px;
  j["fx"] = e.camera.fx();
  j["fy"] = e.camera.fy();
  j["cx"] = e.camera.cx();
  j["cy"] = e.camera.cy();
  j["distortion"] = std::vector<double>(e.camera.distortion.data(), e.camera.distortion.data() + e.camera.distortion.size());
  json sd;
  const char* names[] = {"fx", "fy", "cx", "cy"};
  for (int i = 0; i < 4 && i < static_cast<int>(e.std_dev.size()); ++i) sd[names[i]] = e.std_dev[i];
  sd["distortion"] = std::vector<double>(e.std_dev.begin() + std::min<std::size_t>(4, e.std_dev.size()), e.std_dev.end());
  j["std_dev"] = sd;
  j["views_used"] = e.views.size();
  json per = json::array();
  for (std::size_t k = 0; k < e.views.size(); ++k) {
    const ViewRecord& v = views[e.views[k]];
    per.push_back({{"view", right ? v.right_name : v.name}, {"rms_px", e.view_rms_px[k]}});
  }
  j["views"] = per;
  json dropped = json::array();
  for (const auto& [i, rms] : e.dropped) {
    const ViewRecord& v = views[i];
    dropped.push_back({{"view", right ? v.right_name : v.name},
                       {"reason", rms < 0 ? "pattern not found (or too few points)" : "outlier"},
                       {"rms_px", rms < 0 ? json() : json(rms)}});
  }
  j["dropped"] = dropped;
  return j;
}

std::string Fmt(const char* format, double a, double b = 0, double c = 0, double d = 0) {
  char s[256];
  std::snprintf(s, sizeof s, format, a, b, c, d);
  return s;
}

void RefuseExisting(const CalibrateOptions& o, const fs::path& out) {
  std::error_code ec;
  if (fs::exists(out, ec) && !o.force) throw base::InputError(out.string() + ": exists; give --force to replace it");
}

StageOutcome Import(const CalibrateOptions& o, const fs::path& out_path, const base::Progress& p) {
  p.Report(0.0, "reading " + o.import_from);
  cv::Size size;
  std::string size_note;
  if (!o.image_size.empty()) {
    size = ParseImageSize(o.image_size);
  } else if (!o.images.empty()) {
    // The layout may store no size: the check images' own.
    std::error_code ec;
    const fs::path first = fs::is_directory(fs::path(o.images) / "left", ec) ? calib::ListImages(fs::path(o.images) / "left").front()
                                                                              : calib::ListStereoPairs(o.images).front().left;
    size = ReadImage(first).size();
    size_note = "image size " + std::to_string(size.width) + "x" + std::to_string(size.height) + " from " + first.string();
  }
  calib::ImportedCalibration imp = calib::ImportCalibration({fs::path(o.import_from)}, size);
  StageOutcome out;
  out.metrics["mode"] = "import";
  out.metrics["layout"] = imp.layout;
  out.metrics["files"] = imp.files;
  out.metrics["notes"] = imp.notes;
  out.metrics["interlaced"] = imp.interlaced;
  if (!size_note.empty() && imp.layout == "scikit-surgery") out.summary.push_back(size_note);
  for (const auto& n : imp.notes) out.summary.push_back(n);
  if (imp.calibration.is_stereo()) {
    if (!o.images.empty() && !o.pattern.empty()) {
      p.Report(0.3, "checking the stereo transform's direction on " + o.images);
      const calib::Pattern pattern = calib::Pattern::Parse(o.pattern);
      imp.check = calib::CheckStereoDirection(pattern, calib::ListStereoPairs(o.images), &imp.calibration);
    } else {
      imp.check.message = "direction not checked: give --images DIR (stereo pairs) and --pattern to check it";
      out.warnings.push_back(imp.check.message);
    }
    out.summary.push_back(imp.check.message);
    out.metrics["direction_check"] = {{"done", imp.check.done},         {"pairs", imp.check.pairs},
                                      {"points", imp.check.points},     {"rms_as_read_px", imp.check.rms_as_read_px},
                                      {"rms_inverted_px", imp.check.rms_inverted_px}, {"inverted", imp.check.inverted},
                                      {"message", imp.check.message}};
    if (imp.check.done && std::min(imp.check.rms_as_read_px, imp.check.rms_inverted_px) > 5.0) {
      out.warnings.push_back("the stereo transform fits neither way (best right-eye reprojection " +
                             Fmt("%.1f px", std::min(imp.check.rms_as_read_px, imp.check.rms_inverted_px)) +
                             "): the images may not belong to this calibration");
    }
    out.metrics["baseline_mm"] = imp.calibration.stereo->baseline_mm();
    const double rot_deg = Eigen::AngleAxisd(imp.calibration.stereo->right_from_left_R).angle() * 180.0 / M_PI;
    out.metrics["rotation_deg"] = rot_deg;
    // A stereo laparoscope's eyes are a few millimetres apart and nearly parallel.
    if (imp.calibration.stereo->baseline_mm() > 30.0 || imp.calibration.stereo->baseline_mm() < 0.5 || rot_deg > 15.0) {
      out.warnings.push_back(Fmt("the stereo transform is implausible for a stereo laparoscope (baseline %.1f mm, rotation %.1f°): "
                                 "check the file's units and what it transforms",
                                 imp.calibration.stereo->baseline_mm(), rot_deg));
    }
    out.summary.push_back(Fmt("stereo baseline %.3f mm", imp.calibration.stereo->baseline_mm()));
  }
  const auto& l = imp.calibration.left;
  out.summary.push_back(Fmt("left: fx %.2f fy %.2f cx %.2f cy %.2f px", l.fx(), l.fy(), l.cx(), l.cy()) + ", " +
                        std::to_string(l.width) + "x" + std::to_string(l.height) + ", " + std::to_string(l.distortion.size()) +
                        " distortion coefficients");
  std::string sources;
  for (const auto& f : imp.files) sources += (sources.empty() ? "" : "; ") + fs::path(f).filename().string();
  io::WriteCalibration(out_path, imp.calibration,
                       {{"calibration_source", "imported (" + imp.layout + "): " + sources},
                        {"calibration_direction_check", imp.check.message.empty() ? "mono" : imp.check.message}});
  out.outputs.push_back(out_path.filename().string());
  out.message = "imported " + imp.layout + " calibration → " + out_path.string();
  return out;
}

}  // namespace

void CalibrateOptions::Declare(base::OptionSet& set) {
  set.Path("images", images, "folder of pattern views (natural name order; --stereo: DIR/left/ and DIR/right/)");
  set.Path("video", video, "a video of the pattern: sharp, well-spread views are picked from it");
  set.String("pattern", pattern,
             "chessboard:COLSxROWS:SQUARE_MM (inner corners) | charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT[:legacy] (squares) | "
             "dots:COLSxROWS:PITCH_MM");
  set.Flag("stereo", stereo, "calibrate a stereo pair (DIR/left/ and DIR/right/ views, or a side-by-side --video)");
  set.Path("import", import_from, "read a calibration in another layout (OpenCV XML/YML, SciKit-Surgery text/XML) instead");
  set.String("image-size", image_size, "WIDTHxHEIGHT for --import layouts that store no image size");
  set.Path("out", out, "the camera.yml to write (.yml/.yaml/.xml)", true);
  set.String("distortion", distortion, "distortion model: k4 (k1 k2 p1 p2), k5 (+k3), rational (8 coefficients), thin-prism (12)");
  set.Int("max-views", max_views, "", "video: the most views to keep", base::Range{3, 500});
  set.Double("outlier-factor", outlier_factor, "", "drop a view whose RMS exceeds this × the median", base::Range{1.0, 100.0});
  set.Flag("fix-intrinsics", fix_intrinsics, "stereo: keep each eye's own calibration and solve R, T only (default: refine both eyes with R, T)");
  set.Flag("force", force, "replace an existing --out");
}

bool CalibrateOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!out.empty(), "--out: give the camera.yml to write");
  if (import_from.empty()) {
    RESECTAR_CHECK_OPTION_MSG(images.empty() != video.empty(), "give --images DIR or --video FILE (one of them), or --import");
    RESECTAR_CHECK_OPTION_MSG(!pattern.empty(), "--pattern: give the calibration pattern, e.g. chessboard:9x6:25");
  } else {
    RESECTAR_CHECK_OPTION_MSG(video.empty(), "--import and --video do not go together");
  }
  return true;
}

StageResult RunCalibrate(const CalibrateOptions& options, const base::ProgressCallback& progress,
                         const base::CancellationToken& cancel) {
  StageSpec spec{"calibrate", {}, {}};
  spec.needs_case = false;
  const fs::path out_path = options.out.empty() ? fs::path() : fs::absolute(options.out);
  const fs::path out_dir = out_path.empty() ? fs::current_path() : out_path.parent_path();
  return RunDeclaredStage(spec, options, out_dir, progress, cancel, [&](const OpenedCase&, const base::Progress& p) {
    const std::string ext = base::LowerExtension(out_path);
    if (ext != "yml" && ext != "yaml" && ext != "xml") throw base::InputError("--out " + options.out + ": write a .yml, .yaml or .xml");
    RefuseExisting(options, out_path);
    if (!options.import_from.empty()) return Import(options, out_path, p);

    const calib::Pattern pattern = calib::Pattern::Parse(options.pattern);
    calib::CalibrationSettings settings;
    settings.model = calib::ParseDistortionModel(options.distortion);
    settings.outlier_factor = options.outlier_factor;
    settings.fix_intrinsics = options.fix_intrinsics;
    StageOutcome out;
    std::vector<ViewRecord> views;
    cv::Size size;
    std::vector<std::string> skipped_names;
    if (!options.video.empty()) {
      views = ViewsFromVideo(options.video, pattern, options.max_views, options.stereo, &size, p.Sub(0.0, 0.8), &out.summary);
      out.inputs.push_back(fs::absolute(options.video).string());
    } else if (options.stereo) {
      const auto pairs = calib::ListStereoPairs(options.images);
      for (std::size_t i = 0; i < pairs.size(); ++i) {
        p.ThrowIfCancelled();
        p.Report(0.8 * i / pairs.size(), "detecting the pattern in pair " + std::to_string(pairs[i].number));
        const cv::Mat l = ReadImage(pairs[i].left), r = ReadImage(pairs[i].right);
        if (size.width == 0) size = l.size();
        if (l.size() != size || r.size() != size) {
          throw base::InputError(pairs[i].left.string() + " / " + pairs[i].right.filename().string() + ": " + std::to_string(l.cols) + "x" +
                                 std::to_string(l.rows) + " / " + std::to_string(r.cols) + "x" + std::to_string(r.rows) +
                                 ", but the first pair is " + std::to_string(size.width) + "x" + std::to_string(size.height));
        }
        ViewRecord v;
        v.name = pairs[i].left.filename().string();
        v.right_name = pairs[i].right.filename().string();
        v.left = calib::Detect(pattern, l);
        v.right = calib::Detect(pattern, r, v.left.found ? calib::BoardXDirection(pattern, v.left) : cv::Vec2f(1, 0));
        views.push_back(v);
      }
    } else {
      std::vector<fs::path> skipped;
      const auto files = calib::ListImages(options.images, &skipped);
      for (const auto& s : skipped) skipped_names.push_back(s.filename().string());
      if (files.empty()) throw base::InputError(options.images + ": no images (png, jpg, bmp, tif) in the folder");
      for (std::size_t i = 0; i < files.size(); ++i) {
        p.ThrowIfCancelled();
        p.Report(0.8 * i / files.size(), "detecting the pattern in " + files[i].filename().string());
        const cv::Mat img = ReadImage(files[i]);
        if (size.width == 0) size = img.size();
        if (img.size() != size) {
          throw base::InputError(files[i].string() + ": " + std::to_string(img.cols) + "x" + std::to_string(img.rows) + ", but " +
                                 files[0].filename().string() + " is " + std::to_string(size.width) + "x" + std::to_string(size.height));
        }
        ViewRecord v;
        v.name = files[i].filename().string();
        v.left = calib::Detect(pattern, img);
        views.push_back(v);
      }
    }
    if (!skipped_names.empty()) out.summary.push_back(std::to_string(skipped_names.size()) + " file(s) that are not images skipped");
    int found_left = 0, found_right = 0;
    for (const auto& v : views) {
      found_left += v.left.found;
      found_right += v.right.found;
    }
    if (found_left == 0) {
      throw base::InputError((options.video.empty() ? options.images : options.video) + ": the pattern " + pattern.ToString() +
                             " was found in none of the " + std::to_string(views.size()) + " views" +
                             (views.empty() ? "" : " (" + views[0].left.message + " in " + views[0].name + ")"));
    }
    p.Report(0.85, "calibrating");
    std::vector<calib::Detection> left, right;
    for (const auto& v : views) {
      left.push_back(v.left);
      right.push_back(v.right);
    }
    io::Calibration calibration;
    std::vector<std::string> names;
    std::vector<double> rms_plot;
    std::vector<bool> dropped_plot;
    std::vector<int> used;
    std::ostringstream csv;
    csv << "view,eye,detected,points,rms_px,used,note\n";
    // View i's RMS [px] (−1: none) and whether it was used, from a calibration's used views with
    // their RMS and its dropped views (an outlier's RMS when it was dropped).
    struct ViewFit {
      double rms = -1.0;
      bool used = false, outlier = false;
    };
    auto view_fit = [](const std::vector<int>& used_views, const std::vector<double>& rms,
                       const std::vector<std::pair<int, double>>& dropped, std::size_t i) {
      ViewFit f;
      const auto it = std::find(used_views.begin(), used_views.end(), static_cast<int>(i));
      if (it != used_views.end()) {
        f.used = true;
        f.rms = rms[it - used_views.begin()];
      }
      for (const auto& [k, r] : dropped)
        if (k == static_cast<int>(i) && r >= 0) {
          f.rms = r;
          f.outlier = true;
        }
      return f;
    };
    auto csv_rows = [&](const calib::EyeCalibration& e, bool right_eye) {
      for (std::size_t i = 0; i < views.size(); ++i) {
        const auto& d = right_eye ? views[i].right : views[i].left;
        const ViewFit f = view_fit(e.views, e.view_rms_px, e.dropped, i);
        const std::string note = f.outlier ? "dropped as an outlier" : d.found ? "" : d.message;
        csv << '"' << (right_eye ? views[i].right_name : views[i].name) << "\"," << (right_eye ? "right" : "left") << ','
            << (d.found ? 1 : 0) << ',' << d.size() << ',' << (f.rms >= 0 ? Fmt("%.4f", f.rms) : "") << ',' << (f.used ? 1 : 0)
            << ",\"" << note << "\"\n";
      }
    };
    auto plot_rows = [&](const std::vector<int>& used_views, const std::vector<double>& rms,
                         const std::vector<std::pair<int, double>>& dropped) {
      for (std::size_t i = 0; i < views.size(); ++i) {
        const ViewFit f = view_fit(used_views, rms, dropped, i);
        names.push_back(views[i].name);
        rms_plot.push_back(f.rms);
        dropped_plot.push_back(!f.used);
      }
    };
    if (!options.stereo) {
      const calib::EyeCalibration e = calib::CalibrateEye(pattern, left, size, settings);
      calibration.left = e.camera;
      out.metrics = EyeJson(e, views, false);
      out.metrics["mode"] = "mono";
      used = e.views;
      plot_rows(e.views, e.view_rms_px, e.dropped);
      csv_rows(e, false);
      out.summary.push_back(Fmt("RMS %.3f px over %.0f views (%.0f dropped)", e.rms_px, e.views.size(), views.size() - e.views.size()));
      out.summary.push_back(Fmt("fx %.2f ± %.2f, fy %.2f ± %.2f px", e.camera.fx(), e.std_dev[0], e.camera.fy(), e.std_dev[1]));
      out.summary.push_back(Fmt("cx %.2f ± %.2f, cy %.2f ± %.2f px", e.camera.cx(), e.std_dev[2], e.camera.cy(), e.std_dev[3]));
      out.message = Fmt("mono calibration: RMS %.3f px, fx %.2f px", e.rms_px, e.camera.fx());
    } else {
      if (found_right == 0)
        throw base::InputError((options.video.empty() ? options.images : options.video) +
                               ": the pattern was found in none of the right-eye views");
      const calib::StereoCalibration s = calib::CalibrateStereo(pattern, left, right, size, settings);
      calibration.left = s.left.camera;
      calibration.right = s.right.camera;
      calibration.stereo = s.extrinsics;
      out.metrics["mode"] = "stereo";
      out.metrics["left"] = EyeJson(s.left, views, false);
      out.metrics["right"] = EyeJson(s.right, views, true);
      const Eigen::AngleAxisd aa(s.extrinsics.right_from_left_R);
      json st;
      st["rms_px"] = s.rms_px;
      st["baseline_mm"] = s.extrinsics.baseline_mm();
      st["baseline_jackknife_std_mm"] = s.baseline_jackknife_std_mm;
      st["T_mm"] = {s.extrinsics.right_from_left_t[0], s.extrinsics.right_from_left_t[1], s.extrinsics.right_from_left_t[2]};
      st["rotation_deg"] = aa.angle() * 180.0 / M_PI;
      st["epipolar_rms_px"] = s.epipolar_rms_px;
      st["epipolar_max_px"] = s.epipolar_max_px;
      st["intrinsics_fixed"] = s.intrinsics_fixed;
      st["pairs_used"] = s.pairs.size();
      json pairs = json::array();
      for (std::size_t k = 0; k < s.pairs.size(); ++k) pairs.push_back({{"view", views[s.pairs[k]].name}, {"rms_px", s.pair_rms_px[k]}});
      st["pairs"] = pairs;
      json dropped = json::array();
      for (const auto& [i, rms] : s.dropped)
        dropped.push_back({{"view", views[i].name}, {"reason", rms < 0 ? "not usable in both eyes" : "outlier"}, {"rms_px", rms < 0 ? json() : json(rms)}});
      st["dropped"] = dropped;
      out.metrics["stereo"] = st;
      out.metrics["rms_px"] = s.rms_px;
      used = s.pairs;
      plot_rows(s.pairs, s.pair_rms_px, s.dropped);
      csv_rows(s.left, false);
      csv_rows(s.right, true);
      out.summary.push_back(Fmt("left: RMS %.3f px, fx %.2f fy %.2f px; right: RMS %.3f px", s.left.rms_px, s.left.camera.fx(),
                                s.left.camera.fy(), s.right.rms_px) +
                            Fmt(", fx %.2f fy %.2f px", s.right.camera.fx(), s.right.camera.fy()));
      out.summary.push_back(Fmt("stereo: RMS %.3f px over %.0f pairs; baseline %.3f mm (jackknife σ %.3f mm)", s.rms_px, s.pairs.size(),
                                s.extrinsics.baseline_mm(), s.baseline_jackknife_std_mm) +
                            (s.intrinsics_fixed ? ", intrinsics fixed" : ", intrinsics refined"));
      out.summary.push_back(Fmt("epipolar error RMS %.3f px, max %.3f px", s.epipolar_rms_px, s.epipolar_max_px));
      out.message = Fmt("stereo calibration: RMS %.3f px, baseline %.3f mm", s.rms_px, s.extrinsics.baseline_mm());
      if (s.epipolar_rms_px > 1.0) out.warnings.push_back(Fmt("epipolar error RMS %.2f px: the pairs may not be synchronised", s.epipolar_rms_px));
    }
    if (!skipped_names.empty()) out.metrics["skipped_files"] = skipped_names;
    out.metrics["pattern"] = pattern.ToString();
    out.metrics["distortion_model"] = calib::ToString(settings.model);
    out.metrics["image_width"] = size.width;
    out.metrics["image_height"] = size.height;
    out.metrics["views_total"] = views.size();
    out.metrics["views_detected"] = found_left;
    double coverage = 0.0;
    const cv::Mat map = calib::CoverageMap(left, used, size, &coverage);
    out.metrics["coverage_fraction"] = coverage;
    if (coverage < 0.5) out.warnings.push_back(Fmt("the pattern covered %.0f %% of the image: the distortion is poorly constrained near the edges", 100 * coverage));
    const fs::path dir = out_path.parent_path();
    fs::create_directories(dir);
    auto write_png = [&](const std::string& name, const cv::Mat& img) {
      io::WriteImageAtomic(dir / name, img);
      out.outputs.push_back(name);
    };
    write_png("calibration_coverage.png", map);
    write_png("calibration_errors.png", calib::ViewErrorPlot(names, rms_plot, dropped_plot));
    base::WriteFileAtomic(dir / "calibration_views.csv", csv.str());
    out.outputs.push_back("calibration_views.csv");
    const double rms = out.metrics.contains("rms_px") ? out.metrics["rms_px"].get<double>() : 0.0;
    io::WriteCalibration(out_path, calibration,
                         {{"calibration_source", std::string(options.stereo ? "stereo" : "mono") + " calibration, " + pattern.ToString() + ", " +
                                                     std::to_string(used.size()) + " views, model " + calib::ToString(settings.model)},
                          {"calibration_rms_px", Fmt("%.4f", rms)}});
    out.outputs.push_back(out_path.filename().string());
    return out;
  });
}

}  // namespace resectar::pipeline

namespace resectar::pipeline {

void HandEyeOptions::Declare(base::OptionSet& set) {
  set.Path("images", images, "folder of pattern views (--stereo: DIR/left/ and DIR/right/, or left/right in the names)", true);
  set.Path("poses", poses, "folder of the tracker's 4×4 poses (tracker_from_marker, mm), paired with the views by number", true);
  set.String("pattern", pattern, "the calibration pattern (as calibrate's --pattern)");
  set.Path("calibration", calibration, "the laparoscope's camera.yml (stereo for --stereo)", true);
  set.Flag("stereo", stereo, "stereo views: both eyes' equations stacked (seed 002 §3.2) and refined together");
  set.Flag("poses-inverted", poses_inverted, "the pose files hold marker_from_tracker (the tracker's coordinates to the marker's)");
  set.Path("out", out, "handeye.json to write", true);
  set.Flag("force", force, "replace an existing --out");
}

bool HandEyeOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!pattern.empty(), "--pattern: give the calibration pattern, e.g. dots:25x18:5");
  RESECTAR_CHECK_OPTION_MSG(!out.empty(), "--out: give the handeye.json to write");
  return true;
}

namespace {

json PoseJson(const Eigen::Isometry3d& T) {
  json m = json::array();
  for (int r = 0; r < 4; ++r) m.push_back({T.matrix()(r, 0), T.matrix()(r, 1), T.matrix()(r, 2), T.matrix()(r, 3)});
  return m;
}

}  // namespace

StageResult RunHandEye(const HandEyeOptions& options, const base::ProgressCallback& progress, const base::CancellationToken& cancel) {
  StageSpec spec{"handeye", {}, {}};
  spec.needs_case = false;
  const fs::path out_path = options.out.empty() ? fs::path() : fs::absolute(options.out);
  const fs::path out_dir = out_path.empty() ? fs::current_path() : out_path.parent_path();
  return RunDeclaredStage(spec, options, out_dir, progress, cancel, [&](const OpenedCase&, const base::Progress& p) {
    std::error_code ec;
    if (fs::exists(out_path, ec) && !options.force) throw base::InputError(out_path.string() + ": exists; give --force to replace it");
    const calib::Pattern pattern = calib::Pattern::Parse(options.pattern);
    const io::Calibration cal = io::ReadCalibration(options.calibration);
    if (options.stereo && !cal.is_stereo()) throw base::InputError(options.calibration + ": --stereo needs a stereo calibration");
    // The poses by number.
    std::map<long, fs::path> hand, board;
    std::vector<fs::path> files;
    if (!fs::is_directory(options.poses, ec)) throw base::IoError(options.poses, "not a folder");
    for (const auto& e : fs::directory_iterator(options.poses, ec)) {
      if (!e.is_regular_file()) continue;
      const std::string name = e.path().filename().string();
      const long n = calib::LastNumber(e.path());
      if (n < 0 || name.find("handeye") != std::string::npos) continue;
      const std::string ext = base::LowerExtension(e.path());
      if (ext != "txt" && ext != "4x4") continue;
      std::string lower = name;
      std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
      if (lower.find("model") != std::string::npos || lower.find("board") != std::string::npos) {
        board[n] = e.path();
      } else if (lower.find("left") == std::string::npos && lower.find("right") == std::string::npos &&
                 lower.find("intrinsic") == std::string::npos && lower.find("distortion") == std::string::npos &&
                 lower.find("l2r") == std::string::npos && lower.find("r2l") == std::string::npos && lower.find("result") == std::string::npos) {
        hand[n] = e.path();
      }
    }
    if (hand.empty()) throw base::InputError(options.poses + ": no 4×4 pose files with a number in their names");
    struct View {
      long number;
      fs::path left, right;
    };
    std::vector<View> views;
    if (options.stereo) {
      for (const auto& pr : calib::ListStereoPairs(options.images)) views.push_back({pr.number, pr.left, pr.right});
    } else {
      for (const auto& f : calib::ListImages(options.images)) views.push_back({calib::LastNumber(f), f, {}});
    }
    std::vector<std::string> missing;
    for (const auto& v : views)
      if (!hand.count(v.number)) missing.push_back(v.left.filename().string());
    if (!missing.empty()) {
      std::string list;
      for (std::size_t i = 0; i < missing.size() && i < 6; ++i) list += (i ? ", " : "") + missing[i];
      throw base::InputError(options.poses + ": no tracker pose numbered like " + list + " (poses and images do not match)");
    }
    StageOutcome out;
    std::vector<calib::HandEyeCapture> captures;
    std::set<long> used_numbers;
    cv::Vec2f prefer(1.0f, 0.0f);
    for (std::size_t i = 0; i < views.size(); ++i) {
      p.ThrowIfCancelled();
      p.Report(0.8 * i / views.size(), "detecting the pattern in " + views[i].left.filename().string());
      calib::HandEyeCapture c;
      c.name = views[i].left.filename().string();
      c.tracker_from_hand = calib::ReadPose4x4(hand.at(views[i].number));
      if (board.count(views[i].number)) c.tracker_from_board_marker = calib::ReadPose4x4(board.at(views[i].number));
      if (options.poses_inverted) {
        c.tracker_from_hand = c.tracker_from_hand.inverse();
        if (c.tracker_from_board_marker) c.tracker_from_board_marker = c.tracker_from_board_marker->inverse();
      }
      // The board's 180° symmetry must be settled the same way in every view: continuity with
      // the previous view (the scope turns little between captures).
      c.left = calib::Detect(pattern, ReadImage(views[i].left), prefer);
      if (c.left.found) prefer = calib::BoardXDirection(pattern, c.left);
      if (options.stereo) c.right = calib::Detect(pattern, ReadImage(views[i].right), c.left.found ? calib::BoardXDirection(pattern, c.left) : prefer);
      captures.push_back(c);
      used_numbers.insert(views[i].number);
    }
    std::vector<std::string> unused;
    for (const auto& [n, f] : hand)
      if (!used_numbers.count(n)) unused.push_back(f.filename().string());
    if (!unused.empty()) out.summary.push_back(std::to_string(unused.size()) + " pose file(s) without a view ignored");
    const bool any_board = std::any_of(captures.begin(), captures.end(), [](const auto& c) { return c.tracker_from_board_marker.has_value(); });
    const bool all_board = std::all_of(captures.begin(), captures.end(), [](const auto& c) { return c.tracker_from_board_marker.has_value(); });
    if (any_board && !all_board) throw base::InputError(options.poses + ": the board's marker pose is missing for some captures");
    p.Report(0.85, "solving AX = XB");
    io::Calibration use = cal;
    if (!options.stereo) {
      use.right.reset();
      use.stereo.reset();
    }
    const calib::HandEyeResult r = calib::SolveHandEye(pattern, captures, use);
    json j;
    j["conventions"] = {
        {"transforms", "b_from_a: 4×4, maps points in frame a to frame b, millimetres"},
        {"tracker_from_hand", "the tracker's pose files as read (the laparoscope marker's coordinates to the tracker's)"},
        {"hand_from_camera_left", "the answer: left camera coordinates to the laparoscope marker's"},
        {"hand_from_camera_right", "hand_from_camera_left · left_from_right (the stereo calibration)"},
        {"board_reference_from_board",
         any_board ? "board coordinates (pattern.h's board frame) to the board marker's" : "board coordinates to the tracker's (the board did not move)"}};
    j["pattern"] = pattern.ToString();
    j["captures"] = captures.size();
    json used = json::array();
    for (int k : r.used) used.push_back(captures[k].name);
    j["captures_used"] = used;
    json sols = json::array();
    for (const auto& s : r.solutions) {
      sols.push_back({{"method", s.method},
                      {"hand_from_camera_left", PoseJson(s.hand_from_camera)},
                      {"board_reference_from_board", PoseJson(s.board_reference_from_board)},
                      {"reprojection_rms_px", s.rms_px},
                      {"board_rotation_spread_deg", s.rotation_spread_deg},
                      {"board_translation_spread_mm", s.translation_spread_mm}});
    }
    j["solutions"] = sols;
    const calib::HandEyeSolution& best = r.best();
    j["hand_from_camera_left"] = PoseJson(best.hand_from_camera);
    if (use.is_stereo()) {
      Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
      right_from_left.linear() = use.stereo->right_from_left_R;
      right_from_left.translation() = use.stereo->right_from_left_t;
      j["hand_from_camera_right"] = PoseJson(best.hand_from_camera * right_from_left.inverse());
      j["closure_rotation_deg"] = r.closure_rotation_deg;
      j["closure_translation_mm"] = r.closure_translation_mm;
    }
    json loo = json::array();
    for (std::size_t k = 0; k < r.leave_one_out_px.size(); ++k) loo.push_back({{"capture", captures[r.used[k]].name}, {"rms_px", r.leave_one_out_px[k]}});
    j["leave_one_out"] = loo;
    j["notes"] = r.notes;
    fs::create_directories(out_dir);
    base::WriteFileAtomic(out_path, j.dump(2) + "\n");
    out.outputs.push_back(out_path.filename().string());
    out.metrics = {{"method", best.method},
                   {"captures_used", r.used.size()},
                   {"reprojection_rms_px", best.rms_px},
                   {"board_rotation_spread_deg", best.rotation_spread_deg},
                   {"board_translation_spread_mm", best.translation_spread_mm}};
    if (use.is_stereo()) {
      out.metrics["closure_rotation_deg"] = r.closure_rotation_deg;
      out.metrics["closure_translation_mm"] = r.closure_translation_mm;
    }
    for (const auto& s : r.solutions) {
      out.summary.push_back(s.method + Fmt(": reprojection %.2f px, board spread %.2f° / %.2f mm", s.rms_px, s.rotation_spread_deg,
                                           s.translation_spread_mm));
    }
    if (!r.leave_one_out_px.empty()) {
      std::vector<double> v = r.leave_one_out_px;
      std::sort(v.begin(), v.end());
      out.summary.push_back(Fmt("leave-one-out reprojection: median %.2f px, worst %.2f px", v[v.size() / 2], v.back()));
    }
    if (use.is_stereo()) out.summary.push_back(Fmt("left/right closure %.3f° / %.3f mm", r.closure_rotation_deg, r.closure_translation_mm));
    const Eigen::Vector3d t = best.hand_from_camera.translation();
    out.message = "hand-eye (" + best.method + "): " +
                  Fmt("the left camera at %.1f, %.1f, %.1f mm in the marker's frame, reprojection %.2f px", t.x(), t.y(), t.z(), best.rms_px);
    return out;
  });
}

}  // namespace resectar::pipeline
