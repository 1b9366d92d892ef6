// `replay` (session.h): a recorded session re-rendered from its source video, poses and settings.
#include <algorithm>
#include <cstdio>
#include <map>
#include <set>

#include <Eigen/Core>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/sha256.h"
#include "core/base/staged_dir.h"
#include "core/geometry/rasterizer.h"
#include "core/base/report.h"
#include "core/base/stats.h"
#include "core/io/video.h"
#include "core/track/live.h"
#include "core/track/safety_layer.h"
#include "core/track/session.h"

namespace resectar::track {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// The calibration as OpenCV's K and distortion row (empty: none).
void CvCamera(const io::CameraIntrinsics& camera, cv::Mat* K, cv::Mat* D) {
  cv::eigen2cv(camera.K, *K);
  if (camera.distortion.size() > 0) cv::eigen2cv(Eigen::RowVectorXd(camera.distortion.transpose()), *D);
  else *D = cv::Mat();
}

}  // namespace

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
  cv::Mat K, D;
  CvCamera(camera, &K, &D);
  std::vector<cv::Point2d> px;
  cv::projectPoints(object, rvec, tvec, K, D, px);
  const int radius = std::max(4, frame->rows / 120);
  for (const cv::Point2d& p : px) {
    if (p.x < -radius || p.y < -radius || p.x > frame->cols + radius || p.y > frame->rows + radius) continue;
    const cv::Point c(cvRound(p.x), cvRound(p.y));
    cv::circle(*frame, c, radius + 2, cv::Scalar(20, 20, 20), cv::FILLED, cv::LINE_AA);
    cv::circle(*frame, c, radius, cv::Scalar(255, 255, 0), cv::FILLED, cv::LINE_AA);  // cyan: the marker's ink
  }
}

std::optional<SessionMarker> MarkerAt(const guide::OverlayScene& scene, const io::CameraIntrinsics& camera,
                                      const Eigen::Isometry3d& camera_from_reference, const Eigen::Vector2d& pixel,
                                      const guide::OverlayOptions& overlay, int frame) {
  if (scene.organ.F.rows() == 0) return std::nullopt;
  // The pixel's ray: undistorted to the normalised image plane, then into the reference frame.
  cv::Mat K, D;
  CvCamera(camera, &K, &D);
  std::vector<cv::Point2d> in = {{pixel.x(), pixel.y()}}, out;
  cv::undistortPoints(in, out, K, D);
  const Eigen::Isometry3d reference_from_camera = camera_from_reference.inverse();
  const Eigen::Vector3d eye = reference_from_camera.translation();
  const Eigen::Vector3d target = reference_from_camera * Eigen::Vector3d(out[0].x, out[0].y, 1.0);
  SessionMarker m;
  if (!geometry::FirstHit(scene.organ, eye, target, &m.point_mm)) return std::nullopt;
  m.frame = frame;
  m.pixel = pixel;
  for (const guide::OverlayRing& r : scene.rings) {
    if (!overlay.port.empty() && r.port != overlay.port) continue;
    for (const guide::RingLoop& loop : r.ring.loops) {
      for (std::size_t i = 0; i < loop.size(); ++i) {
        const Eigen::Vector3d a = loop[i], e = loop[(i + 1) % loop.size()] - a;
        const double t = e.squaredNorm() > 0 ? std::clamp((m.point_mm - a).dot(e) / e.squaredNorm(), 0.0, 1.0) : 0.0;
        const double dist = (a + t * e - m.point_mm).norm();
        if (m.ring_distance_mm < 0 || dist < m.ring_distance_mm) {
          m.ring_distance_mm = dist;
          m.tumour = r.tumour < static_cast<int>(scene.tumours.size()) ? scene.tumours[r.tumour].name : "";
        }
      }
    }
  }
  return m;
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

}  // namespace

struct SessionPlayer::Impl {
  RecordedSession s;
  std::vector<std::string> warnings;
  LiveCase live;
  fs::path video_path;
  std::unique_ptr<io::VideoReader> video;
  std::unique_ptr<guide::OverlayRenderer> renderer;
  json renderer_settings;
  bool camera = false;
  GuidanceLayers layers;  // the stereo layers, when the source is the case's live video
};

