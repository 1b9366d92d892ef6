// `ports`: define a case's incision ports (issue 15) — entered as measured positions in the
// laparoscope frame at a named exploration frame (as the core paper measured them on the pelvic
// trainer), or estimated where tool shafts marked in keyframes converge (recon/port_estimate.h,
// through the SfM keyframe poses scaled to mm by the registration). Writes ports.json (an
// existing one is replaced only with `force`, and kept as ports.previous.json) and names it in
// case.json.
//
// shafts.json: {"schema_version": 1, "ports": [{"name": "left", "shafts": [
//     {"frame": 130, "edges": [[[x, y], [x, y]], [[x, y], [x, y]]]}, ...]}, ...]}
// — per view, two points on each of the shaft's two edges, in pixels of the undistorted keyframe
// image (as annotations are); a port needs three or more views, of two or more tool positions.
#pragma once

#include <string>
#include <vector>

#include "core/base/option_set.h"
#include "core/pipeline/stage.h"
#include "core/recon/port_estimate.h"

namespace resectar::pipeline {

struct PortsOptions {
  std::string measured;       // "left=-70,60,150;right=70,60,150" [mm, laparoscope frame at `frame`]
  std::string shafts;         // shafts.json
  int frame = -1;             // the exploration frame of the laparoscope frame (-1: measured 0, shafts the
                              // first posed keyframe)
  double click_sigma_px = 1.5;  // the marking error assumed for the stated uncertainty
  bool force = false;
  void Declare(base::OptionSet& set);
  bool Check() const;
};

// shafts.json, read and checked (every pixel inside the width × height image; a FormatError names
// the field), and written (pixels to 0.01 px, atomically).
struct MarkedPort {
  std::string name;
  std::vector<recon::ShaftMark> marks;
};
std::vector<MarkedPort> ReadShafts(const fs::path& path, int width, int height);
void WriteShafts(const fs::path& path, const std::vector<MarkedPort>& ports);

StageResult RunPorts(const fs::path& case_dir, const PortsOptions& options, const base::ProgressCallback& progress = {},
                     const base::CancellationToken& cancel = {});

}  // namespace resectar::pipeline
