// `resectar track --case DIR [--video FILE | --camera N] [--realtime]`: the live AR loop (core
// paper §2.4–2.5), headless, with its speed measured. `resectar overlay --case DIR`: the overlay
// video and PNG frames of the tracked video.
#include "app/commands.h"

namespace resectar::app {

Command TrackCommand() {
  return CaseCommand<track::TrackCaseOptions>(
      "track", "live AR loop: track the registered organ in every frame, composite the overlay, measure fps/latency",
      "case folder (registered)", pipeline::RunTrack);
}

Command OverlayCommand() {
  return CaseCommand<track::OverlayCaseOptions>(
      "overlay", "AR overlay video and PNG frames of the tracked video, with Tool Access Visualisation rings",
      "case folder (registered and tracked)", pipeline::RunOverlay);
}

}  // namespace resectar::app
