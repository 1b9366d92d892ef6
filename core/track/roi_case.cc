// `roi-track` on a stereo case; see roi_case.h.
#include "core/track/roi_case.h"
#include "core/track/stereo_live.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/format.h"
#include "core/base/file_util.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/base/staged_dir.h"
#include "core/base/stats.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/image_io.h"
#include "core/io/video.h"

namespace resectar::track {

namespace fs = std::filesystem;
using json = nlohmann::json;

void RoiCaseOptions::Declare(base::OptionSet& set) {
  set.Int("frame", frame, "", "live-video frame of the click (the reference frame)", base::AtLeast(0));
  set.String("point", point, "the point of interest X,Y: a raw left-image pixel of that frame").Required();
  set.Int("size", size, "px", "side of the tracked square region around the point", {16, 512});
  set.Int("control-points", control_points, "", "thin-plate-spline control points on a square grid: 4, 9, 16, 25 or 36",
          {4, 36});
  set.Int("max-frames", max_frames, "", "stop after this many frames (0: to the end)", base::AtLeast(0));
  set.Double("alarm", alarm, "", "deformation alarm: non-affine part of the warp / region side", {0.001, 1});
  set.NoFlag("video", write_video, "do not write roi/grid.avi");
  set.Enum("similarity", similarity,
           {{RoiTrackerOptions::Similarity::kReverseScv, "reverse-scv"},
            {RoiTrackerOptions::Similarity::kScv, "scv"},
            {RoiTrackerOptions::Similarity::kSsd, "ssd"}},
           "grey-level comparison: reverse-scv (default: holds under instruments), scv (seed 001 eq. 2.6), ssd");
}

bool RoiCaseOptions::Check() const {
  RESECTAR_CHECK_OPTION(frame >= 0);
  RESECTAR_CHECK_OPTION(size >= 16 && size <= 512);
  if (!IsSquareGridCount(control_points))
    return base::internal::OptionCheckFailedWith("--control-points: must be 4, 9, 16, 25 or 36");
  RESECTAR_CHECK_OPTION(max_frames >= 0);
  RESECTAR_CHECK_OPTION(alarm > 0.0 && alarm <= 1.0);
  if (point.empty()) return base::internal::OptionCheckFailedWith("--point: required (X,Y in pixels)");
  return true;
}

Eigen::Vector2d RoiCaseOptions::Point() const {
  std::istringstream in(point);
  double x = 0, y = 0;
  char comma = 0;
  if (!(in >> x >> comma >> y) || comma != ',' || !(in >> std::ws).eof() || !std::isfinite(x) || !std::isfinite(y))
    throw base::InputError("--point '" + point + "': expected X,Y in pixels, e.g. 320,180");
  return Eigen::Vector2d(x, y);
}

namespace {

std::string Fmt(double v, int digits = 4) { return base::FixedOrEmpty(v, digits); }

// The left eye with the warped region grid, the POI and the state.
void DrawFrame(cv::Mat* image, const StereoRoiTracker& tracker, const StereoRoiFrame& f, int size, double alarm) {
  const ThinPlateSpline& s = tracker.left_tracker().spline();
  const std::vector<Eigen::Vector2d>& c = s.control();
  Eigen::Vector2d lo = c[0], hi = c[0];
  for (const auto& p : c) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const Eigen::Vector2d mid = 0.5 * (lo + hi);
  const double half = 0.5 * size;
  const bool lost = f.left.status == RoiStatus::kLost;
  const cv::Scalar colour = lost ? cv::Scalar(60, 60, 200) : f.deformation_alarm ? cv::Scalar(0, 140, 255) : cv::Scalar(90, 230, 90);
  const int k = 8;
  for (int dir = 0; dir < 2; ++dir)
    for (int i = 0; i <= k; ++i) {
      std::vector<cv::Point> line;
      for (int j = 0; j <= 4 * k; ++j) {
        const double a = -half + 2 * half * i / k, b = -half + 2 * half * j / (4.0 * k);
        const Eigen::Vector2d x = mid + (dir == 0 ? Eigen::Vector2d(a, b) : Eigen::Vector2d(b, a));
        const Eigen::Vector2d w = s.Warp(x, f.left.h);
        line.emplace_back(static_cast<int>(std::lround(w.x() * 16)), static_cast<int>(std::lround(w.y() * 16)));
      }
      cv::polylines(*image, line, false, colour, 1, cv::LINE_AA, 4);
    }
  for (int i = 0; i < f.left.h.rows(); ++i)
    cv::circle(*image, cv::Point(static_cast<int>(std::lround(f.left.h(i, 0) * 16)), static_cast<int>(std::lround(f.left.h(i, 1) * 16))),
               3 * 16, colour, 2, cv::LINE_AA, 4);
  const cv::Point poi(static_cast<int>(std::lround(f.poi_left_px.x())), static_cast<int>(std::lround(f.poi_left_px.y())));
  cv::drawMarker(*image, poi, cv::Scalar(255, 255, 255), cv::MARKER_CROSS, 14, 2, cv::LINE_AA);
  std::string text = std::string(ToString(f.left.status)) + " / " + ToString(f.right.status);
  if (f.poi_valid) text += "   POI " + Fmt(f.poi_mm.x(), 1) + ", " + Fmt(f.poi_mm.y(), 1) + ", " + Fmt(f.poi_mm.z(), 1) + " mm";
  cv::putText(*image, text, cv::Point(12, 26), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 0, 0), 4, cv::LINE_AA);
  cv::putText(*image, text, cv::Point(12, 26), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  if (f.deformation_alarm) {
    const std::string a = "TISSUE DEFORMING (" + Fmt(100 * f.non_affine, 1) + " % > " + Fmt(100 * alarm, 1) + " %): re-register";
    cv::putText(*image, a, cv::Point(12, 52), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 0, 0), 4, cv::LINE_AA);
    cv::putText(*image, a, cv::Point(12, 52), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 140, 255), 1, cv::LINE_AA);
  }
}

