#include "core/track/session.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <mutex>
#include <sstream>

#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/option_set.h"
#include "core/base/report.h"
#include "core/base/sha256.h"
#include "core/io/case_manifest.h"
#include "core/io/parse_util.h"
#include "core/track/live.h"

namespace resectar::track {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

std::uint64_t ImageFingerprint(const cv::Mat& image) {
  constexpr std::uint64_t kPrime = 1099511628211ull;
  std::uint64_t h = 14695981039346656037ull;
  auto mix = [&](std::uint64_t v) {
    h ^= v;
    h *= kPrime;
  };
  mix(static_cast<std::uint64_t>(image.rows));
  mix(static_cast<std::uint64_t>(image.cols));
  mix(static_cast<std::uint64_t>(image.type()));
  const std::size_t row_bytes = image.cols * image.elemSize();
  for (int r = 0; r < image.rows; ++r) {
    const unsigned char* p = image.ptr<unsigned char>(r);
    std::size_t i = 0;
    for (; i + 8 <= row_bytes; i += 8) {
      std::uint64_t v;
      std::memcpy(&v, p + i, 8);
      mix(v);
    }
    for (; i < row_bytes; ++i) mix(p[i]);
  }
  return h;
}

json SessionHeader::ToJson() const {
  json j = {{"schema_version", schema_version},
            {"started_utc", started_utc},
            {"source", {{"kind", source_kind}, {"video", video}, {"fps", fps}, {"width", width}, {"height", height}}},
            {"hashes", hashes},
            {"overlay", overlay},
            {"version", version}};
  if (!video_sha256.empty()) j["source"]["sha256"] = video_sha256;
  if (camera >= 0) j["source"]["camera"] = camera;
  if (!source_codec.empty()) j["source"]["codec"] = source_codec;
  if (!ended_utc.empty()) {
    j["ended_utc"] = ended_utc;
    j["frames"] = frames;
  }
  return j;
}

SessionHeader SessionHeader::FromJson(const json& j, const std::string& source) {
  if (!j.is_object()) throw base::FormatError(source, "is not a JSON object");
  SessionHeader h;
  try {
    h.schema_version = j.at("schema_version").get<int>();
    if (h.schema_version != 1) throw base::FormatError(source, "has schema_version " + std::to_string(h.schema_version) + ", not 1");
    h.started_utc = j.at("started_utc").get<std::string>();
    const json& s = j.at("source");
    h.source_kind = s.at("kind").get<std::string>();
    if (h.source_kind != "file" && h.source_kind != "camera") {
      throw base::FormatError(source, "source.kind \"" + h.source_kind + "\" is not file or camera");
    }
    h.video = s.at("video").get<std::string>();
    h.video_sha256 = s.value("sha256", "");
    h.source_codec = s.value("codec", "");
    h.camera = s.value("camera", -1);
    h.fps = s.at("fps").get<double>();
    h.width = s.at("width").get<int>();
    h.height = s.at("height").get<int>();
    h.hashes = j.value("hashes", json::object());
    h.overlay = j.value("overlay", json::object());
    h.version = j.value("version", "");
    h.ended_utc = j.value("ended_utc", "");
    h.frames = j.value("frames", 0);
  } catch (const json::exception& e) {
    throw base::FormatError(source, std::string("malformed session header: ") + e.what());
  }
  return h;
}

TrackResult SessionFrame::AsTrackResult() const {
  TrackResult tr;
  tr.status = status;
  tr.camera_from_reference = camera_from_reference;
  tr.inliers = inliers;
  tr.ransac_inliers = ransac_inliers;
  tr.organ_inliers = organ_inliers;
  tr.matches = matches;
  tr.reprojection_px = reprojection_px;
  return tr;
}

SessionFrame SessionFrame::Of(int frame, double time_s, double wall_s, const TrackResult& tr, double latency_ms,
                              std::uint64_t shown) {
  SessionFrame f;
  f.frame = frame;
  f.time_s = time_s;
  f.wall_s = wall_s;
  f.status = tr.status;
  f.camera_from_reference = tr.camera_from_reference;
  f.inliers = tr.inliers;
  f.ransac_inliers = tr.ransac_inliers;
  f.organ_inliers = tr.organ_inliers;
  f.matches = tr.matches;
  f.reprojection_px = tr.reprojection_px;
  f.latency_ms = latency_ms;
  f.shown = shown;
  return f;
}

json OverlaySettingsJson(const guide::OverlayOptions& o) {
  guide::OverlayOptions copy = o;
  base::OptionSet set("overlay");
  DeclareOverlayOptions(set, copy);
  return set.ToJson();
}

guide::OverlayOptions OverlaySettingsFromJson(const json& j, const std::string& source) {
  guide::OverlayOptions o;
  // Sessions recorded before the stereo layers existed did not draw them.
  o.safety = false;
  o.deformation_alarm = false;
  base::OptionSet set("overlay");
  DeclareOverlayOptions(set, o);
  try {
    set.ApplyJson(j, source);
  } catch (const base::InputError& e) {
    throw base::FormatError(source, std::string("overlay settings: ") + e.what());
  }
  return o;
}

namespace {

const char* kFramesHeader =
    "frame,time_s,wall_s,status,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz,inliers,ransac_inliers,organ_inliers,"
    "matches,reprojection_px,latency_ms,shown\n";

// An append-only log: one write(2) per row, then fdatasync(2).
class AppendLog {
 public:
  AppendLog() = default;
  explicit AppendLog(const fs::path& path) : path_(path) {
    fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (fd_ < 0) throw base::IoError(path.string(), std::string("cannot open for appending: ") + std::strerror(errno));
  }
  ~AppendLog() {
    if (fd_ >= 0) ::close(fd_);
  }
  AppendLog(const AppendLog&) = delete;
  AppendLog& operator=(const AppendLog&) = delete;
  void Append(const std::string& row) {
    std::size_t done = 0;
    while (done < row.size()) {
      const ssize_t n = ::write(fd_, row.data() + done, row.size() - done);
      if (n < 0) {
        if (errno == EINTR) continue;
        throw base::IoError(path_.string(), std::string("cannot append: ") + std::strerror(errno));
      }
      done += static_cast<std::size_t>(n);
    }
    if (::fdatasync(fd_) != 0) throw base::IoError(path_.string(), std::string("cannot sync: ") + std::strerror(errno));
  }

