// `resectar track --case DIR [--video FILE | --camera N] [--realtime]`: the live AR loop (core
// paper §2.4–2.5) — decode, tracking-by-detection of the registered organ and overlay
// compositing of every frame — headless, with its speed measured: tracking/poses.csv,
// reports/track.json (fps, latency p50/p99, real-time factor).
// `resectar overlay --case DIR`: the overlay video and PNG frames of the tracked video.
#include <iostream>
#include <sstream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/io/case_manifest.h"

namespace resectar::app {

namespace {

void AddTrackerOptions(CLI::App* sub, track::TrackerOptions& t) {
  sub->add_option("--features", t.features, "ORB features per live frame")->capture_default_str();
  sub->add_option("--ratio", t.ratio, "Lowe's ratio test")->capture_default_str();
  sub->add_option("--ransac-px", t.ransac_px, "RANSAC inlier threshold [px]")->capture_default_str();
  sub->add_option("--min-inliers", t.min_guided_inliers, "inliers after guided matching needed for a confident pose")
      ->capture_default_str();
  sub->add_option("--min-organ-inliers", t.min_organ_inliers, "of them, on the organ")->capture_default_str();
  sub->add_option("--min-inlier-ratio", t.min_inlier_ratio, "RANSAC inliers / first matches needed for a confident pose")
      ->capture_default_str();
  sub->add_option("--min-ransac-inliers", t.min_inliers, "RANSAC inliers among the first matches needed for a confident pose")
      ->capture_default_str();
  sub->add_option("--max-reprojection-px", t.max_reprojection_px, "RMS reprojection error allowed for a confident pose")
      ->capture_default_str();
}

void AddOverlayOptions(CLI::App* sub, guide::OverlayOptions& o) {
  sub->add_option("--port", o.port, "draw the rings from this port (ports.json name; default: every port)");
  sub->add_option("--tumour-alpha", o.tumour_alpha, "opacity of the blended tumours")->capture_default_str();
  sub->add_option("--wire-alpha", o.wire_alpha, "opacity of the organ and margin wireframes")->capture_default_str();
  sub->add_flag("!--no-organ-wireframe", o.organ_wireframe, "do not draw the organ's wireframe");
  sub->add_flag("!--no-margin-wireframe", o.margin_wireframe, "do not draw the margins' wireframes");
  sub->add_flag("!--no-legend", o.legend, "do not draw the legend");
}

int WriteLiveReport(const char* command, const fs::path& case_dir, const track::LiveResult& r, base::Report& report,
                    CommandContext& context) {
  const fs::path path =
      WriteStageReport(case_dir, report, context, r.ok, r.message, r.metrics, r.inputs, r.outputs, r.warnings);
  if (!r.ok) {
    std::cerr << "resectar " << command << ": " << r.message << " (report " << path.string() << ")" << std::endl;
    return kExitFailed;
  }
  std::cout << command << ": " << r.message << "\n  report " << path.string() << std::endl;
  return kExitOk;
}

struct TrackCli {
  std::string case_dir;
  track::TrackCaseOptions options;
  bool no_composite = false;
};

}  // namespace

int RunTrackStage(const fs::path& case_dir, const track::TrackCaseOptions& options, const nlohmann::json& effective_options,
                  CommandContext& context) {
  base::Report report;
  report.command = "track";
  report.options = effective_options;
  return RunWithFailureReport(case_dir, report, context, [&] {
    const track::LiveResult r = track::RunTrack(case_dir, options, context.progress());
    return WriteLiveReport("track", case_dir, r, report, context);
  });
}

int RunOverlayStage(const fs::path& case_dir, const track::OverlayCaseOptions& options,
                    const nlohmann::json& effective_options, CommandContext& context) {
  base::Report report;
  report.command = "overlay";
  report.options = effective_options;
  return RunWithFailureReport(case_dir, report, context, [&] {
    const track::LiveResult r = track::RunOverlay(case_dir, options, context.progress());
    return WriteLiveReport("overlay", case_dir, r, report, context);
  });
}

Command TrackCommand() {
  Command c;
  c.name = "track";
  c.summary = "live AR loop: track the registered organ in every frame, composite the overlay, measure fps/latency";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<TrackCli>();
    auto& o = cli->options;
    sub->add_option("--case", cli->case_dir, "case folder (registered)")->required();
    auto* video = sub->add_option("--video", o.video, "video file (default: the case's live video)");
    sub->add_option("--camera", o.camera, "camera device /dev/videoN instead of a file")->excludes(video);
    sub->add_flag("--realtime", o.realtime, "pace a file at its frame rate, dropping frames when behind (as a camera)");
    sub->add_option("--realtime-fps", o.realtime_fps, "with --realtime, offer the frames at this rate (e.g. 60; 0: the file's)")
        ->capture_default_str();
    sub->add_option("--max-frames", o.max_frames, "stop after this many frames (0 = all)")->capture_default_str();
    sub->add_flag("--no-composite", cli->no_composite, "track only, without compositing the overlay");
    sub->add_flag("!--no-background", o.database.background, "no features of the surroundings (organ moves relative to them)");
    sub->add_option("--db-features", o.database.features_per_keyframe, "ORB features per keyframe in the database")
        ->capture_default_str();
    sub->add_option("--db-detect-width", o.database.detect_max_width,
                    "keyframes are downscaled to at most this width for detection [px]")->capture_default_str();
    sub->add_option("--detect-width", o.tracker.detect_max_width,
                    "live frames are downscaled to at most this width for detection [px]")->capture_default_str();
    sub->add_flag("!--no-prior", o.tracker.use_prior, "match every frame against the whole database (no prior pose)");
    AddTrackerOptions(sub, o.tracker);
    AddOverlayOptions(sub, o.overlay);
    return [cli, sub](CommandContext& context) {
      const fs::path case_dir = cli->case_dir;
      io::LoadCase(case_dir);
      context.AttachCaseLog(case_dir);
      context.WarnIfStale(case_dir, {"registration/result.json", "keyframes/keyframes.json"});
      cli->options.composite = !cli->no_composite;
      return RunTrackStage(case_dir, cli->options, EffectiveOptions(*sub), context);
    };
  };
  return c;
}

