// The report every result-producing command writes to CASE/reports/<command>.json
// (DESIGN.md §3): command, status "ok"|"failed", message, elapsed_s, version, the effective
// options, the inputs (paths relative to the case + SHA-256) and the metrics (flat; a
// distribution as {"median","p95","max"}; counts as integers; rates as fractions). Reports
// also list the outputs they wrote, which is what the stale-input check reads.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace resectar::base {

namespace fs = std::filesystem;

struct FileRecord {
  std::string path;    // relative to the case folder, '/' separated
  std::string sha256;  // hex digest at the time the command ran
};

struct Report {
  std::string command;
  std::string status = "ok";  // "ok", "warning" (ok, with warnings) or "failed"
  std::string message;
  double elapsed_s = 0.0;
  std::string version;
  nlohmann::json options = nlohmann::json::object();
  std::vector<FileRecord> inputs;
  std::vector<FileRecord> outputs;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> warnings;

  nlohmann::json ToJson() const;
  // Throws FormatError naming `source` when the JSON lacks a field or has a wrong type.
  static Report FromJson(const nlohmann::json& j, const std::string& source);
};

// The program version, e.g. "0.1.0".
std::string Version();

// Builds the record of a file inside the case (hashing it): `file` is absolute or relative to
// the case folder (never to the working directory). Throws IoError.
FileRecord RecordFile(const fs::path& case_dir, const fs::path& file);

// Writes CASE/reports/<report.command>.json atomically; returns its path.
fs::path WriteReport(const fs::path& case_dir, const Report& report);

// Writes a report to any path atomically (for commands that work outside a case).
void WriteReportFile(const fs::path& path, const Report& report);

// Reads CASE/reports/<command>.json. Throws IoError / FormatError.
Report ReadReport(const fs::path& case_dir, const std::string& command);

// A distribution as the reports want it: {"median", "p95", "max"} (empty input: all null).
nlohmann::json Distribution(std::vector<double> values);

// Warnings for inputs whose producing stage is out of date. For each input (relative to the
// case), finds the report that lists it as an output; warns when the file changed since that
// stage wrote it, or when one of that stage's own inputs changed since it ran.
std::vector<std::string> FindStaleInputs(const fs::path& case_dir,
                                         const std::vector<std::string>& inputs);

}  // namespace resectar::base
