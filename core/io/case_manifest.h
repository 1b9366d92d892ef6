// The case manifest case.json (schema version 1, DESIGN.md §3). All paths are relative to the
// case folder and must stay inside it. Loading validates structure and types and names the
// offending field; CheckCaseFiles lists referenced files that are missing.
//
//   {
//     "schema_version": 1,
//     "units": "mm",
//     "name": "sample-kidney",
//     "organ_type": "kidney",                 // a material preset name
//     "preop": {
//       "space": "RAS",                       // optional: the frame of the pre-op files
//       "organ": "preop/organ.stl",           // organ surface, or
//       "label_volume": {"path": "preop/labels.nii.gz",
//                        "labels": {"1": {"role": "organ", "name": "kidney"},
//                                   "2": {"role": "tumour", "name": "T1"}}},
//       "tumours": [{"name": "T1", "surface": "preop/tumour_01.stl", "margin_mm": 5.0}]
//     },
//     "calibration": "calibration/camera.yml",
//     "video": {"exploration": "video/exploration.mp4", "live": "video/live.mp4"},
//     "ports": "ports.json",
//     "ground_truth": "ground_truth"
//   }
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace resectar::io {

constexpr int kCaseSchemaVersion = 1;

struct TumourEntry {
  std::string name;
  std::string surface;        // relative path; empty when the tumour comes from the label volume
  double margin_mm = 5.0;     // safe-margin width w [mm] (DESIGN.md §4)
};

struct LabelEntry {
  std::string role;  // "organ", "tumour" or "other"
  std::string name;
};

struct CaseManifest {
  int schema_version = kCaseSchemaVersion;
  std::string units = "mm";
  std::string name;
  std::string organ_type = "kidney";
  std::string preop_space;  // "", "RAS" or "LPS"
  std::string organ;        // relative path of the organ surface (or empty)
  std::string label_volume;  // relative path of the label volume (or empty)
  std::map<int, LabelEntry> labels;
  std::vector<TumourEntry> tumours;
  std::string calibration;
  std::string exploration_video;
  std::string live_video;
  std::string exploration_video_right;  // stereo: right-eye videos (empty for mono)
  std::string live_video_right;
  std::string ports;
  std::string ground_truth;
  nlohmann::json extra = nlohmann::json::object();  // unknown top-level keys, kept on save

  nlohmann::json ToJson() const;
  // Validates and converts; throws FormatError naming `source` and the field.
  static CaseManifest FromJson(const nlohmann::json& j, const std::string& source);

  // Every file path the manifest names, with the field that names it.
  std::vector<std::pair<std::string, std::string>> ReferencedPaths() const;
};

// The file name of tumour i's (0-based) surface of a kind in model/, registration/ and
// ground_truth/: StructureFileName("tumour", 0) == "tumour_01.vtp" (DESIGN.md §3).
std::string StructureFileName(const std::string& stem, std::size_t i);

// Loads DIR/case.json. Throws IoError when the folder or file is missing, FormatError for
// invalid JSON or fields.
CaseManifest LoadCase(const std::filesystem::path& case_dir);

// Saves DIR/case.json atomically (validating the paths first).
void SaveCase(const std::filesystem::path& case_dir, const CaseManifest& manifest);

// "field: path is missing" for every referenced file or folder not present under case_dir.
std::vector<std::string> CheckCaseFiles(const std::filesystem::path& case_dir,
                                        const CaseManifest& manifest);

// True when `dir` holds a case.json.
bool IsCaseFolder(const std::filesystem::path& dir);

}  // namespace resectar::io
