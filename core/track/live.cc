#include "core/track/live.h"

#include "core/base/stats.h"
#include "core/base/staged_dir.h"
#include "core/base/option_set.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <atomic>
#include <deque>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/io/case_manifest.h"
#include "core/io/colmap_model.h"
#include "core/io/mesh_io.h"
#include "core/io/parse_util.h"
#include "core/io/point_cloud.h"
#include "core/io/video.h"
#include "core/base/sha256.h"
#include "core/recon/reconstruct.h"
#include "core/track/safety_layer.h"
#include "core/track/session.h"
#include "core/reg/register_case.h"

namespace resectar::track {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

void DeclareOverlayOptions(base::OptionSet& set, guide::OverlayOptions& o) {
  set.String("port", o.port, "draw the rings from this port (ports.json name; empty: every port)");
  set.Double("tumour-alpha", o.tumour_alpha, "", "opacity of the blended tumours", {0, 1});
  set.Double("wire-alpha", o.wire_alpha, "", "opacity of the organ and margin wireframes", {0, 1});
  set.NoFlag("organ-wireframe", o.organ_wireframe, "do not draw the organ's wireframe");
  set.NoFlag("margin-wireframe", o.margin_wireframe, "do not draw the margins' wireframes");
  set.NoFlag("legend", o.legend, "do not draw the legend");
  set.NoFlag("tumours", o.tumours, "do not draw the blended tumours");
  set.NoFlag("rings", o.rings, "do not draw the guidance rings (tumour blending only)");
  set.Flag("safety", o.safety,
           "draw safety-volume's safety layer (safety/: the area, its volume, the distance gauge); `overlay` then "
           "shows both eyes of a stereo case side by side");
  set.NoFlag("alarm", o.deformation_alarm, "do not draw roi-track's deformation alarm (roi/)");
}

void TrackCaseOptions::Declare(base::OptionSet& set) {
  set.Path("video", video, "video file (default: the case's live video)");
  set.Int("camera", camera, "", "camera device /dev/videoN instead of a file (-1: none)", {-1, 255});
  set.Flag("realtime", realtime, "pace a file at its frame rate, dropping frames when behind (as a camera)");
  set.Double("realtime-fps", realtime_fps, "1/s", "with --realtime, offer the frames at this rate (0: the file's)",
             {0, 1000});
  set.Int("max-frames", max_frames, "", "stop after this many frames (0 = all)", base::AtLeast(0));
  set.NoFlag("composite", composite, "track only, without compositing the overlay");
  set.Flag("record", record, "record the session (source, poses, settings, the frames shown) into sessions/<UTC>/");
  set.String("note", note, "with --record: a note stored with the session");
  set.NoFlag("background", database.background, "no features of the surroundings (organ moves relative to them)");
  set.Int("db-features", database.features_per_keyframe, "", "ORB features per keyframe in the database",
          base::AtLeast(50));
  set.Int("db-detect-width", database.detect_max_width, "px",
          "keyframes are downscaled to at most this width for detection", base::AtLeast(160));
  set.Int("detect-width", tracker.detect_max_width, "px", "live frames are downscaled to at most this width for detection",
          base::AtLeast(160));
  set.NoFlag("prior", tracker.use_prior, "match every frame against the whole database (no prior pose)");
  set.Int("features", tracker.features, "", "ORB features per live frame", base::AtLeast(50));
  set.Double("ratio", tracker.ratio, "", "Lowe's ratio test", {0.01, 0.99});
  set.Double("ransac-px", tracker.ransac_px, "px", "RANSAC inlier threshold", {0.1, 50});
  set.Int("min-inliers", tracker.min_guided_inliers, "", "inliers after guided matching needed for a confident pose",
          base::AtLeast(0));
  set.Double("max-pose-sigma-px", tracker.max_pose_sigma_px, "px",
             "the pose's standard deviation at the organ allowed for a confident pose", {0.01, 1e9});
  set.Int("min-organ-inliers", tracker.min_organ_inliers, "", "of them, on the organ", base::AtLeast(0));
  set.Double("min-inlier-ratio", tracker.min_inlier_ratio, "",
             "RANSAC inliers / first matches needed for a confident pose", {0, 1});
  set.Int("min-ransac-inliers", tracker.min_inliers, "", "RANSAC inliers among the first matches needed for a confident pose",
          base::AtLeast(6));
  set.Double("max-reprojection-px", tracker.max_reprojection_px, "px", "RMS reprojection error allowed for a confident pose",
             {0.01, 100});
  DeclareOverlayOptions(set, overlay);
}

void OverlayCaseOptions::Declare(base::OptionSet& set) {
  set.IntList("frames", frames, "also write these frames as PNG (comma-separated indices)", base::AtLeast(0));
  set.Int("every", every, "", "also write every Nth frame as PNG (0 = none)", base::AtLeast(0));
  set.NoFlag("video", write_video, "no overlay video, PNG frames only");
  DeclareOverlayOptions(set, overlay);
}

bool TrackCaseOptions::Check() const {
  RESECTAR_CHECK_OPTION(max_frames >= 0 && camera >= -1 && realtime_fps >= 0);
  RESECTAR_CHECK_OPTION_MSG(video.empty() || camera < 0, "--video and --camera exclude each other");
  RESECTAR_CHECK_OPTION_MSG(note.empty() || record, "--note needs --record");
  return tracker.Check() && database.Check() && overlay.Check();
}

bool OverlayCaseOptions::Check() const {
  RESECTAR_CHECK_OPTION(every >= 0);
  for (int f : frames) RESECTAR_CHECK_OPTION(f >= 0);
  return overlay.Check();
}

std::string StatusText(const TrackResult& r) {
  char buf[160];
  if (r.status == TrackStatus::kTracking) {
    std::snprintf(buf, sizeof(buf), "tracking - %d inliers (%d on the organ), %.1f px", r.inliers, r.organ_inliers,
                  r.reprojection_px);
  } else if (r.status == TrackStatus::kLowConfidence) {
    std::snprintf(buf, sizeof(buf), "low confidence (%d inliers, %d on the organ)", r.inliers, r.organ_inliers);
  } else {
    std::snprintf(buf, sizeof(buf), "tracking lost (%d matches)", r.matches);
  }
  return buf;
}

namespace {

std::string Relative(const fs::path& p, const fs::path& case_dir) {
  std::error_code ec;
  if (base::IsInside(p, case_dir)) return fs::relative(p, case_dir, ec).generic_string();
  return p.string();
}

}  // namespace

LiveCase LoadLiveCase(const fs::path& case_dir) {
  const io::CaseManifest m = io::LoadCase(case_dir);
  LiveCase live;
  const reg::RegistrationRecord rec = reg::ReadRegistration(case_dir);
  live.scale = rec.scale;
  const fs::path dir = case_dir / rec.dir;
  live.camera = io::ReadCalibration(case_dir / m.calibration).left;
  live.inputs.push_back(m.calibration);
  live.scene.organ = io::ReadMesh(dir / "organ.vtp").mesh;
  live.inputs.push_back(rec.dir + "/result.json");
  live.inputs.push_back(rec.dir + "/organ.vtp");
  std::vector<std::string> names;
  for (std::size_t i = 0; i < m.tumours.size(); ++i) {
    guide::OverlayTumour t;
    t.name = m.tumours[i].name;
    t.margin_mm = m.tumours[i].margin_mm;
    for (const char* stem : {"tumour", "margin"}) {
      const fs::path p = dir / io::StructureFileName(stem, i);
      if (!fs::exists(p)) {
        throw base::InputError(p.string() + " is missing: the registration has fewer tumours than case.json; run "
                               "resectar register --case " + case_dir.string() + " again");
      }
      (std::string(stem) == "tumour" ? t.tumour : t.margin) = io::ReadMesh(p).mesh;
      live.inputs.push_back(rec.dir + "/" + io::StructureFileName(stem, i));
    }
    names.push_back(t.name);
    live.scene.tumours.push_back(std::move(t));
  }
  const fs::path rings = dir / "rings.json";
  if (fs::exists(rings)) {
    json j;
    try {
      j = json::parse(base::ReadFileBytes(rings));
    } catch (const json::exception& e) {
      throw base::FormatError(rings.string(), std::string("invalid JSON: ") + e.what());
    }
    live.scene.rings = guide::RingsFromJson(j, names, rings.string());
    live.inputs.push_back(rec.dir + "/rings.json");
  } else {
    std::string why;
    const std::vector<io::Port> ports = reg::PortsInReferenceFrame(case_dir, rec.scale, &why);
    if (ports.empty()) {
      live.warnings.push_back("no guidance rings: " + why);
    } else {
      live.warnings.push_back(rings.string() + " is missing (a registration from an older version): rings computed now");
      live.scene.rings = guide::ComputeRings(live.scene.organ, live.scene.tumours, ports);
    }
  }
  return live;
}

FeatureDatabase BuildCaseDatabase(const fs::path& case_dir, const LiveCase& live, const DatabaseOptions& options,
                                  std::vector<std::string>* inputs) {
  const fs::path kf_path = case_dir / "keyframes" / "keyframes.json";
  if (!fs::exists(kf_path)) {
    throw base::InputError(kf_path.string() + " is missing: run resectar reconstruct --case " + case_dir.string() + " first");
  }
  const std::vector<recon::KeyframeRecord> keyframes = recon::ReadKeyframes(case_dir);
  const Eigen::Matrix3d K = recon::ReadKeyframeCamera(case_dir, live.camera.K).K;
  if (inputs) inputs->push_back("keyframes/keyframes.json");
  std::vector<DatabaseView> views;
  for (const recon::KeyframeRecord& k : keyframes) {
    const fs::path p = case_dir / k.image;
    DatabaseView v;
    v.image = cv::imread(p.string(), cv::IMREAD_COLOR);
    if (v.image.empty()) throw base::IoError(p.string(), "the keyframe image is missing or cannot be decoded");
    v.camera_from_reference = k.camera_from_world;
    v.camera_from_reference.translation() *= live.scale;
    views.push_back(std::move(v));
  }
  // The surroundings: the dense cloud is far denser than the sparse SfM points, so more
  // keyframe features find a 3D point.
  std::vector<Eigen::Vector3d> background;
  if (options.background) {
    const fs::path dense = case_dir / "cloud" / "dense.ply";
    if (fs::exists(dense)) {
      const io::PointCloud cloud = io::ReadPointCloud(dense);
      background.reserve(cloud.points.rows());
      for (Eigen::Index i = 0; i < cloud.points.rows(); ++i) background.push_back(live.scale * cloud.points.row(i).transpose());
      if (inputs) inputs->push_back("cloud/dense.ply");
    } else if (fs::exists(case_dir / "sfm" / "sparse" / "0")) {
      const io::ColmapModel model = io::ReadColmapModel(case_dir / "sfm" / "sparse" / "0");
      for (const auto& [id, p] : model.points) background.push_back(live.scale * p.xyz);
      if (inputs) inputs->push_back("sfm/sparse/0");
    }
  }
  return BuildFeatureDatabase(views, K, live.scene.organ, background, options);
}

namespace {

// Frames from the decoder thread. Fast mode: the decoder waits for room (one frame ahead);
// real-time mode: it never waits, a newer frame replaces one not yet taken (dropped).
class FrameQueue {
 public:
  struct Item {
    cv::Mat image;
    int frame = 0;
    double time_s = 0.0;
    Clock::time_point arrived;   // decoded and available (paced in real time)
    Clock::time_point taken;     // the detection stage took it
    FrameFeatures features;
    double detect_ms = 0.0;
  };
  explicit FrameQueue(bool drop) : drop_(drop) {}
  void Push(Item item) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (drop_) {
      while (!items_.empty()) {
        items_.pop_front();
        ++dropped_;
      }
    } else {
      room_.wait(lock, [&] { return items_.size() < 1 || stop_; });
      if (stop_) return;
    }
    items_.push_back(std::move(item));
    ready_.notify_one();
  }
  bool Pop(Item* item) {
    std::unique_lock<std::mutex> lock(mutex_);
    ready_.wait(lock, [&] { return !items_.empty() || done_ || stop_; });
    if (items_.empty() || stop_) return false;
    *item = std::move(items_.front());
    items_.pop_front();
    room_.notify_one();
    return true;
  }
  void Finish() {
    std::lock_guard<std::mutex> lock(mutex_);
    done_ = true;
    ready_.notify_all();
  }
  void Stop() {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
    room_.notify_all();
    ready_.notify_all();
  }
  int dropped() {
    std::lock_guard<std::mutex> lock(mutex_);
    return dropped_;
  }

