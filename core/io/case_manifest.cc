#include "core/io/case_manifest.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::io {

using base::FormatError;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

// A case-relative path: not absolute, no "..", not empty.
std::string CheckRelative(const std::string& p, const std::string& source, const std::string& field) {
  if (p.empty()) throw FormatError(source, "path is empty", "field '" + field + "'");
  const fs::path path(p);
  if (path.is_absolute()) {
    throw FormatError(source, "must be relative to the case folder, not '" + p + "'",
                      "field '" + field + "'");
  }
  for (const auto& part : path.lexically_normal()) {
    if (part == "..") {
      throw FormatError(source, "'" + p + "' points outside the case folder", "field '" + field + "'");
    }
  }
  return path.lexically_normal().generic_string();
}

const json& Field(const json& obj, const char* key, const std::string& source,
                  const std::string& prefix) {
  if (!obj.contains(key)) {
    throw FormatError(source, "missing", "field '" + prefix + key + "'");
  }
  return obj.at(key);
}

std::string String(const json& v, const std::string& source, const std::string& field) {
  if (!v.is_string()) throw FormatError(source, "must be a string", "field '" + field + "'");
  return v.get<std::string>();
}

std::string OptionalPath(const json& obj, const char* key, const std::string& source,
                         const std::string& prefix) {
  if (!obj.contains(key) || obj.at(key).is_null()) return "";
  return CheckRelative(String(obj.at(key), source, prefix + key), source, prefix + key);
}

}  // namespace

