// `new-case`: a case folder assembled from a user's own files (issue 15: "new cases from real
// data") — the segmented organ and tumours (surfaces, or a label volume with its label roles),
// the laparoscope's calibration, the exploration video, the live video (or a camera device) and
// optionally the measured ports. Everything is read and checked before anything is written:
//
//  - surfaces and label volumes by the readers `info` uses (their warnings — an open surface,
//    a label volume without tumour labels — are passed on; prepare repairs surfaces);
//  - units: an organ whose largest extent is not 20–600 mm (a tumour 1–600 mm) is refused as
//    probably not in mm (a mesh in metres is 0.11 "mm" across), unless no_units_check;
//  - the space: --space RAS|LPS must agree with what a file declares (STL SPACE= header, NIfTI);
//  - every video opens and decodes, and has the calibration's image size (or twice its width,
//    side-by-side stereo, with a stereo calibration); a stereo laparoscope's right eye may come
//    as its own file (--exploration-right, --live-right), which needs a stereo calibration and a
//    one-eye left video of the same size, and is warned about when its frame count differs from
//    the left's;
//  - ports.json by its reader, its frame inside the exploration video.
//
// Files are copied (default) or symbolically linked into the case's usual places (preop/,
// calibration/, video/, ports.json); the case is written beside `out` and moved in complete,
// then described as `info` would and refused when that finds a problem. A failed run leaves
// nothing behind and never touches an existing folder.
#pragma once

#include <string>
#include <vector>

#include "core/base/option_set.h"
#include "core/pipeline/stage.h"

namespace resectar::pipeline {

struct NewCaseOptions {
  std::string out;                   // new or empty folder
  std::string organ;                 // organ surface, or
  std::vector<std::string> tumours;  // tumour surfaces (with `organ`)
  std::string label_volume;          // a label volume instead of surfaces, with
  std::string labels;                // its roles: "organ=1,tumour=2,tumour=3,other=4"
  std::string space;                 // "", "RAS" or "LPS": the pre-operative files' frame
  std::string calibration;
  std::string exploration;           // exploration video
  std::string exploration_right;     // its right eye, a frame-synchronous file (stereo, optional)
  std::string live;                  // live video, or
  std::string live_right;            // its right eye (stereo, optional; needs --live)
  int camera = -1;                   // a live camera device /dev/videoN (recorded for track)
  std::string ports;                 // ports.json (optional)
  std::string name;                  // case name (default: the folder's name)
  std::string organ_type = "kidney"; // material preset
  double margin_mm = 5.0;            // every tumour's safe margin
  bool link = false;                 // symbolic links instead of copies
  bool no_units_check = false;
  void Declare(base::OptionSet& set);
  bool Check() const;
};

// Parses "organ=1,tumour=2,other=4" into label → role; throws InputError naming the entry.
std::map<int, std::string> ParseLabelRoles(const std::string& text);

StageResult RunNewCase(const NewCaseOptions& options, const base::ProgressCallback& progress = {},
                       const base::CancellationToken& cancel = {});

}  // namespace resectar::pipeline
