#include "core/base/stats.h"
#include "core/base/report.h"

#include <algorithm>
#include <map>
#include <cmath>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/sha256.h"
#include "resectar_version.h"

namespace resectar::base {

using nlohmann::json;

std::string Version() { return RESECTAR_VERSION; }

namespace {
json RecordsToJson(const std::vector<FileRecord>& records) {
  json a = json::array();
  for (const auto& r : records) a.push_back({{"path", r.path}, {"sha256", r.sha256}});
  return a;
}

std::vector<FileRecord> RecordsFromJson(const json& j, const std::string& field,
                                        const std::string& source) {
  std::vector<FileRecord> out;
  if (!j.contains(field)) return out;
  if (!j[field].is_array()) throw FormatError(source, "must be an array", "field '" + field + "'");
  for (const auto& e : j[field]) {
    if (!e.is_object() || !e.contains("path") || !e["path"].is_string() ||
        !e.contains("sha256") || !e["sha256"].is_string()) {
      throw FormatError(source, "entries need string 'path' and 'sha256'", "field '" + field + "'");
    }
    out.push_back({e["path"].get<std::string>(), e["sha256"].get<std::string>()});
  }
  return out;
}
}  // namespace

json Report::ToJson() const {
  json j;
  j["command"] = command;
  j["status"] = status;
  j["message"] = message;
  j["elapsed_s"] = elapsed_s;
  j["version"] = version.empty() ? Version() : version;
  j["options"] = options;
  j["inputs"] = RecordsToJson(inputs);
  j["outputs"] = RecordsToJson(outputs);
  j["metrics"] = metrics;
  j["warnings"] = warnings;
  return j;
}

Report Report::FromJson(const json& j, const std::string& source) {
  if (!j.is_object()) throw FormatError(source, "a report must be a JSON object");
  Report r;
  auto str = [&](const char* key) {
    if (!j.contains(key) || !j[key].is_string()) {
      throw FormatError(source, "missing or not a string", std::string("field '") + key + "'");
    }
    return j[key].get<std::string>();
  };
  r.command = str("command");
  r.status = str("status");
  if (r.status != "ok" && r.status != "warning" && r.status != "failed") {
    throw FormatError(source, "must be \"ok\", \"warning\" or \"failed\"", "field 'status'");
  }
  r.message = j.value("message", "");
  if (j.contains("elapsed_s") && j["elapsed_s"].is_number()) r.elapsed_s = j["elapsed_s"];
  r.version = j.value("version", "");
  if (j.contains("options")) r.options = j["options"];
  r.inputs = RecordsFromJson(j, "inputs", source);
  r.outputs = RecordsFromJson(j, "outputs", source);
  if (j.contains("metrics")) r.metrics = j["metrics"];
  if (j.contains("warnings") && j["warnings"].is_array()) {
    for (const auto& w : j["warnings"]) {
      if (w.is_string()) r.warnings.push_back(w.get<std::string>());
    }
  }
  return r;
}

FileRecord RecordFile(const fs::path& case_dir, const fs::path& file) {
  const fs::path abs = file.is_absolute() ? file : case_dir / file;
  std::error_code ec;
  fs::path rel = fs::relative(abs, case_dir, ec);
  if (ec || rel.empty()) rel = abs;
  return {rel.generic_string(), Sha256File(abs)};
}

fs::path WriteReport(const fs::path& case_dir, const Report& report) {
  const fs::path path = case_dir / "reports" / (report.command + ".json");
  WriteReportFile(path, report);
  return path;
}

void WriteReportFile(const fs::path& path, const Report& report) {
  WriteFileAtomic(path, report.ToJson().dump(2) + "\n");
}

Report ReadReport(const fs::path& case_dir, const std::string& command) {
  const fs::path path = case_dir / "reports" / (command + ".json");
  const std::string text = ReadFileBytes(path, 64u << 20);
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) throw FormatError(path.string(), "not valid JSON");
  return Report::FromJson(j, path.string());
}

json Distribution(std::vector<double> values) {
  values.erase(std::remove_if(values.begin(), values.end(),
                              [](double v) { return !std::isfinite(v); }),
               values.end());
  if (values.empty()) return {{"median", nullptr}, {"p95", nullptr}, {"max", nullptr}};
  return {{"median", Quantile(values, 0.5)}, {"p95", Quantile(values, 0.95)},
          {"max", *std::max_element(values.begin(), values.end())}};
}

std::vector<std::string> FindStaleInputs(const fs::path& case_dir,
                                         const std::vector<std::string>& inputs) {
  std::vector<std::string> warnings;
  const fs::path reports_dir = case_dir / "reports";
  std::error_code ec;
  if (!fs::is_directory(reports_dir, ec)) return warnings;
  std::vector<Report> reports;
  for (const auto& entry : fs::directory_iterator(reports_dir, ec)) {
    if (entry.path().extension() != ".json") continue;
    try {
      reports.push_back(ReadReport(case_dir, entry.path().stem().string()));
    } catch (const Error&) {
      // An unreadable report cannot vouch for anything; the file checks below skip it.
    }
  }
  // Each file hashed once (a video or a dense cloud is an input of several reports).
  std::map<std::string, std::string> hashed;
  auto current_hash = [&](const std::string& rel) -> std::string {
    const auto known = hashed.find(rel);
    if (known != hashed.end()) return known->second;
    std::string h;
    std::error_code e;
    if (fs::exists(case_dir / rel, e)) {
      try {
        h = Sha256File(case_dir / rel);
      } catch (const Error&) {
        h.clear();
      }
    }
    hashed.emplace(rel, h);
    return h;
  };
  for (const auto& input : inputs) {
    const std::string rel = fs::path(input).lexically_normal().generic_string();
    for (const auto& r : reports) {
      if (r.status == "failed") continue;
      const auto out = std::find_if(r.outputs.begin(), r.outputs.end(),
                                    [&](const FileRecord& f) { return f.path == rel; });
      if (out == r.outputs.end()) continue;
      if (current_hash(rel) != out->sha256) {
        warnings.push_back(rel + " changed since `" + r.command +
                           "` wrote it; results built on it may not match its report");
      }
      for (const auto& in : r.inputs) {
        const std::string now = current_hash(in.path);
        if (now != in.sha256) {
          warnings.push_back(rel + " was made by `" + r.command + "` from " + in.path + ", which " +
                             (now.empty() ? "is gone" : "has changed") + " since; rerun `" +
                             r.command + "`");
        }
      }
    }
  }
  return warnings;
}

}  // namespace resectar::base
