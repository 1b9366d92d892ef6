// `resectar track --case DIR [--video FILE | --camera N] [--realtime]`: the live AR loop (core
// paper §2.4–2.5), headless, with its speed measured. `resectar overlay --case DIR`: the overlay
// video and PNG frames of the tracked video. `resectar replay --session DIR`: a recorded session
// re-rendered (track/session.h).
#include "app/commands.h"

namespace resectar::app {

Command TrackCommand() {
  return CaseCommand<track::TrackCaseOptions>(
      "track", "live AR loop: track the registered organ in every frame, composite the overlay, measure fps/latency",
      "case folder (registered)", pipeline::RunTrack);
}

Command RoiTrackCommand() {
  return CaseCommand<track::RoiCaseOptions>(
      "roi-track", "RAVEN (seed 001): thin-plate-spline ESM/SCV tracking of a clicked region in both eyes and its point of interest in 3D",
      "stereo case folder", pipeline::RunRoiTrack);
}

Command SafetyVolumeCommand() {
  return CaseCommand<track::SafetyCaseOptions>(
      "safety-volume",
      "EnViSoRS (seed 000): a safety area tracked and reconstructed in a stereo live video, its safety volume and the tool gauge",
      "stereo case folder", pipeline::RunSafetyVolume);
}

Command OverlayCommand() {
  return CaseCommand<track::OverlayCaseOptions>(
      "overlay", "AR overlay video and PNG frames of the tracked video, with Tool Access Visualisation rings",
      "case folder (registered and tracked)", pipeline::RunOverlay);
}

Command ReplayCommand() {
  Command c;
  c.name = "replay";
  c.summary = "re-render a recorded session's overlay (as shown, TB only or none) and check it against what was shown";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<track::ReplayOptions>();
    options->Declare(set);
    return [options](CommandContext& context) {
      return context.Finish(pipeline::RunReplay(*options, context.progress(), context.cancel()));
    };
  };
  return c;
}

}  // namespace resectar::app