CaseManifest CaseManifest::FromJson(const json& j, const std::string& source) {
  if (!j.is_object()) throw FormatError(source, "case.json must hold a JSON object");
  CaseManifest m;
  const json& version = Field(j, "schema_version", source, "");
  if (!version.is_number_integer()) throw FormatError(source, "must be an integer", "field 'schema_version'");
  m.schema_version = version.get<int>();
  if (m.schema_version != kCaseSchemaVersion) {
    throw FormatError(source, "version " + std::to_string(m.schema_version) +
                                  " is not supported (this ResectAR reads version " +
                                  std::to_string(kCaseSchemaVersion) + ")",
                      "field 'schema_version'");
  }
  m.units = String(Field(j, "units", source, ""), source, "units");
  if (m.units != "mm") {
    throw FormatError(source, "must be \"mm\" (ResectAR works in millimetres), not \"" + m.units + "\"",
                      "field 'units'");
  }
  if (j.contains("name")) m.name = String(j["name"], source, "name");
  if (j.contains("organ_type")) m.organ_type = String(j["organ_type"], source, "organ_type");
  const json& preop = Field(j, "preop", source, "");
  if (!preop.is_object()) throw FormatError(source, "must be an object", "field 'preop'");
  if (preop.contains("space")) {
    m.preop_space = String(preop["space"], source, "preop.space");
    if (m.preop_space != "RAS" && m.preop_space != "LPS") {
      throw FormatError(source, "must be \"RAS\" or \"LPS\"", "field 'preop.space'");
    }
  }
  m.organ = OptionalPath(preop, "organ", source, "preop.");
  if (preop.contains("label_volume")) {
    const json& lv = preop["label_volume"];
    if (!lv.is_object()) throw FormatError(source, "must be an object", "field 'preop.label_volume'");
    m.label_volume = CheckRelative(String(Field(lv, "path", source, "preop.label_volume."), source,
                                          "preop.label_volume.path"),
                                   source, "preop.label_volume.path");
    const json& labels = Field(lv, "labels", source, "preop.label_volume.");
    if (!labels.is_object()) {
      throw FormatError(source, "must map label values to {role, name}", "field 'preop.label_volume.labels'");
    }
    for (const auto& [key, value] : labels.items()) {
      const std::string field = "preop.label_volume.labels." + key;
      std::size_t used = 0;
      int label = 0;
      try {
        label = std::stoi(key, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != key.size() || key.empty()) throw FormatError(source, "label keys must be integers", "field '" + field + "'");
      if (!value.is_object()) throw FormatError(source, "must be {\"role\", \"name\"}", "field '" + field + "'");
      LabelEntry e;
      e.role = String(Field(value, "role", source, field + "."), source, field + ".role");
      if (e.role != "organ" && e.role != "tumour" && e.role != "other") {
        throw FormatError(source, "must be \"organ\", \"tumour\" or \"other\"", "field '" + field + ".role'");
      }
      e.name = value.contains("name") ? String(value["name"], source, field + ".name") : key;
      m.labels[label] = e;
    }
  }
  if (m.organ.empty() && m.label_volume.empty()) {
    throw FormatError(source, "needs an organ surface ('organ') or a label volume ('label_volume')",
                      "field 'preop'");
  }
  if (preop.contains("tumours")) {
    const json& tumours = preop["tumours"];
    if (!tumours.is_array()) throw FormatError(source, "must be an array", "field 'preop.tumours'");
    for (std::size_t i = 0; i < tumours.size(); ++i) {
      const std::string field = "preop.tumours[" + std::to_string(i) + "]";
      const json& t = tumours[i];
      if (!t.is_object()) throw FormatError(source, "must be an object", "field '" + field + "'");
      TumourEntry e;
      e.name = String(Field(t, "name", source, field + "."), source, field + ".name");
      e.surface = OptionalPath(t, "surface", source, field + ".");
      if (t.contains("margin_mm")) {
        if (!t["margin_mm"].is_number()) throw FormatError(source, "must be a number", "field '" + field + ".margin_mm'");
        e.margin_mm = t["margin_mm"].get<double>();
        if (!std::isfinite(e.margin_mm) || e.margin_mm < 0 || e.margin_mm > 50) {
          throw FormatError(source, "must be between 0 and 50 mm", "field '" + field + ".margin_mm'");
        }
      }
      m.tumours.push_back(e);
    }
  }
  m.calibration = CheckRelative(String(Field(j, "calibration", source, ""), source, "calibration"),
                                source, "calibration");
  if (j.contains("video")) {
    const json& v = j["video"];
    if (!v.is_object()) throw FormatError(source, "must be an object", "field 'video'");
    m.exploration_video = OptionalPath(v, "exploration", source, "video.");
    m.live_video = OptionalPath(v, "live", source, "video.");
    // Stereo laparoscopes: the right eye's videos as separate files, frame-synchronous.
    m.exploration_video_right = OptionalPath(v, "exploration_right", source, "video.");
    m.live_video_right = OptionalPath(v, "live_right", source, "video.");
  }
  m.ports = OptionalPath(j, "ports", source, "");
  m.ground_truth = OptionalPath(j, "ground_truth", source, "");
  static const char* kKnown[] = {"schema_version", "units", "name", "organ_type", "preop",
                                 "calibration", "video", "ports", "ground_truth"};
  for (const auto& [key, value] : j.items()) {
    if (std::find(std::begin(kKnown), std::end(kKnown), key) == std::end(kKnown)) m.extra[key] = value;
  }
  return m;
}

json CaseManifest::ToJson() const {
  json j = extra;
  j["schema_version"] = schema_version;
  j["units"] = units;
  if (!name.empty()) j["name"] = name;
  j["organ_type"] = organ_type;
  json preop = json::object();
  if (!preop_space.empty()) preop["space"] = preop_space;
  if (!organ.empty()) preop["organ"] = organ;
  if (!label_volume.empty()) {
    json labels_json = json::object();
    for (const auto& [value, e] : labels) {
      labels_json[std::to_string(value)] = {{"role", e.role}, {"name", e.name}};
    }
    preop["label_volume"] = {{"path", label_volume}, {"labels", labels_json}};
  }
  json tumours_json = json::array();
  for (const auto& t : tumours) {
    json e = {{"name", t.name}, {"margin_mm", t.margin_mm}};
    if (!t.surface.empty()) e["surface"] = t.surface;
    tumours_json.push_back(e);
  }
  preop["tumours"] = tumours_json;
  j["preop"] = preop;
  j["calibration"] = calibration;
  json video = json::object();
  if (!exploration_video.empty()) video["exploration"] = exploration_video;
  if (!live_video.empty()) video["live"] = live_video;
  if (!exploration_video_right.empty()) video["exploration_right"] = exploration_video_right;
  if (!live_video_right.empty()) video["live_right"] = live_video_right;
  if (!video.empty()) j["video"] = video;
  if (!ports.empty()) j["ports"] = ports;
  if (!ground_truth.empty()) j["ground_truth"] = ground_truth;
  return j;
}

std::vector<std::pair<std::string, std::string>> CaseManifest::ReferencedPaths() const {
  std::vector<std::pair<std::string, std::string>> out;
  if (!organ.empty()) out.emplace_back("preop.organ", organ);
  if (!label_volume.empty()) out.emplace_back("preop.label_volume.path", label_volume);
  for (std::size_t i = 0; i < tumours.size(); ++i) {
    if (!tumours[i].surface.empty()) {
      out.emplace_back("preop.tumours[" + std::to_string(i) + "].surface", tumours[i].surface);
    }
  }
  out.emplace_back("calibration", calibration);
  if (!exploration_video.empty()) out.emplace_back("video.exploration", exploration_video);
  if (!live_video.empty()) out.emplace_back("video.live", live_video);
  if (!exploration_video_right.empty()) out.emplace_back("video.exploration_right", exploration_video_right);
  if (!live_video_right.empty()) out.emplace_back("video.live_right", live_video_right);
  if (!ports.empty()) out.emplace_back("ports", ports);
  if (!ground_truth.empty()) out.emplace_back("ground_truth", ground_truth);
  return out;
}

bool IsCaseFolder(const fs::path& dir) {
  std::error_code ec;
  return fs::is_regular_file(dir / "case.json", ec);
}

CaseManifest LoadCase(const fs::path& case_dir) {
  std::error_code ec;
  if (!fs::is_directory(case_dir, ec)) throw base::IoError(case_dir.string(), "case folder not found");
  const fs::path file = case_dir / "case.json";
  if (!fs::exists(file, ec)) throw base::IoError(file.string(), "not found: this folder is not a case");
  const std::string text = base::ReadFileBytes(file, 16u << 20);
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) throw FormatError(file.string(), "not valid JSON");
  return CaseManifest::FromJson(j, file.string());
}

void SaveCase(const fs::path& case_dir, const CaseManifest& manifest) {
  const json j = manifest.ToJson();
  CaseManifest::FromJson(j, (case_dir / "case.json").string());  // validate before writing
  base::WriteFileAtomic(case_dir / "case.json", j.dump(2) + "\n");
}

std::vector<std::string> CheckCaseFiles(const fs::path& case_dir, const CaseManifest& m) {
  std::vector<std::string> missing;
  for (const auto& [field, path] : m.ReferencedPaths()) {
    std::error_code ec;
    if (!fs::exists(case_dir / path, ec)) missing.push_back(field + ": " + path + " is missing");
  }
  return missing;
}

std::string StructureFileName(const std::string& stem, std::size_t i) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "_%02zu.vtp", i + 1);
  return stem + buf;
}

}  // namespace resectar::io