 private:
  bool drop_;
  std::mutex mutex_;
  std::condition_variable ready_, room_;
  std::deque<Item> items_;
  bool done_ = false, stop_ = false;
  int dropped_ = 0;
};

void WritePosesCsv(const fs::path& path, const std::vector<TrackedFrame>& rows) {
  std::ostringstream o;
  o << "frame,time_s,status,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz,inliers,reprojection_px,ransac_inliers,"
       "organ_inliers,matches,latency_ms,pose_sigma_px\n";
  char buf[64];
  for (const TrackedFrame& r : rows) {
    o << r.frame << ',';
    std::snprintf(buf, sizeof(buf), "%.6f", r.time_s);
    o << buf << ',' << ToString(r.status);
    const Eigen::Matrix3d& R = r.camera_from_reference.linear();
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        std::snprintf(buf, sizeof(buf), ",%.17g", R(a, b));  // exact: `overlay` redraws bit for bit what was shown
        o << buf;
      }
    for (int a = 0; a < 3; ++a) {
      std::snprintf(buf, sizeof(buf), ",%.17g", r.camera_from_reference.translation()[a]);
      o << buf;
    }
    std::snprintf(buf, sizeof(buf), ",%d,%.17g,%d,%d,%d,%.3f,%.4g\n", r.inliers, r.reprojection_px, r.ransac_inliers,
                  r.organ_inliers, r.matches, r.latency_ms, std::isfinite(r.pose_sigma_px) ? r.pose_sigma_px : -1.0);
    o << buf;
  }
  base::WriteFileAtomic(path, o.str());
}


}  // namespace

