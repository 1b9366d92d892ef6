// What `resectar info` says about a file or a case folder: kind, counts, bounds and size in
// mm, units hint, closedness/manifoldness, what is missing or invalid. Shared by the CLI and
// the GUI's file inspector.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace resectar::io {

struct Description {
  std::string path;
  std::string kind;               // "surface mesh", "label volume", "case", ...
  nlohmann::ordered_json details = nlohmann::ordered_json::object();
  std::vector<std::string> warnings;  // readable but suspicious (open surface, units)
  std::vector<std::string> errors;    // missing or unreadable parts (cases)
  bool ok() const { return errors.empty(); }

  nlohmann::ordered_json ToJson() const;
  std::string ToText() const;
};

// Describes any supported file, a COLMAP model folder or a case folder. Throws the readers'
// errors (IoError, FormatError, InputError) for a single file that cannot be read; for a case,
// problems with its parts are collected in `errors` instead.
Description Describe(const std::filesystem::path& path);

}  // namespace resectar::io