// x, y, z of the POI relative to the reference, against time.
cv::Mat MotionPlot(const std::vector<double>& t, const std::vector<Eigen::Vector3d>& d) {
  const int W = 900, H = 420, L = 70, R = 20, T = 40, B = 50;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double lo = -1, hi = 1, t0 = t.empty() ? 0 : t.front(), t1 = t.empty() ? 1 : t.back();
  for (const auto& v : d) lo = std::min(lo, v.minCoeff()), hi = std::max(hi, v.maxCoeff());
  if (t1 <= t0) t1 = t0 + 1;
  const double pad = 0.05 * (hi - lo);
  lo -= pad, hi += pad;
  auto X = [&](double s) { return static_cast<int>(L + (W - L - R) * (s - t0) / (t1 - t0)); };
  auto Y = [&](double v) { return static_cast<int>(H - B - (H - T - B) * (v - lo) / (hi - lo)); };
  cv::rectangle(img, cv::Point(L, T), cv::Point(W - R, H - B), cv::Scalar(0, 0, 0), 1);
  for (int i = 0; i <= 4; ++i) {
    const double v = lo + (hi - lo) * i / 4;
    cv::line(img, cv::Point(L, Y(v)), cv::Point(W - R, Y(v)), cv::Scalar(225, 225, 225), 1);
    cv::putText(img, Fmt(v, 1), cv::Point(8, Y(v) + 4), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    const double s = t0 + (t1 - t0) * i / 4;
    cv::putText(img, Fmt(s, 1), cv::Point(X(s) - 12, H - B + 18), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  const cv::Scalar colours[3] = {cv::Scalar(40, 40, 220), cv::Scalar(40, 160, 40), cv::Scalar(200, 90, 20)};
  const char* names[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    for (size_t i = 1; i < t.size(); ++i) {
      if (!d[i - 1].allFinite() || !d[i].allFinite()) continue;
      cv::line(img, cv::Point(X(t[i - 1]), Y(d[i - 1](a))), cv::Point(X(t[i]), Y(d[i](a))), colours[a], 2, cv::LINE_AA);
    }
    cv::putText(img, names[a], cv::Point(W - R - 90 + 28 * a, T + 22), cv::FONT_HERSHEY_SIMPLEX, 0.6, colours[a], 2, cv::LINE_AA);
  }
  cv::putText(img, "point of interest relative to the reference frame [mm] against time [s] (left camera)", cv::Point(L, 26),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  return img;
}

}  // namespace

LiveResult RunRoiTrack(const fs::path& case_dir, const RoiCaseOptions& options, const base::Progress& progress) {
  base::CheckOptions(options, "roi-track");
  const Eigen::Vector2d poi = options.Point();
  StereoLive in = OpenStereoLive(case_dir, "roi-track", options.frame, "--frame " + std::to_string(options.frame));
  const io::CaseManifest& m = in.manifest;
  const io::Calibration& calibration = in.calibration;
  const io::VideoInfo info = in.info;
  LiveResult result;
  result.inputs = in.Files();
  const double half = options.size / 2.0;
  if (poi.x() - half < 0 || poi.y() - half < 0 || poi.x() + half > info.width - 1 || poi.y() + half > info.height - 1)
    throw base::InputError("--point " + options.point + ": the " + std::to_string(options.size) +
                           " px region around it leaves the " + std::to_string(info.width) + "×" +
                           std::to_string(info.height) + " image");
  cv::Mat l, r;
  ReadStereoFrame(&in, options.frame, &l, &r);
  progress.Report(0.01, "initialising the region in both eyes");
  StereoRoiOptions so;
  so.eye.size = options.size;
  so.eye.control_points = options.control_points;
  so.eye.similarity = options.similarity;
  so.alarm_non_affine = options.alarm;
  StereoRoiTracker tracker(calibration, l, r, poi, so);
  const double texture = tracker.left_tracker().texture();
  if (texture < 8.0) {
    result.warnings.push_back("the region around " + options.point + " has little texture (grey-level spread " + Fmt(texture, 1) +
                              "): it will drift or be given up early; a point on visible tissue detail tracks better");
  }
  const double fps = info.fps > 0 ? info.fps : 25.0;

  base::ResultTransaction tx("roi-track");
  const fs::path stage = tx.Stage(case_dir / "roi");
  cv::VideoWriter writer;
  if (options.write_video) {
    writer.open((stage / "grid.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, cv::Size(info.width, info.height));
    if (!writer.isOpened()) throw base::IoError((stage / "grid.avi").string(), "cannot open a Motion JPEG writer");
  }
  std::ostringstream csv;
  const int n = tracker.left_tracker().h_ref().rows();
  csv << "frame,time_s,status_left,status_right,poi_x_mm,poi_y_mm,poi_z_mm,poi_left_u,poi_left_v,poi_right_u,poi_right_v,"
         "residual_left,residual_right,iterations_left,iterations_right,non_affine,alarm,patch_strain";
  for (const char* eye : {"left", "right"})
    for (int i = 0; i < n; ++i) csv << ",cp" << i << "_" << eye << "_u,cp" << i << "_" << eye << "_v";
  csv << "\n";
  auto row = [&](int frame, const StereoRoiFrame& f, bool reference) {
    csv << frame << "," << Fmt(frame / fps, 4) << "," << (reference ? "reference" : ToString(f.left.status)) << ","
        << (reference ? "reference" : ToString(f.right.status)) << ",";
    for (int a = 0; a < 3; ++a) csv << (f.poi_valid ? Fmt(f.poi_mm(a), 4) : "") << ",";
    csv << Fmt(f.poi_left_px.x(), 3) << "," << Fmt(f.poi_left_px.y(), 3) << "," << Fmt(f.poi_right_px.x(), 3) << ","
        << Fmt(f.poi_right_px.y(), 3) << "," << Fmt(f.left.residual) << "," << Fmt(f.right.residual) << ","
        << f.left.iterations << "," << f.right.iterations << "," << Fmt(f.non_affine, 5) << "," << (f.deformation_alarm ? 1 : 0)
        << "," << Fmt(f.patch_strain, 5);
    for (const Eigen::MatrixX2d* h : {&f.left.h, &f.right.h})
      for (int i = 0; i < n; ++i) csv << "," << Fmt((*h)(i, 0), 3) << "," << Fmt((*h)(i, 1), 3);
    csv << "\n";
  };
  const StereoRoiFrame& ref = tracker.reference();
  row(options.frame, ref, true);
  if (writer.isOpened()) {
    cv::Mat shown = l.clone();
    DrawFrame(&shown, tracker, ref, options.size, options.alarm);
    writer.write(shown);
  }
  std::vector<double> times{options.frame / fps}, ms, resid;
  std::vector<Eigen::Vector3d> motion{Eigen::Vector3d::Zero()};
  int frames = 1, counts[3] = {0, 0, 0}, valid = 1, alarms = 0, first_alarm = -1;
  const std::int64_t total = info.frame_count > 0 ? info.frame_count : -1;
  const std::int64_t end = options.max_frames > 0 ? options.frame + options.max_frames : total;
  int frame = options.frame + 1;
  for (; end < 0 || frame < end; ++frame) {
    const StereoLive::Read read = in.Next(&l, &r);
    if (read == StereoLive::Read::kEnd) break;
    if (read == StereoLive::Read::kRightEnded) {
      result.warnings.push_back(m.live_video_right + " ends before " + m.live_video + " (at frame " + std::to_string(frame) + ")");
      break;
    }
    const StereoRoiFrame f = tracker.Track(l, r);
    row(frame, f, false);
    ++frames;
    ++counts[static_cast<int>(f.left.status)];
    ms.push_back(f.ms);
    if (f.poi_valid) {
      ++valid;
      resid.push_back(std::max(f.left.residual, f.right.residual));
    }
    if (f.deformation_alarm) {
      ++alarms;
      if (first_alarm < 0) first_alarm = frame;
    }
    times.push_back(frame / fps);
    motion.push_back(f.poi_valid ? Eigen::Vector3d(f.poi_mm - ref.poi_mm) : Eigen::Vector3d::Constant(NAN));
    if (writer.isOpened()) {
      DrawFrame(&l, tracker, f, options.size, options.alarm);
      writer.write(l);
    }
    if (frames % 10 == 0) {
      progress.ThrowIfCancelled();
      const double frac = end > 0 ? static_cast<double>(frame - options.frame) / (end - options.frame) : 0.5;
      progress.Report(0.02 + 0.95 * frac, "frame " + std::to_string(frame) + (end > 0 ? " of " + std::to_string(end) : ""));
    }
  }
  writer.release();
  base::WriteFileAtomic(stage / "track.csv", csv.str());
  io::WriteImageAtomic(stage / "motion.png", MotionPlot(times, motion));
  json meta = {{"frame", options.frame},
               {"point_px", {poi.x(), poi.y()}},
               {"size_px", options.size},
               {"control_points", options.control_points},
               {"similarity", ToString(options.similarity)},
               {"alarm_non_affine", options.alarm},
               {"reference_poi_mm", {ref.poi_mm.x(), ref.poi_mm.y(), ref.poi_mm.z()}},
               {"reference_right_px", {ref.poi_right_px.x(), ref.poi_right_px.y()}},
               {"region_texture", texture},
               {"frames", frames},
               {"poi_valid_frames", valid},
               {"alarm_frames", alarms},
               {"first_alarm_frame", first_alarm},
               {"calibration", m.calibration},
               {"videos", {m.live_video, m.live_video_right}},
               {"frame_convention", "points in the unrectified left camera of each frame [mm]; pixels raw (distorted)"}};
  base::WriteFileAtomic(stage / "roi.json", meta.dump(2) + "\n");
  tx.Commit();
  for (const char* f : {"roi/track.csv", "roi/roi.json", "roi/motion.png"}) result.outputs.push_back(f);
  if (options.write_video) result.outputs.push_back("roi/grid.avi");
  auto& mt = result.metrics;
  mt["frames"] = frames;
  mt["frames_tracked"] = counts[0];
  mt["frames_recovered"] = counts[1];
  mt["frames_lost"] = counts[2];
  mt["poi_valid_fraction"] = static_cast<double>(valid) / frames;
  mt["alarm_frames"] = alarms;
  mt["first_alarm_frame"] = first_alarm;
  mt["stereo_frame_ms"] = base::Distribution(ms);
  mt["residual"] = base::Distribution(resid);
  mt["reference_poi_depth_mm"] = ref.poi_mm.z();
  mt["region_texture"] = texture;
  result.ok = true;
  char msg[240];
  std::snprintf(msg, sizeof(msg), "%d frames from %d: POI triangulated in %d, %d lost (left eye), %d with the deformation alarm; %.2f ms per stereo frame (median)",
                frames, options.frame, valid, counts[2], alarms, ms.empty() ? 0.0 : base::Median(ms));
  result.message = msg;
  if (alarms > 0)
    result.warnings.push_back("the tissue under the region deformed (first at frame " + std::to_string(first_alarm) +
                              "): the rigid tracking of the organ does not hold there — re-register");
  progress.Report(1.0, "done");
  return result;
}

std::vector<RoiTrackRow> ReadRoiTrack(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw base::IoError(path.string(), "cannot be read");
  std::string line;
  if (!std::getline(in, line) || line.rfind("frame,time_s,status_left,status_right,poi_x_mm", 0) != 0)
    throw base::FormatError(path.string(), "not a roi-track table (header)", "line 1");
  std::vector<RoiTrackRow> rows;
  int number = 1;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty()) continue;
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    if (cells.size() < 17) throw base::FormatError(path.string(), "too few columns", "line " + std::to_string(number));
    RoiTrackRow r;
    try {
      r.frame = std::stoi(cells[0]);
      r.time_s = std::stod(cells[1]);
      r.status_left = cells[2];
      r.status_right = cells[3];
      r.poi_valid = !cells[4].empty() && !cells[5].empty() && !cells[6].empty();
      if (r.poi_valid) r.poi_mm = Eigen::Vector3d(std::stod(cells[4]), std::stod(cells[5]), std::stod(cells[6]));
      if (!cells[7].empty() && !cells[8].empty()) r.poi_left_px = Eigen::Vector2d(std::stod(cells[7]), std::stod(cells[8]));
      if (!cells[9].empty() && !cells[10].empty()) r.poi_right_px = Eigen::Vector2d(std::stod(cells[9]), std::stod(cells[10]));
      if (!cells[15].empty()) r.non_affine = std::stod(cells[15]);
      r.alarm = cells[16] == "1";
    } catch (const std::exception&) {
      throw base::FormatError(path.string(), "not a number", "line " + std::to_string(number));
    }
    rows.push_back(r);
  }
  return rows;
}

}  // namespace resectar::track