std::vector<TrackedFrame> ReadTrackedPoses(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw base::IoError(path.string(), "cannot open the tracked poses (run resectar track first)");
  std::string line;
  std::vector<TrackedFrame> rows;
  int line_no = 0;
  if (!std::getline(in, line)) throw base::FormatError(path.string(), "empty file");
  ++line_no;
  if (line.rfind("frame,time_s,status", 0) != 0) throw base::FormatError(path.string(), "line 1: not a tracking poses header");
  while (std::getline(in, line)) {
    ++line_no;
    if (io::internal::Trim(line).empty()) continue;
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    const std::string where = "line " + std::to_string(line_no);
    if (cells.size() < 17) throw base::FormatError(path.string(), where + ": " + std::to_string(cells.size()) + " columns, expected 21");
    TrackedFrame r;
    std::int64_t iv = 0;
    double dv = 0;
    if (!io::internal::ParseInt64(cells[0], &iv) || iv < 0) throw base::FormatError(path.string(), where + ": bad frame index");
    r.frame = static_cast<int>(iv);
    if (!io::internal::ParseDouble(cells[1], &r.time_s)) throw base::FormatError(path.string(), where + ": bad time_s");
    if (cells[2] == "tracking") r.status = TrackStatus::kTracking;
    else if (cells[2] == "low_confidence") r.status = TrackStatus::kLowConfidence;
    else if (cells[2] == "lost") r.status = TrackStatus::kLost;
    else throw base::FormatError(path.string(), where + ": unknown status \"" + cells[2] + "\"");
    double v[12];
    for (int k = 0; k < 12; ++k) {
      if (!io::internal::ParseDouble(cells[3 + k], &v[k])) throw base::FormatError(path.string(), where + ": bad pose value");
    }
    Eigen::Matrix3d R;
    R << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
    if ((R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-4 || R.determinant() < 0) {
      throw base::FormatError(path.string(), where + ": the rotation is not a rotation");
    }
    r.camera_from_reference.linear() = R;
    r.camera_from_reference.translation() = Eigen::Vector3d(v[9], v[10], v[11]);
    if (!io::internal::ParseInt64(cells[15], &iv)) throw base::FormatError(path.string(), where + ": bad inliers");
    r.inliers = static_cast<int>(iv);
    if (!io::internal::ParseDouble(cells[16], &r.reprojection_px)) throw base::FormatError(path.string(), where + ": bad reprojection_px");
    if (cells.size() >= 21) {
      if (io::internal::ParseInt64(cells[17], &iv)) r.ransac_inliers = static_cast<int>(iv);
      if (io::internal::ParseInt64(cells[18], &iv)) r.organ_inliers = static_cast<int>(iv);
      if (io::internal::ParseInt64(cells[19], &iv)) r.matches = static_cast<int>(iv);
      if (io::internal::ParseDouble(cells[20], &dv)) r.latency_ms = dv;
    }
    if (cells.size() >= 22 && io::internal::ParseDouble(cells[21], &dv)) {
      r.pose_sigma_px = dv < 0 ? std::numeric_limits<double>::infinity() : dv;
    }
    rows.push_back(r);
  }
  return rows;
}

TrackSource ReadTrackSource(const fs::path& case_dir) {
  const fs::path p = case_dir / "tracking" / "source.json";
  if (!fs::exists(p)) throw base::InputError(p.string() + " is missing: run resectar track --case " + case_dir.string() + " first");
  try {
    const json j = json::parse(base::ReadFileBytes(p));
    TrackSource s;
    s.video = j.at("video").get<std::string>();
    s.frame_count = j.at("frame_count").get<int>();
    s.fps = j.at("fps").get<double>();
    return s;
  } catch (const json::exception& e) {
    throw base::FormatError(p.string(), std::string("invalid: ") + e.what());
  }
}

bool IsCaseLiveVideo(const fs::path& case_dir, const io::CaseManifest& m, const fs::path& video) {
  if (m.live_video.empty()) return false;
  std::error_code ec;
  const fs::path a = fs::weakly_canonical(video.is_absolute() ? video : fs::absolute(video), ec);
  const fs::path b = fs::weakly_canonical(fs::absolute(case_dir / m.live_video), ec);
  return !ec && a == b;
}

LiveResult RunTrack(const fs::path& case_dir, const TrackCaseOptions& options, const base::Progress& progress) {
  base::CheckOptions(options, "track");
  const io::CaseManifest m = io::LoadCase(case_dir);
  LiveResult result;
  progress.Report(0.0, "reading the registration");
  LiveCase live = LoadLiveCase(case_dir);
  result.inputs = live.inputs;
  result.warnings = live.warnings;
  // The video first: a bad path should fail before the database is built.
  std::string source_name;
  io::VideoReader video = [&] {
    if (options.camera >= 0) {
      source_name = "camera:" + std::to_string(options.camera);
      return io::VideoReader::OpenDevice(options.camera);
    }
    fs::path p = options.video.empty() ? case_dir / m.live_video : fs::path(options.video);
    if (options.video.empty() && m.live_video.empty()) {
      throw base::InputError((case_dir / "case.json").string() + " names no live video; pass --video FILE or --camera N");
    }
    source_name = Relative(p, case_dir);
    return io::VideoReader::OpenFile(p);
  }();
  const io::VideoInfo info = video.info();
  if (info.width != live.camera.width || info.height != live.camera.height) {
    throw base::InputError(source_name + " is " + std::to_string(info.width) + "×" + std::to_string(info.height) +
                           " but the calibration is for " + std::to_string(live.camera.width) + "×" +
                           std::to_string(live.camera.height) + " images");
  }
  result.inputs.push_back(source_name);
  // The stereo layers over the case's own live video (their frames are its frames).
  const bool case_video = options.camera < 0 && IsCaseLiveVideo(case_dir, m, options.video.empty() ? case_dir / m.live_video : fs::path(options.video));
  GuidanceLayers layers;
  if (case_video && options.composite) {
    layers = GuidanceLayers(case_dir, options.overlay.safety, options.overlay.deformation_alarm, options.overlay.safety);
  } else if (options.overlay.safety && options.composite) {
    result.warnings.push_back("--safety: the safety layer belongs to the case's live video; it is not drawn over " + source_name);
  }
  progress.Report(0.02, "building the feature database");
  const auto t_db = Clock::now();
  FeatureDatabase db = BuildCaseDatabase(case_dir, live, options.database, &result.inputs);
  const double db_seconds = std::chrono::duration<double>(Clock::now() - t_db).count();
  int organ_features = 0;
  for (unsigned char o : db.on_organ) organ_features += o;
  base::LogInfo() << "track: feature database of " << db.size() << " features (" << organ_features << " on the organ) in "
                  << db_seconds << " s";
  auto& mt = result.metrics;
  mt["database_features"] = db.size();
  mt["database_organ_features"] = organ_features;
  mt["database_seconds"] = db_seconds;
  Tracker tracker(std::move(db), live.camera, options.tracker);
  guide::OverlayRenderer renderer(live.scene, live.camera, options.overlay);
  std::unique_ptr<SessionRecorder> recorder;
  if (options.record) {
    SessionHeader h = NewSessionHeader(case_dir, options.overlay);
    h.fps = info.fps > 0 ? info.fps : 25.0;
    h.width = info.width;
    h.height = info.height;
    if (video.is_device()) {
      h.source_kind = "camera";
      h.camera = options.camera;
    } else {
      const fs::path p = options.video.empty() ? case_dir / m.live_video : fs::path(options.video);
      h.video = Relative(fs::absolute(p).lexically_normal(), case_dir);
      h.video_sha256 = base::Sha256File(p);
    }
    recorder = std::make_unique<SessionRecorder>(case_dir, h);
    if (!options.note.empty()) recorder->AddEvent({recorder->Elapsed(), 0, "note", {{"text", options.note}}});
    base::LogInfo() << "track: recording the session into " << recorder->dir().string();
  }

  // ---- The loop: decoder thread → tracking + compositing.
  const double fps = info.fps > 0 ? info.fps : 25.0;
  const std::int64_t total = info.frame_count > 0 ? info.frame_count : -1;
  const std::int64_t limit = options.max_frames > 0 ? (total > 0 ? std::min<std::int64_t>(total, options.max_frames)
                                                                 : options.max_frames)
                                                    : total;
  const bool drop = options.realtime || video.is_device();
  const double pace = options.realtime_fps > 0 ? options.realtime_fps : fps;  // frames per second offered
  FrameQueue queue(drop);
  std::atomic<bool> cancel{false};
  std::vector<double> decode_ms;
  const Clock::time_point t0 = Clock::now();
  std::thread decoder([&] {
    int frame = 0;
    while (!cancel.load() && (limit < 0 || frame < limit)) {
      FrameQueue::Item item;
      const auto a = Clock::now();
      if (!video.Read(&item.image)) break;
      decode_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - a).count());
      item.frame = frame;
      item.time_s = frame / fps;
      if (options.realtime && !video.is_device()) {
        const double at = frame / pace;
        std::this_thread::sleep_until(t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(at)));
      }
      item.arrived = Clock::now();
      queue.Push(std::move(item));
      ++frame;
    }
    queue.Finish();
  });
  // Detection on its own thread: the largest per-frame cost overlaps matching and compositing
  // of the previous frame (decode, detect and match + composite run as a three-stage pipeline
  // on the two cores).
  FrameQueue detected(false);
  std::thread detector([&] {
    FrameQueue::Item it;
    while (queue.Pop(&it)) {
      it.taken = Clock::now();
      it.features = tracker.Detect(it.image);
      it.detect_ms = std::chrono::duration<double, std::milli>(Clock::now() - it.taken).count();
      detected.Push(std::move(it));
    }
    detected.Finish();
  });
  std::vector<TrackedFrame> rows;
  std::vector<double> latency, track_ms, overlay_ms, detect_ms;
  TrackStatus previous = TrackStatus::kLost;
  int counts[3] = {0, 0, 0};
  FrameQueue::Item item;
  Clock::time_point t_last = t0;
  try {
    while (detected.Pop(&item)) {
      const auto start = Clock::now();
      const TrackResult tr = tracker.Match(item.features);
      const auto tracked = Clock::now();
      if (recorder && video.is_device()) recorder->AddSourceFrame(item.image);  // the raw frame, before compositing
      if (options.composite) {
        guide::OverlayStatus st;
        st.confident = tr.status == TrackStatus::kTracking;
        st.text = StatusText(tr);
        renderer.Draw(&item.image, tr.camera_from_reference, st);
        layers.Draw(item.frame, &item.image);
      }
      const auto done = Clock::now();
      t_last = done;
      // Latency: from the frame being available to its composited overlay — in real time
      // including any wait in the queue, as fast as possible from when it is taken.
      // Latency: in real time (paced file or camera) from the frame's arrival to its composited
      // overlay, queue waits included; as fast as possible, the processing of the frame alone
      // (detection + matching + compositing), since there every frame is ready long before its
      // turn and the wait measures the backlog, not the loop.
      latency.push_back(drop ? std::chrono::duration<double, std::milli>(done - item.arrived).count()
                             : item.detect_ms + std::chrono::duration<double, std::milli>(done - start).count());
      detect_ms.push_back(item.detect_ms);
      track_ms.push_back(std::chrono::duration<double, std::milli>(tracked - start).count());
      overlay_ms.push_back(std::chrono::duration<double, std::milli>(done - tracked).count());
      TrackedFrame row;
      row.frame = item.frame;
      row.time_s = item.time_s;
      row.status = tr.status;
      row.camera_from_reference = tr.status == TrackStatus::kLost ? Eigen::Isometry3d::Identity() : tr.camera_from_reference;
      row.inliers = tr.inliers;
      row.ransac_inliers = tr.ransac_inliers;
      row.organ_inliers = tr.organ_inliers;
      row.matches = tr.matches;
      row.reprojection_px = tr.reprojection_px;
      row.pose_sigma_px = tr.pose_sigma_px;
      row.latency_ms = latency.back();
      rows.push_back(row);
      if (recorder) {
        recorder->AddFrame(SessionFrame::Of(row.frame, row.time_s, recorder->Elapsed(), tr, row.latency_ms,
                                            options.composite ? ImageFingerprint(item.image) : 0));
      }
      ++counts[static_cast<int>(tr.status)];
      if (tr.status != previous || rows.size() == 1) {
        base::LogInfo() << "track: frame " << item.frame << " (" << item.time_s << " s): " << ToString(tr.status) << " — "
                        << StatusText(tr);
        previous = tr.status;
      }
      if (rows.size() % 10 == 0) {
        if (progress.IsCancelled()) {
          cancel.store(true);
          queue.Stop();
          detected.Stop();
          break;
        }
        const double frac = limit > 0 ? static_cast<double>(item.frame + 1) / limit : 0.5;
        progress.Report(0.05 + 0.93 * frac, "frame " + std::to_string(item.frame + 1) +
                                                (limit > 0 ? " of " + std::to_string(limit) : std::string()));
      }
    }
  } catch (...) {
    cancel.store(true);
    queue.Stop();
    detected.Stop();
    decoder.join();
    detector.join();
    throw;
  }
  queue.Stop();
  detected.Stop();
  decoder.join();
  detector.join();
  // A camera stream has no end: Ctrl-C (cancellation) stops it and keeps what was tracked. A
  // file cancelled half-way writes nothing.
  const bool stopped = progress.IsCancelled();
  if (recorder) {
    // A session is kept whatever happens next: it is the record of what was shown.
    recorder->Finish();
    result.metrics["session"] = Relative(recorder->dir(), case_dir);
    result.metrics["session_frames"] = recorder->frames();
    for (const char* f : {"session.json", "frames.csv", "events.jsonl"}) result.outputs.push_back(Relative(recorder->dir() / f, case_dir));
  }
  if (!video.is_device()) progress.ThrowIfCancelled();
  if (rows.empty()) {
    result.message = source_name + ": no frame could be read";
    return result;
  }
  const double wall = std::chrono::duration<double>(t_last - t0).count();
  const int dropped = queue.dropped();
  fs::create_directories(case_dir / "tracking");
  WritePosesCsv(case_dir / "tracking" / "poses.csv", rows);
  base::WriteFileAtomic(case_dir / "tracking" / "source.json",
                        json({{"video", source_name},
                              {"frame_count", rows.back().frame + 1},
                              {"fps", fps},
                              {"width", info.width},
                              {"height", info.height}}).dump(2) + "\n");
  result.outputs.insert(result.outputs.begin(), {"tracking/poses.csv", "tracking/source.json"});
  const int processed = static_cast<int>(rows.size());
  mt["frames"] = rows.back().frame + 1;
  mt["frames_processed"] = processed;
  mt["frames_dropped"] = dropped;
  mt["frames_tracking"] = counts[0];
  mt["frames_low_confidence"] = counts[1];
  mt["frames_lost"] = counts[2];
  mt["confident_fraction"] = static_cast<double>(counts[0]) / processed;
  mt["fps"] = processed / std::max(1e-9, wall);
  mt["video_fps"] = fps;
  mt["realtime_factor"] = processed / std::max(1e-9, wall) / fps;
  if (drop) mt["offered_fps"] = video.is_device() ? fps : pace;
  mt["latency_ms_p50"] = base::Quantile(latency, 0.5);
  mt["latency_ms_p99"] = base::Quantile(latency, 0.99);
  mt["latency_ms"] = base::Distribution(latency);
  mt["detect_ms"] = base::Distribution(detect_ms);
  mt["match_ms"] = base::Distribution(track_ms);
  mt["overlay_ms"] = base::Distribution(overlay_ms);
  mt["decode_ms"] = base::Distribution(decode_ms);
  mt["composite"] = options.composite;
  mt["realtime"] = drop;
  result.ok = true;
  char msg[200];
  std::snprintf(msg, sizeof(msg), "%d frames: %d tracking, %d low confidence, %d lost; %.1f fps, latency p99 %.1f ms",
                processed, counts[0], counts[1], counts[2], processed / std::max(1e-9, wall), base::Quantile(latency, 0.99));
  result.message = msg;
  if (counts[0] == 0) result.warnings.push_back("no frame was tracked with confidence: no overlay would be shown");
  if (stopped) result.message += " (camera stream stopped by the user)";
  progress.Report(1.0, "done");
  return result;
}

