// `replay` (session.h): a recorded session re-rendered from its source video, poses and settings.
#include <algorithm>
#include <cstdio>
#include <map>
#include <set>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/sha256.h"
#include "core/base/staged_dir.h"
#include "core/base/report.h"
#include "core/base/stats.h"
#include "core/io/video.h"
#include "core/track/live.h"
#include "core/track/session.h"

namespace resectar::track {

namespace fs = std::filesystem;
using nlohmann::json;

void DrawSessionMarkers(cv::Mat* frame, const io::CameraIntrinsics& camera, const Eigen::Isometry3d& camera_from_reference,
                        const std::vector<SessionMarker>& markers, int up_to_frame) {
  std::vector<cv::Point3d> object;
  for (const SessionMarker& m : markers) {
    if (m.frame > up_to_frame) continue;
    const Eigen::Vector3d c = camera_from_reference * m.point_mm;
    if (c.z() <= 1e-6) continue;  // behind the camera
    object.emplace_back(m.point_mm.x(), m.point_mm.y(), m.point_mm.z());
  }
  if (object.empty()) return;
  const Eigen::AngleAxisd aa(camera_from_reference.linear());
  const Eigen::Vector3d r = aa.angle() * aa.axis(), t = camera_from_reference.translation();
  cv::Mat rvec = (cv::Mat_<double>(3, 1) << r.x(), r.y(), r.z()), tvec = (cv::Mat_<double>(3, 1) << t.x(), t.y(), t.z());
  cv::Mat K(3, 3, CV_64F), D(1, static_cast<int>(camera.distortion.size()), CV_64F);
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) K.at<double>(a, b) = camera.K(a, b);
  for (int i = 0; i < camera.distortion.size(); ++i) D.at<double>(0, i) = camera.distortion[i];
  std::vector<cv::Point2d> px;
  cv::projectPoints(object, rvec, tvec, K, camera.distortion.size() > 0 ? D : cv::Mat(), px);
  const int radius = std::max(4, frame->rows / 120);
  for (const cv::Point2d& p : px) {
    if (p.x < -radius || p.y < -radius || p.x > frame->cols + radius || p.y > frame->rows + radius) continue;
    const cv::Point c(cvRound(p.x), cvRound(p.y));
    cv::circle(*frame, c, radius + 2, cv::Scalar(20, 20, 20), cv::FILLED, cv::LINE_AA);
    cv::circle(*frame, c, radius, cv::Scalar(255, 255, 0), cv::FILLED, cv::LINE_AA);  // cyan: the marker's ink
  }
}

void ReplayOptions::Declare(base::OptionSet& set) {
  set.Path("session", session, "recorded session folder (CASE/sessions/<UTC>)", true);
  set.Path("out", out, "output folder (default: SESSION/replay)");
  set.Enum("visualisation", visualisation,
           {{ReplayVisualisation::kRecorded, "tav"}, {ReplayVisualisation::kBlendingOnly, "tb"}, {ReplayVisualisation::kNone, "none"}},
           "tav: as recorded (Tool Access Visualisation with the blended tumours); tb: the blended tumours only; none: "
           "nothing of the model");
  set.IntList("frames", frames, "also write these video frames as PNG (comma-separated)", base::AtLeast(0));
  set.Int("every", every, "", "also write every Nth frame as PNG (0 = none)", base::AtLeast(0));
  set.NoFlag("video", write_video, "no replay video, PNG frames only");
}

bool ReplayOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!session.empty(), "--session: give a recorded session folder");
  RESECTAR_CHECK_OPTION(every >= 0);
  return true;
}

namespace {

std::string Rel(const fs::path& p, const fs::path& base) {
  if (base::IsInside(p, base)) return fs::relative(p, base).generic_string();
  return p.string();
}

guide::OverlayOptions ForVisualisation(guide::OverlayOptions o, ReplayVisualisation v) {
  if (v == ReplayVisualisation::kBlendingOnly) {
    o.rings = false;
    o.margin_wireframe = false;
  }
  return o;
}

}  // namespace

