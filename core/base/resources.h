// Files under resources/ (material and registration presets): found in the source tree the
// build was configured from, else in a `resources/` folder beside or above the executable (an
// installed or moved build).
#pragma once

#include <filesystem>
#include <string>

namespace resectar::base {

// The path of resources/<name>; throws IoError naming the places looked in when it is not found.
std::filesystem::path FindResource(const std::string& name);

}  // namespace resectar::base
