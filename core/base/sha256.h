// SHA-256 (FIPS 180-4) of bytes and files, for the input hashes in reports and the stale-input
// check. Written here because none of the project's libraries (Eigen, OpenCV, VTK, Ceres, CGAL)
// exposes a cryptographic hash, and pulling in OpenSSL for one function is not worth it.
#pragma once

#include <filesystem>
#include <string>

namespace resectar::base {

// Lower-case hex digest of `bytes`.
std::string Sha256Hex(const std::string& bytes);

// Lower-case hex digest of a file, read in chunks. Throws IoError when it cannot be read.
std::string Sha256File(const std::filesystem::path& path);

}  // namespace resectar::base