SessionPlayer::SessionPlayer(const fs::path& session_dir) : impl_(std::make_unique<Impl>()) {
  Impl& im = *impl_;
  im.s = ReadSession(session_dir);
  im.warnings = im.s.warnings;
  if (im.s.frames.empty()) throw base::InputError(im.s.dir.string() + ": the session recorded no complete frame");
  const fs::path& case_dir = im.s.case_dir;
  // The case as it was: every recorded hash still holds (else the overlay would not be the one
  // shown; the replay goes on and says so).
  for (const auto& [file, sha] : im.s.header.hashes.items()) {
    const fs::path p = case_dir / file;
    if (!fs::exists(p) || base::Sha256File(p) != sha.get<std::string>()) {
      im.warnings.push_back(file + " changed since the session was recorded: the replay draws the case's current one, not what was shown");
    }
  }
  im.live = LoadLiveCase(case_dir);
  // The source: the case's (or another) video, checked against its recorded hash, or the
  // camera's frames recorded into the session.
  im.camera = im.s.header.source_kind == "camera";
  if (im.camera) {
    im.video_path = im.s.dir / im.s.header.video;
  } else {
    im.video_path = fs::path(im.s.header.video).is_absolute() ? fs::path(im.s.header.video) : case_dir / im.s.header.video;
    if (!fs::exists(im.video_path)) throw base::IoError(im.video_path.string(), "the session's video is missing");
    if (!im.s.header.video_sha256.empty() && base::Sha256File(im.video_path) != im.s.header.video_sha256) {
      throw base::InputError(im.video_path.string() + ": the video is not the one recorded (its SHA-256 differs from session.json's)");
    }
  }
  if (!im.camera && IsCaseLiveVideo(case_dir, io::LoadCase(case_dir), im.video_path)) im.layers = GuidanceLayers(case_dir, true, true);
  im.video = std::make_unique<io::VideoReader>(io::VideoReader::OpenFile(im.video_path));
  const io::VideoInfo& info = im.video->info();
  if (info.width != im.live.camera.width || info.height != im.live.camera.height) {
    throw base::InputError(im.video_path.string() + " is " + std::to_string(info.width) + "×" + std::to_string(info.height) +
                           " but the calibration is for " + std::to_string(im.live.camera.width) + "×" +
                           std::to_string(im.live.camera.height));
  }
}

SessionPlayer::~SessionPlayer() = default;
const RecordedSession& SessionPlayer::session() const { return impl_->s; }
const std::vector<std::string>& SessionPlayer::warnings() const { return impl_->warnings; }
const fs::path& SessionPlayer::video_path() const { return impl_->video_path; }

cv::Mat SessionPlayer::Render(std::size_t row, ReplayVisualisation v, const ReplayLayers& layers) {
  Impl& im = *impl_;
  if (row >= im.s.frames.size()) throw base::InputError("replay: row " + std::to_string(row) + " is past the session's end");
  const SessionFrame& f = im.s.frames[row];
  // File sources are indexed by video frame, camera sources by recorded row.
  const std::int64_t source_index = im.camera ? static_cast<std::int64_t>(row) : f.frame;
  const std::int64_t at = im.video->position();
  if (source_index < at || source_index > at + 30) {
    im.video->Seek(source_index);
  }
  cv::Mat frame;
  while (im.video->position() <= source_index) {
    if (!im.video->Read(&frame)) return cv::Mat();
  }
  if (v == ReplayVisualisation::kNone) return frame;
  guide::OverlayOptions settings = im.s.SettingsAt(f.frame);
  if (v == ReplayVisualisation::kBlendingOnly) {
    settings.rings = false;
    settings.margin_wireframe = false;
  }
  settings.organ_wireframe = settings.organ_wireframe && layers.organ_wireframe;
  settings.margin_wireframe = settings.margin_wireframe && layers.margin_wireframe;
  settings.tumours = settings.tumours && layers.tumours;
  settings.rings = settings.rings && layers.rings;
  settings.legend = settings.legend && layers.legend;
  const json wanted = OverlaySettingsJson(settings);
  if (!im.renderer || wanted != im.renderer_settings) {
    im.renderer = std::make_unique<guide::OverlayRenderer>(im.live.scene, im.live.camera, settings);
    im.renderer_settings = wanted;
  }
  guide::OverlayStatus st;
  st.confident = f.status == TrackStatus::kTracking;
  st.text = StatusText(f.AsTrackResult());
  im.renderer->Draw(&frame, f.camera_from_reference, st);
  if (st.confident && layers.markers) DrawSessionMarkers(&frame, im.live.camera, f.camera_from_reference, im.s.markers, f.frame);
  im.layers.Draw(f.frame, &frame, nullptr, settings.safety, settings.deformation_alarm);
  return frame;
}