LiveResult RunOverlay(const fs::path& case_dir, const OverlayCaseOptions& options, const base::Progress& progress) {
  base::CheckOptions(options, "overlay");
  LiveResult result;
  const io::CaseManifest m = io::LoadCase(case_dir);
  // The AR model needs the registration and the tracked poses; --safety alone draws the safety
  // layer over the case's live video without them.
  const bool safety_only = options.overlay.safety && !fs::exists(case_dir / "tracking" / "poses.csv");
  progress.Report(0.0, safety_only ? "reading the safety layer" : "reading the registration and the tracked poses");
  LiveCase live;
  std::vector<TrackedFrame> poses;
  TrackSource source;
  if (safety_only) {
    if (m.live_video.empty()) throw base::InputError((case_dir / "case.json").string() + " names no live video");
    source.video = m.live_video;
    result.warnings.push_back("no tracked poses (tracking/poses.csv): the safety layer only, without the registered model");
  } else {
    live = LoadLiveCase(case_dir);
    result.inputs = live.inputs;
    result.warnings = live.warnings;
    source = ReadTrackSource(case_dir);
    if (source.video.rfind("camera:", 0) == 0) {
      throw base::InputError("the tracked poses are of a camera stream (" + source.video +
                             "), which was not recorded: there is no video to overlay");
    }
    poses = ReadTrackedPoses(case_dir / "tracking" / "poses.csv");
    result.inputs.push_back("tracking/poses.csv");
  }
  const fs::path video_path = fs::path(source.video).is_absolute() ? fs::path(source.video) : case_dir / source.video;
  io::VideoReader video = io::VideoReader::OpenFile(video_path);
  result.inputs.push_back(source.video);
  const io::VideoInfo info = video.info();
  // The stereo layers: over the case's own live video only (they are indexed by its frames).
  const bool case_video = IsCaseLiveVideo(case_dir, m, video_path);
  if (options.overlay.safety && !case_video) {
    throw base::InputError("--safety: the tracked video " + source.video + " is not the case's live video (" + m.live_video +
                           "), whose frames the safety layer belongs to");
  }
  const GuidanceLayers layers =
      case_video ? GuidanceLayers(case_dir, options.overlay.safety, options.overlay.deformation_alarm, true) : GuidanceLayers();
  if (layers.safety()) result.inputs.push_back("safety/track.csv");
  if (layers.alarm()) result.inputs.push_back("roi/track.csv");
  // Both eyes side by side when the safety layer is drawn on a stereo case.
  std::optional<io::VideoReader> right_video;
  io::Calibration calibration;
  if (options.overlay.safety) {
    calibration = io::ReadCalibration(case_dir / m.calibration);
    if (calibration.right && calibration.stereo && !m.live_video_right.empty()) {
      right_video.emplace(io::VideoReader::OpenFile(case_dir / m.live_video_right));
      result.inputs.push_back(m.live_video_right);
    }
  }
  std::map<int, const TrackedFrame*> by_frame;
  for (const TrackedFrame& f : poses) by_frame[f.frame] = &f;
  for (int f : options.frames) {
    if (f >= info.frame_count) {
      throw base::InputError("--frames " + std::to_string(f) + " is past the end of " + source.video + " (" +
                             std::to_string(info.frame_count) + " frames)");
    }
  }
  std::unique_ptr<guide::OverlayRenderer> renderer, right_renderer;
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  if (!safety_only) {
    renderer = std::make_unique<guide::OverlayRenderer>(live.scene, live.camera, options.overlay);
    if (right_video) {
      right_renderer = std::make_unique<guide::OverlayRenderer>(live.scene, *calibration.right, options.overlay);
      right_from_left.linear() = calibration.stereo->right_from_left_R;
      right_from_left.translation() = calibration.stereo->right_from_left_t;
    }
  }
  base::ResultTransaction tx("overlay");
  const fs::path stage = tx.Stage(case_dir / "overlay");
  std::error_code ec;
  const double fps = source.fps > 0 ? source.fps : info.fps > 0 ? info.fps : 25.0;
  cv::VideoWriter writer;
  const cv::Size out_size(right_video ? 2 * info.width : info.width, info.height);
  if (options.write_video) {
    writer.open((stage / "overlay.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, out_size);
    if (!writer.isOpened()) throw base::IoError((stage / "overlay.avi").string(), "cannot open a Motion JPEG writer");
  }
  const std::set<int> pngs(options.frames.begin(), options.frames.end());
  cv::Mat frame, right_frame, both;
  int index = 0, drawn = 0, written_png = 0, safety_frames = 0, alarm_frames = 0;
  const int n = static_cast<int>(info.frame_count > 0 ? info.frame_count : poses.size());
  while (video.Read(&frame)) {
    if (right_video && !right_video->Read(&right_frame)) {
      result.warnings.push_back(m.live_video_right + " ends before " + source.video + " (at frame " + std::to_string(index) + ")");
      break;
    }
    if (renderer) {
      const auto it = by_frame.find(index);
      guide::OverlayStatus st;
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      if (it == by_frame.end()) {
        st.text = "frame not tracked (dropped)";
      } else {
        TrackResult tr;
        tr.status = it->second->status;
        tr.inliers = it->second->inliers;
        tr.organ_inliers = it->second->organ_inliers;
        tr.matches = it->second->matches;
        tr.reprojection_px = it->second->reprojection_px;
        st.confident = tr.status == TrackStatus::kTracking;
        st.text = StatusText(tr);
        T = it->second->camera_from_reference;
      }
      drawn += st.confident;
      renderer->Draw(&frame, T, st);
      if (right_renderer) right_renderer->Draw(&right_frame, right_from_left * T, st);
    }
    layers.Draw(index, &frame, right_video ? &right_frame : nullptr);
    if (layers.safety() && index >= layers.safety()->first_frame() && index <= layers.safety()->last_frame()) ++safety_frames;
    if (layers.alarm() && layers.alarm()->Raised(index)) ++alarm_frames;
    const cv::Mat* out = &frame;
    if (right_video) {
      cv::hconcat(frame, right_frame, both);
      out = &both;
    }
    if (writer.isOpened()) writer.write(*out);
    if (pngs.count(index) || (options.every > 0 && index % options.every == 0)) {
      char name[48];
      std::snprintf(name, sizeof(name), "frame_%06d.png", index);
      if (!cv::imwrite((stage / name).string(), *out)) throw base::IoError((stage / name).string(), "cannot write the PNG");
      ++written_png;
    }
    ++index;
    if (index % 10 == 0) {
      progress.ThrowIfCancelled();
      progress.Report(0.05 + 0.9 * index / std::max(1, n), "frame " + std::to_string(index) + " of " + std::to_string(n));
    }
  }
  writer.release();
  if (!safety_only) {
    base::WriteFileAtomic(stage / "rings.json",
                          guide::RingsToJson(live.scene.rings, live.scene.tumours, "reference (scaled SfM world)").dump(1) + "\n");
  }
  // The finished overlay replaces an earlier one only now.
  tx.Commit();
  const fs::path out = case_dir / "overlay";
  for (const auto& e : fs::directory_iterator(out)) {
    if (e.path().filename().string()[0] != '.') result.outputs.push_back(Relative(e.path(), case_dir));
  }
  std::sort(result.outputs.begin(), result.outputs.end());
  result.metrics["frames"] = index;
  result.metrics["frames_with_overlay"] = drawn;
  result.metrics["png_frames"] = written_png;
  result.metrics["rings"] = static_cast<int>(live.scene.rings.size());
  result.metrics["eyes"] = right_video ? 2 : 1;
  if (layers.safety()) result.metrics["frames_with_safety_layer"] = safety_frames;
  if (layers.alarm()) result.metrics["frames_with_deformation_alarm"] = alarm_frames;
  result.ok = true;
  result.message = std::to_string(index) + " frames" + (safety_only ? std::string() : ", the model drawn in " + std::to_string(drawn));
  if (layers.safety()) result.message += ", the safety layer in " + std::to_string(safety_frames);
  if (right_video) result.message += " (both eyes)";
  if (alarm_frames > 0)
    result.warnings.push_back("the deformation alarm (roi-track) is raised in " + std::to_string(alarm_frames) + " frames: re-register");
  progress.Report(1.0, "done");
  return result;
}

}  // namespace resectar::track