 private:
  fs::path path_;
  int fd_ = -1;
};

std::string FrameRow(const SessionFrame& f) {
  std::ostringstream o;
  char buf[64];
  o << f.frame;
  std::snprintf(buf, sizeof buf, ",%.6f,%.6f,", f.time_s, f.wall_s);
  o << buf << ToString(f.status);
  const Eigen::Matrix3d& R = f.camera_from_reference.linear();
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      std::snprintf(buf, sizeof buf, ",%.17g", R(a, b));
      o << buf;
    }
  for (int a = 0; a < 3; ++a) {
    std::snprintf(buf, sizeof buf, ",%.17g", f.camera_from_reference.translation()[a]);
    o << buf;
  }
  std::snprintf(buf, sizeof buf, ",%d,%d,%d,%d,%.17g,%.3f,", f.inliers, f.ransac_inliers, f.organ_inliers, f.matches,
                f.reprojection_px, f.latency_ms);
  o << buf;
  std::snprintf(buf, sizeof buf, "%016llx\n", static_cast<unsigned long long>(f.shown));
  o << buf;
  return o.str();
}

}  // namespace

struct SessionRecorder::Impl {
  fs::path dir;
  SessionHeader header;
  Clock::time_point t0 = Clock::now();
  std::unique_ptr<AppendLog> frames, events;
  cv::VideoWriter source;
  int frame_count = 0;
  std::mutex mutex;  // the GUI adds events from its thread, frames come from the worker
};

SessionRecorder::SessionRecorder(const fs::path& case_dir, SessionHeader header) : impl_(std::make_unique<Impl>()) {
  if (header.started_utc.empty()) {
    const std::time_t now = std::time(nullptr);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", std::gmtime(&now));
    header.started_utc = stamp;
  }
  const fs::path sessions = case_dir / "sessions";
  std::error_code ec;
  fs::create_directories(sessions, ec);
  if (ec) throw base::IoError(sessions.string(), "cannot create the sessions folder: " + ec.message());
  fs::path dir = sessions / header.started_utc;
  for (int k = 2; fs::exists(dir); ++k) dir = sessions / (header.started_utc + "-" + std::to_string(k));
  fs::create_directory(dir, ec);
  if (ec) throw base::IoError(dir.string(), "cannot create the session folder: " + ec.message());
  impl_->dir = dir;
  if (header.source_kind == "camera") {
    // Lossless when the build's video backend has FFV1 (replays are then pixel-identical), else
    // Motion JPEG (replays show what was tracked, not bit for bit what was shown).
    header.video = "source.avi";
    const double fps = header.fps > 0 ? header.fps : 25.0;
    for (const char* codec : {"FFV1", "MJPG"}) {
      impl_->source.open((dir / "source.avi").string(), cv::VideoWriter::fourcc(codec[0], codec[1], codec[2], codec[3]), fps,
                         cv::Size(header.width, header.height));
      if (impl_->source.isOpened()) {
        header.source_codec = codec;
        break;
      }
    }
    if (!impl_->source.isOpened()) throw base::IoError((dir / "source.avi").string(), "cannot open a video writer for the camera's frames");
  }
  impl_->header = header;
  base::WriteFileAtomic(dir / "session.json", header.ToJson().dump(2) + "\n");
  impl_->frames = std::make_unique<AppendLog>(dir / "frames.csv");
  impl_->frames->Append(kFramesHeader);
  impl_->events = std::make_unique<AppendLog>(dir / "events.jsonl");
  SessionEvent start;
  start.type = "settings";
  start.data = {{"overlay", header.overlay}, {"change", "start"}};
  AddEvent(start);
}