ReplayResult RunReplay(const ReplayOptions& options, const base::Progress& progress) {
  base::CheckOptions(options, "replay");
  ReplayResult result;
  progress.Report(0.0, "reading the session");
  SessionPlayer player(options.session);
  const RecordedSession& s = player.session();
  result.warnings = player.warnings();
  const fs::path& case_dir = s.case_dir;
  for (const char* f : {"session.json", "frames.csv", "events.jsonl"}) {
    if (fs::exists(s.dir / f)) result.inputs.push_back(Rel(s.dir / f, case_dir));
  }
  result.inputs.push_back(Rel(player.video_path(), case_dir));
  const int last_frame = s.frames.back().frame;
  for (int f : options.frames) {
    if (f > last_frame) {
      throw base::InputError("--frames " + std::to_string(f) + " is past the session's last recorded frame (" +
                             std::to_string(last_frame) + ")");
    }
  }
  const fs::path out_dir = options.out.empty() ? s.dir / "replay" : fs::absolute(options.out);
  base::ResultTransaction tx("replay");
  const fs::path stage = tx.Stage(out_dir);
  cv::VideoWriter writer;
  if (options.write_video) {
    writer.open((stage / "replay.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                s.header.fps > 0 ? s.header.fps : 25.0, cv::Size(s.header.width, s.header.height));
    if (!writer.isOpened()) throw base::IoError((stage / "replay.avi").string(), "cannot open a Motion JPEG writer");
  }
  const std::set<int> pngs(options.frames.begin(), options.frames.end());
  auto want_png = [&](int frame) { return pngs.count(frame) || (options.every > 0 && frame % options.every == 0); };
  auto write_png = [&](int frame, const cv::Mat& image) {
    char name[48];
    std::snprintf(name, sizeof(name), "frame_%06d.png", frame);
    if (!cv::imwrite((stage / name).string(), image)) throw base::IoError((stage / name).string(), "cannot write the PNG");
  };
  int identical = 0, differing = 0, compared = 0, replayed = 0, repeated = 0, written_png = 0, drawn = 0;
  std::vector<int> first_differing;
  const bool camera = s.header.source_kind == "camera";
  cv::Mat shown;
  for (std::size_t row = 0; row < s.frames.size(); ++row) {
    const SessionFrame& f = s.frames[row];
    // Frames dropped live (a gap in a file's indices): the screen kept the last frame shown.
    if (!camera && row > 0 && !shown.empty()) {
      for (int gap = s.frames[row - 1].frame + 1; gap < f.frame; ++gap) {
        if (writer.isOpened()) writer.write(shown);
        if (want_png(gap)) {
          write_png(gap, shown);
          ++written_png;
        }
        ++repeated;
      }
    }
    cv::Mat frame = player.Render(row, options.visualisation);
    if (frame.empty()) {
      result.warnings.push_back(player.video_path().string() + " ended before the session's frame " + std::to_string(f.frame));
      break;
    }
    drawn += options.visualisation != ReplayVisualisation::kNone && f.status == TrackStatus::kTracking;
    if (options.visualisation == ReplayVisualisation::kRecorded && f.shown != 0) {
      ++compared;
      if (ImageFingerprint(frame) == f.shown) {
        ++identical;
      } else {
        ++differing;
        if (first_differing.size() < 10) first_differing.push_back(f.frame);
      }
    }
    if (writer.isOpened()) writer.write(frame);
    if (want_png(f.frame)) {
      write_png(f.frame, frame);
      ++written_png;
    }
    shown = frame;
    ++replayed;
    if (row % 10 == 0) {
      progress.ThrowIfCancelled();
      progress.Report(0.05 + 0.9 * static_cast<double>(row + 1) / s.frames.size(),
                      "frame " + std::to_string(f.frame + 1) + " of " + std::to_string(last_frame + 1));
    }
  }
  writer.release();
  // The markers' distances to the rings, as recorded.
  std::vector<double> ring_distance;
  json markers = json::array();
  for (const SessionMarker& m : s.markers) {
    markers.push_back({{"frame", m.frame}, {"pixel", {m.pixel.x(), m.pixel.y()}}, {"point_mm", {m.point_mm.x(), m.point_mm.y(), m.point_mm.z()}},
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