namespace {
struct OverlayCli {
  std::string case_dir;
  track::OverlayCaseOptions options;
  std::string frames;
  bool no_video = false;
};
}  // namespace

Command OverlayCommand() {
  Command c;
  c.name = "overlay";
  c.summary = "AR overlay video and PNG frames of the tracked video, with Tool Access Visualisation rings";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<OverlayCli>();
    auto& o = cli->options;
    sub->add_option("--case", cli->case_dir, "case folder (registered and tracked)")->required();
    sub->add_option("--frames", cli->frames, "also write these frames as PNG (comma-separated indices)");
    sub->add_option("--every", o.every, "also write every Nth frame as PNG (0 = none)")->capture_default_str();
    sub->add_flag("--no-video", cli->no_video, "no overlay video, PNG frames only");
    AddOverlayOptions(sub, o.overlay);
    return [cli, sub](CommandContext& context) {
      const fs::path case_dir = cli->case_dir;
      io::LoadCase(case_dir);
      std::stringstream ss(cli->frames);
      for (std::string t; std::getline(ss, t, ',');) {
        if (t.empty()) continue;
        try {
          std::size_t used = 0;
          const int f = std::stoi(t, &used);
          if (used != t.size() || f < 0) throw std::invalid_argument(t);
          cli->options.frames.push_back(f);
        } catch (const std::exception&) {
          throw base::InputError("--frames: \"" + t + "\" is not a frame index");
        }
      }
      cli->options.write_video = !cli->no_video;
      context.AttachCaseLog(case_dir);
      context.WarnIfStale(case_dir, {"tracking/poses.csv", "registration/result.json"});
      return RunOverlayStage(case_dir, cli->options, EffectiveOptions(*sub), context);
    };
  };
  return c;
}

}  // namespace resectar::app