SessionRecorder::~SessionRecorder() = default;

const fs::path& SessionRecorder::dir() const { return impl_->dir; }
const SessionHeader& SessionRecorder::header() const { return impl_->header; }
double SessionRecorder::Elapsed() const { return std::chrono::duration<double>(Clock::now() - impl_->t0).count(); }

int SessionRecorder::frames() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->frame_count;
}

void SessionRecorder::AddSourceFrame(const cv::Mat& bgr) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  if (!impl_->source.isOpened()) return;
  impl_->source.write(bgr);
}

void SessionRecorder::AddFrame(const SessionFrame& f) {
  const std::string row = FrameRow(f);
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->frames->Append(row);
  ++impl_->frame_count;
}

void SessionRecorder::AddEvent(const SessionEvent& e) {
  json j = {{"wall_s", e.wall_s}, {"frame", e.frame}, {"type", e.type}, {"data", e.data}};
  const std::string row = j.dump() + "\n";
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->events->Append(row);
}

void SessionRecorder::Finish() {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->source.release();
  const std::time_t now = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", std::gmtime(&now));
  impl_->header.ended_utc = stamp;
  impl_->header.frames = impl_->frame_count;
  base::WriteFileAtomic(impl_->dir / "session.json", impl_->header.ToJson().dump(2) + "\n");
}

SessionHeader NewSessionHeader(const fs::path& case_dir, const guide::OverlayOptions& overlay) {
  SessionHeader h;
  h.version = base::Version();
  h.overlay = OverlaySettingsJson(overlay);
  const io::CaseManifest m = io::LoadCase(case_dir);
  // The stereo layers' results too (safety_layer.h): a layer drawn in the session is drawn from them.
  std::vector<std::string> files = {"registration/result.json", "registration/organ.vtp", "registration/rings.json", "ports.json",
                                    "safety/track.csv", "roi/track.csv"};
  for (std::size_t i = 0; i < m.tumours.size(); ++i) {
    files.push_back("registration/" + io::StructureFileName("tumour", i));
    files.push_back("registration/" + io::StructureFileName("margin", i));
  }
  std::error_code ec;
  for (const auto& f : files) {
    if (fs::is_regular_file(case_dir / f, ec)) h.hashes[f] = base::Sha256File(case_dir / f);
  }
  return h;
}

guide::OverlayOptions RecordedSession::SettingsAt(int frame) const {
  json current = header.overlay;
  for (const SessionEvent& e : events) {
    if (e.type != "settings" || e.frame > frame) continue;
    if (e.data.contains("overlay")) current = e.data["overlay"];
  }
  return OverlaySettingsFromJson(current, (dir / "events.jsonl").string());
}