ReplayResult RunReplay(const ReplayOptions& options, const base::Progress& progress) {
  base::CheckOptions(options, "replay");
  ReplayResult result;
  progress.Report(0.0, "reading the session");
  const RecordedSession s = ReadSession(options.session);
  result.warnings = s.warnings;
  if (s.frames.empty()) throw base::InputError(s.dir.string() + ": the session recorded no complete frame");
  const fs::path& case_dir = s.case_dir;
  for (const char* f : {"session.json", "frames.csv", "events.jsonl"}) {
    if (fs::exists(s.dir / f)) result.inputs.push_back(Rel(s.dir / f, case_dir));
  }
  // The case as it was: every recorded hash still holds (else the overlay would not be the
  // one shown; the replay goes on and says so).
  std::vector<std::string> changed;
  for (const auto& [file, sha] : s.header.hashes.items()) {
    const fs::path p = case_dir / file;
    if (!fs::exists(p) || base::Sha256File(p) != sha.get<std::string>()) changed.push_back(file);
  }
  for (const auto& f : changed) {
    result.warnings.push_back(f + " changed since the session was recorded: the replay draws the case's current one, not what was shown");
  }
  LiveCase live = LoadLiveCase(case_dir);
  // The source: the case's (or another) video, checked against its recorded hash, or the
  // camera's frames recorded into the session.
  fs::path video_path;
  if (s.header.source_kind == "camera") {
    video_path = s.dir / s.header.video;
  } else {
    video_path = fs::path(s.header.video).is_absolute() ? fs::path(s.header.video) : case_dir / s.header.video;
    if (!fs::exists(video_path)) throw base::IoError(video_path.string(), "the session's video is missing");
    if (!s.header.video_sha256.empty() && base::Sha256File(video_path) != s.header.video_sha256) {
      throw base::InputError(video_path.string() + ": the video is not the one recorded (its SHA-256 differs from session.json's)");
    }
  }
  io::VideoReader video = io::VideoReader::OpenFile(video_path);
  result.inputs.push_back(Rel(video_path, case_dir));
  const io::VideoInfo info = video.info();
  if (info.width != live.camera.width || info.height != live.camera.height) {
    throw base::InputError(video_path.string() + " is " + std::to_string(info.width) + "×" + std::to_string(info.height) +
                           " but the calibration is for " + std::to_string(live.camera.width) + "×" +
                           std::to_string(live.camera.height));
  }
  const bool camera = s.header.source_kind == "camera";
  const int last_frame = s.frames.back().frame;
  for (int f : options.frames) {
    if (f > last_frame) {
      throw base::InputError("--frames " + std::to_string(f) + " is past the session's last recorded frame (" +
                             std::to_string(last_frame) + ")");
    }
  }
  std::map<int, const SessionFrame*> by_frame;
  for (const SessionFrame& f : s.frames) by_frame[f.frame] = &f;

  const fs::path out_dir = options.out.empty() ? s.dir / "replay" : fs::absolute(options.out);
  base::ResultTransaction tx("replay");
  const fs::path stage = tx.Stage(out_dir);
  cv::VideoWriter writer;
  if (options.write_video) {
    writer.open((stage / "replay.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                s.header.fps > 0 ? s.header.fps : 25.0, cv::Size(info.width, info.height));
    if (!writer.isOpened()) throw base::IoError((stage / "replay.avi").string(), "cannot open a Motion JPEG writer");
  }
  const std::set<int> pngs(options.frames.begin(), options.frames.end());
  std::unique_ptr<guide::OverlayRenderer> renderer;
  json renderer_settings;
  cv::Mat frame, shown;
  int identical = 0, differing = 0, compared = 0, replayed = 0, repeated = 0, written_png = 0, drawn = 0;
  std::vector<int> first_differing;
  int index = 0;          // the source frame (file: the video frame; camera: the recorded row)
  std::size_t row = 0;    // camera sources: the next recorded row
  while (true) {
    const SessionFrame* f = nullptr;
    if (camera) {
      if (row >= s.frames.size()) break;
      f = &s.frames[row];
    } else {
      if (index > last_frame) break;
      const auto it = by_frame.find(index);
      if (it != by_frame.end()) f = it->second;
    }
    if (!video.Read(&frame)) {
      result.warnings.push_back(video_path.string() + " ended at frame " + std::to_string(index) + ", before the session's last frame");
      break;
    }
    const int video_frame = camera ? f->frame : index;
    if (f) {
      guide::OverlayOptions settings = s.SettingsAt(f->frame);
      if (options.visualisation != ReplayVisualisation::kNone) {
        settings = ForVisualisation(settings, options.visualisation);
        const json wanted = OverlaySettingsJson(settings);
        if (!renderer || wanted != renderer_settings) {
          renderer = std::make_unique<guide::OverlayRenderer>(live.scene, live.camera, settings);
          renderer_settings = wanted;
        }
        guide::OverlayStatus st;
        st.confident = f->status == TrackStatus::kTracking;
        st.text = StatusText(f->AsTrackResult());
        renderer->Draw(&frame, f->camera_from_reference, st);
        if (st.confident) DrawSessionMarkers(&frame, live.camera, f->camera_from_reference, s.markers, f->frame);
        drawn += st.confident;
      }
      if (options.visualisation == ReplayVisualisation::kRecorded && f->shown != 0) {
        ++compared;
        if (ImageFingerprint(frame) == f->shown) {
          ++identical;
        } else {
          ++differing;
          if (first_differing.size() < 10) first_differing.push_back(f->frame);
        }
      }
      frame.copyTo(shown);  // what the screen held until the next frame (Read may reuse `frame`)
      ++replayed;
      ++row;
    } else {
      ++repeated;  // dropped live: the screen kept the last frame
    }
    const cv::Mat& out = f || shown.empty() ? frame : shown;
    if (writer.isOpened()) writer.write(out);
    if (pngs.count(video_frame) || (options.every > 0 && video_frame % options.every == 0)) {
      char name[48];
      std::snprintf(name, sizeof(name), "frame_%06d.png", video_frame);
      if (!cv::imwrite((stage / name).string(), out)) throw base::IoError((stage / name).string(), "cannot write the PNG");
      ++written_png;
    }
    ++index;
    if (index % 10 == 0) {
      progress.ThrowIfCancelled();
      progress.Report(0.05 + 0.9 * std::min(1.0, static_cast<double>(video_frame + 1) / (last_frame + 1)),
                      "frame " + std::to_string(video_frame + 1) + " of " + std::to_string(last_frame + 1));
    }
  }
  writer.release();
  // The markers' distances to the rings, as recorded.
  std::vector<double> ring_distance;
  json markers = json::array();
  for (const SessionMarker& m : s.markers) {
    markers.push_back({{"frame", m.frame}, {"point_mm", {m.point_mm.x(), m.point_mm.y(), m.point_mm.z()}},
                       {"ring_distance_mm", m.ring_distance_mm}, {"tumour", m.tumour}});
    if (m.ring_distance_mm >= 0) ring_distance.push_back(m.ring_distance_mm);
  }
  base::WriteFileAtomic(stage / "markers.json", json({{"markers", markers}}).dump(1) + "\n");
  tx.Commit();
  for (const auto& e : fs::directory_iterator(out_dir)) {
    if (e.path().filename().string()[0] != '.') result.outputs.push_back(Rel(e.path(), case_dir));
  }
  std::sort(result.outputs.begin(), result.outputs.end());
  static const char* kNames[] = {"tav", "tb", "none"};
  auto& mt = result.metrics;
  mt["session"] = Rel(s.dir, case_dir);
  mt["visualisation"] = kNames[static_cast<int>(options.visualisation)];
  mt["frames_recorded"] = static_cast<int>(s.frames.size());
  mt["frames_replayed"] = replayed;
  mt["frames_repeated"] = repeated;
  mt["frames_with_model"] = drawn;
  mt["png_frames"] = written_png;
  mt["cut_short"] = s.cut_short;
  mt["markers"] = static_cast<int>(s.markers.size());
  if (!ring_distance.empty()) mt["marker_ring_distance_mm"] = base::Distribution(ring_distance);
  mt["notes"] = static_cast<int>(std::count_if(s.events.begin(), s.events.end(), [](const SessionEvent& e) { return e.type == "note"; }));
  mt["settings_changes"] =
      static_cast<int>(std::count_if(s.events.begin(), s.events.end(), [](const SessionEvent& e) { return e.type == "settings"; })) - 1;
  char msg[200];
  if (options.visualisation == ReplayVisualisation::kRecorded) {
    mt["frames_compared"] = compared;
    mt["frames_identical"] = identical;
    mt["frames_differing"] = differing;
    mt["first_differing_frames"] = first_differing;
    std::snprintf(msg, sizeof msg, "%d frames replayed as recorded: %d of %d identical to what was shown", replayed, identical, compared);
    if (differing > 0) {
      result.warnings.push_back(std::to_string(differing) + " frame(s) differ from what was shown live (first: frame " +
                                std::to_string(first_differing.front()) + ")");
    }
  } else {
    std::snprintf(msg, sizeof msg, "%d frames replayed with %s", replayed, kNames[static_cast<int>(options.visualisation)]);
  }
  result.message = msg;
  if (s.cut_short) result.message += " (the session was cut short)";
  result.ok = true;
  progress.Report(1.0, "done");
  return result;
}

}  // namespace resectar::track
