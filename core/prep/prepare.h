// Pre-operative model preparation (core paper §2.1, DESIGN.md §4): segmented organ and tumours
// (surfaces or a label volume) → repaired surfaces → safe margins → tetrahedral St
// Venant-Kirchhoff model (the paper's 6 mm grid, or a conforming TetGen mesh) with embedded
// organ, tumour and margin surfaces → the model package in CASE/model/.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/progress.h"
#include "core/geometry/surface_ops.h"
#include "core/geometry/surface_repair.h"
#include "core/prep/tetgen.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::prep {

enum class Mesher { kGrid, kTetgen };  // the core paper's vertex grid; a conforming TetGen mesh
const char* ToString(Mesher m);

struct PrepareOptions {
  Mesher mesher = Mesher::kGrid;
  double spacing_mm = 6.0;       // grid spacing h [mm]
  std::optional<double> margin_mm;  // safe margin w for every tumour [mm]; unset: per tumour
                                    // from case.json (default 5)
  double margin_voxel_mm = 0.0;  // distance-grid spacing for margins [mm]; 0: w/8
  bool units_check = true;       // refuse organs whose size says "wrong unit"
  TetgenOptions tetgen;
  int tetgen_surface_triangles = 2000;  // the organ surface is decimated to this for TetGen
                                        // (the FEM need not follow every segmentation voxel)
  geometry::RepairOptions repair;
  geometry::LabelSurfaceOptions label_surface;
  // The flags of `prepare` (and the GUI's Prepare form).
  void Declare(base::OptionSet& set);
  bool Check() const;
};

struct PrepareResult {
  bool ok = false;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs;   // case-relative
  std::vector<std::string> outputs;  // case-relative
  std::vector<std::string> warnings;
};

// Runs the whole preparation and writes CASE/model/ (replacing an older package only when the
// new one is complete). Throws base::Error subclasses for bad input (naming the file and the
// problem); nothing is written then.
PrepareResult RunPrepare(const std::filesystem::path& case_dir, const PrepareOptions& options,
                         const base::Progress& progress = base::Progress());

}  // namespace resectar::prep