RecordedSession ReadSession(const fs::path& dir_in) {
  RecordedSession s;
  s.dir = fs::absolute(dir_in).lexically_normal();
  if (s.dir.filename().empty()) s.dir = s.dir.parent_path();
  const fs::path header_path = s.dir / "session.json";
  if (!fs::exists(header_path)) throw base::IoError(header_path.string(), "is missing: not a recorded session folder");
  const json hj = json::parse(base::ReadFileBytes(header_path), nullptr, false);
  if (hj.is_discarded()) throw base::FormatError(header_path.string(), "is not valid JSON");
  s.header = SessionHeader::FromJson(hj, header_path.string());
  s.case_dir = s.dir.parent_path().parent_path();  // CASE/sessions/<UTC>/
  if (s.header.ended_utc.empty()) {
    s.cut_short = true;
    s.warnings.push_back(s.dir.string() + ": the session was cut short (no end recorded): replayed up to its last complete frame");
  }
  // frames.csv: complete rows only (a last row without its newline was being written).
  const fs::path frames_path = s.dir / "frames.csv";
  const std::string bytes = base::ReadFileBytes(frames_path);
  std::size_t start = 0;
  int line_no = 0;
  while (start < bytes.size()) {
    const std::size_t end = bytes.find('\n', start);
    if (end == std::string::npos) {
      s.cut_short = true;
      s.warnings.push_back(frames_path.string() + ": line " + std::to_string(line_no + 1) + " is incomplete and was dropped");
      break;
    }
    const std::string line = bytes.substr(start, end - start);
    start = end + 1;
    ++line_no;
    if (line_no == 1) {
      if (line + "\n" != kFramesHeader) throw base::FormatError(frames_path.string(), "line 1: not a session frames header");
      continue;
    }
    std::vector<std::string> c;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) c.push_back(cell);
    const std::string where = "line " + std::to_string(line_no);
    if (c.size() != 23) throw base::FormatError(frames_path.string(), where + ": " + std::to_string(c.size()) + " columns, expected 23");
    SessionFrame f;
    std::int64_t iv = 0;
    auto num = [&](int k, double* v) {
      if (!io::internal::ParseDouble(c[k], v)) throw base::FormatError(frames_path.string(), where + ": column " + std::to_string(k + 1) + " is not a number");
    };
    auto integer = [&](int k) {
      if (!io::internal::ParseInt64(c[k], &iv)) throw base::FormatError(frames_path.string(), where + ": column " + std::to_string(k + 1) + " is not an integer");
      return static_cast<int>(iv);
    };
    f.frame = integer(0);
    num(1, &f.time_s);
    num(2, &f.wall_s);
    if (c[3] == "tracking") f.status = TrackStatus::kTracking;
    else if (c[3] == "low_confidence") f.status = TrackStatus::kLowConfidence;
    else if (c[3] == "lost") f.status = TrackStatus::kLost;
    else throw base::FormatError(frames_path.string(), where + ": unknown status \"" + c[3] + "\"");
    double v[12];
    for (int k = 0; k < 12; ++k) num(4 + k, &v[k]);
    Eigen::Matrix3d R;
    R << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
    f.camera_from_reference.linear() = R;
    f.camera_from_reference.translation() = Eigen::Vector3d(v[9], v[10], v[11]);
    f.inliers = integer(16);
    f.ransac_inliers = integer(17);
    f.organ_inliers = integer(18);
    f.matches = integer(19);
    num(20, &f.reprojection_px);
    num(21, &f.latency_ms);
    try {
      std::size_t used = 0;
      f.shown = std::stoull(c[22], &used, 16);
      if (used != c[22].size()) throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      throw base::FormatError(frames_path.string(), where + ": the shown fingerprint is not hexadecimal");
    }
    if (!s.frames.empty() && f.frame <= s.frames.back().frame) {
      throw base::FormatError(frames_path.string(), where + ": frame " + std::to_string(f.frame) + " after frame " +
                                                        std::to_string(s.frames.back().frame));
    }
    s.frames.push_back(f);
  }
  if (line_no == 0) throw base::FormatError(frames_path.string(), "is empty (no header)");
  // events.jsonl: the same rule for a partial last line.
  const fs::path events_path = s.dir / "events.jsonl";
  if (fs::exists(events_path)) {
    const std::string ev = base::ReadFileBytes(events_path);
    std::size_t at = 0;
    int n = 0;
    while (at < ev.size()) {
      const std::size_t end = ev.find('\n', at);
      if (end == std::string::npos) {
        s.warnings.push_back(events_path.string() + ": line " + std::to_string(n + 1) + " is incomplete and was dropped");
        break;
      }
      ++n;
      const json j = json::parse(ev.substr(at, end - at), nullptr, false);
      at = end + 1;
      const std::string where = "line " + std::to_string(n);
      if (j.is_discarded() || !j.is_object() || !j.contains("type") || !j["type"].is_string() || !j.contains("frame") ||
          !j["frame"].is_number_integer()) {
        throw base::FormatError(events_path.string(), where + ": not a session event");
      }
      SessionEvent e;
      e.wall_s = j.value("wall_s", 0.0);
      e.frame = j["frame"].get<int>();
      e.type = j["type"].get<std::string>();
      e.data = j.value("data", json::object());
      if (e.type == "marker") {
        try {
          SessionMarker m;
          m.frame = e.frame;
          m.pixel = Eigen::Vector2d(e.data.at("pixel").at(0).get<double>(), e.data.at("pixel").at(1).get<double>());
          const json& p = e.data.at("point_mm");
          m.point_mm = Eigen::Vector3d(p.at(0).get<double>(), p.at(1).get<double>(), p.at(2).get<double>());
          m.ring_distance_mm = e.data.value("ring_distance_mm", -1.0);
          m.tumour = e.data.value("tumour", "");
          s.markers.push_back(m);
        } catch (const json::exception& err) {
          throw base::FormatError(events_path.string(), where + ": a marker needs pixel and point_mm: " + err.what());
        }
      }
      s.events.push_back(std::move(e));
    }
  }
  return s;
}

}  // namespace resectar::track
