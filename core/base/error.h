// Typed errors for the I/O and user-input boundaries (DESIGN.md §2, "Errors, three tiers").
// Every message names the file (or option) and says what is wrong, in one line, so that the
// CLI can print it as its one-line reason and the GUI can show it as is.
#pragma once

#include <stdexcept>
#include <string>

namespace resectar::base {

// Base of every error a user can cause. Never thrown for programmer bugs (use assertions).
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// A file or folder cannot be opened, read or written (missing, permission, disk full).
class IoError : public Error {
 public:
  IoError(const std::string& path, const std::string& problem)
      : Error(path + ": " + problem), path_(path) {}
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// A file could be read but its content is malformed or unsupported. `where` is optional
// context such as "line 12", "byte 84" or "field 'preop.organ'".
class FormatError : public Error {
 public:
  FormatError(const std::string& path, const std::string& problem, const std::string& where = "")
      : Error(path + ": " + (where.empty() ? "" : where + ": ") + problem), path_(path) {}
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// Bad user input that is not a file: option values, command-line arguments, unit mistakes.
class InputError : public Error {
 public:
  using Error::Error;
};

// An external program (colmap, tetgen) is missing, failed or timed out.
class ExternalProgramError : public Error {
 public:
  using Error::Error;
};

// Long work stopped because its cancellation token was set.
class CancelledError : public Error {
 public:
  CancelledError() : Error("cancelled") {}
};

}  // namespace resectar::base
