#include "core/base/staged_dir.h"

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <random>

#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"

namespace resectar::base {

namespace {

constexpr const char* kMarker = ".resectar-commit";
constexpr const char* kJournalPrefix = ".resectar-commit-";
constexpr const char* kStagingTag = ".staging-";

std::string NewId() {
  std::random_device rd;
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%d-%08x", static_cast<int>(::getpid()), rd());
  return buf;
}

// The pid a transaction id starts with (0 when it does not parse).
pid_t IdPid(const std::string& id) {
  try {
    return static_cast<pid_t>(std::stol(id.substr(0, id.find('-'))));
  } catch (const std::exception&) {
    return 0;
  }
}

bool ProcessAlive(pid_t pid) { return pid > 0 && (::kill(pid, 0) == 0 || errno == EPERM); }

std::string MarkerId(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_regular_file(dir / kMarker, ec)) return "";
  try {
    std::string s = ReadFileBytes(dir / kMarker, 4096);
    while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
    return s;
  } catch (const Error&) {
    return "";
  }
}

// Swaps two existing paths atomically; false when the file system cannot (then nothing moved).
bool Exchange(const fs::path& a, const fs::path& b) {
  return ::renameat2(AT_FDCWD, a.c_str(), AT_FDCWD, b.c_str(), RENAME_EXCHANGE) == 0;
}

// Moves `staging` in as `final_dir`; the old content (if any) ends up at `staging` or at
// `aside`. Throws IoError.
void SwapIn(const fs::path& staging, const fs::path& final_dir, const fs::path& aside) {
  std::error_code ec;
  if (fs::exists(final_dir, ec)) {
    if (Exchange(staging, final_dir)) return;
    const int err = errno;
    if (err != EINVAL && err != ENOSYS && err != ENOTSUP) {
      throw IoError(final_dir.string(), std::string("cannot swap in the new result: ") + std::strerror(err));
    }
    fs::rename(final_dir, aside, ec);
    if (ec) throw IoError(final_dir.string(), "cannot move the old result aside: " + ec.message());
  }
  fs::rename(staging, final_dir, ec);
  if (ec) throw IoError(final_dir.string(), "cannot move the new result in: " + ec.message());
}

fs::path AsidePath(const fs::path& staging) { return staging.string() + ".old"; }

fs::path JournalPath(const fs::path& first_final, const std::string& stage) {
  return first_final.parent_path() / (std::string(kJournalPrefix) + stage + "-" + first_final.filename().string() + ".json");
}

void SyncFileSystem(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return;
  ::syncfs(fd);
  ::close(fd);
}

}  // namespace

void FaultPoint(const std::string& stage, const std::string& point) {
  const char* fault = std::getenv("RESECTAR_FAULT");
  if (!fault || stage + ":" + point != fault) return;
  std::fprintf(stderr, "RESECTAR_FAULT: killing the process at %s:%s\n", stage.c_str(), point.c_str());
  std::fflush(stderr);
  ::kill(::getpid(), SIGKILL);
  ::pause();
}

ResultTransaction::ResultTransaction(std::string stage) : stage_(std::move(stage)), id_(NewId()) {}

ResultTransaction::~ResultTransaction() {
  if (!done_) Abort();
}

fs::path ResultTransaction::Stage(const fs::path& final_dir) {
  const fs::path abs = fs::absolute(final_dir).lexically_normal();
  const fs::path final_clean = abs.filename().empty() ? abs.parent_path() : abs;
  const fs::path staging = final_clean.parent_path() / ("." + final_clean.filename().string() + kStagingTag + id_);
  std::error_code ec;
  fs::create_directories(staging, ec);
  if (ec) throw IoError(staging.string(), "cannot create the staging folder: " + ec.message());
  entries_.push_back({final_clean, staging});
  return staging;
}

void ResultTransaction::Abort() {
  std::error_code ec;
  for (const auto& e : entries_) fs::remove_all(e.staging, ec);
  done_ = true;
}

void ResultTransaction::Commit() {
  if (done_) throw IoError(stage_, "result transaction used after it ended");
  if (entries_.empty()) {
    done_ = true;
    return;
  }
  for (const auto& e : entries_) WriteFileAtomic(e.staging / kMarker, id_ + "\n");
  // SIGKILL alone loses nothing in the page cache; a power cut would, so the new results reach
  // the disk before the journal promises them.
  SyncFileSystem(entries_.front().staging.parent_path());
  FaultPoint(stage_, "before-commit");

  nlohmann::json journal = {{"stage", stage_}, {"id", id_}, {"entries", nlohmann::json::array()}};
  for (const auto& e : entries_) {
    journal["entries"].push_back({{"final", e.final_dir.string()}, {"staging", e.staging.string()}});
  }
  const fs::path journal_path = JournalPath(entries_.front().final_dir, stage_);
  WriteFileAtomic(journal_path, journal.dump(2) + "\n");

  for (std::size_t i = 0; i < entries_.size(); ++i) {
    SwapIn(entries_[i].staging, entries_[i].final_dir, AsidePath(entries_[i].staging));
    if (i == 0) FaultPoint(stage_, "mid-commit");
  }
  FaultPoint(stage_, "after-commit");
  std::error_code ec;
  for (const auto& e : entries_) {
    fs::remove_all(e.staging, ec);
    fs::remove_all(AsidePath(e.staging), ec);
  }
  // The markers only tell an interrupted commit's halves apart; a finished result carries none
  // (so the same inputs still give the same bytes).
  for (const auto& e : entries_) fs::remove(e.final_dir / kMarker, ec);
  fs::remove(journal_path, ec);
  done_ = true;
}

std::vector<std::string> RecoverInterruptedCommits(const fs::path& folder, const std::string& only_for) {
  std::vector<std::string> done;
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) return done;
  std::vector<fs::path> journals, stagings;
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    const std::string name = entry.path().filename().string();
    if (!only_for.empty()) {
      const std::string journal_tail = "-" + only_for + ".json";
      const bool ours = (name.size() > journal_tail.size() &&
                         name.compare(name.size() - journal_tail.size(), journal_tail.size(), journal_tail) == 0) ||
                        name.rfind("." + only_for + kStagingTag, 0) == 0;
      if (!ours) continue;
    }
    if (name.rfind(kJournalPrefix, 0) == 0 && entry.path().extension() == ".json") journals.push_back(entry.path());
    else if (!name.empty() && name[0] == '.' && name.find(kStagingTag) != std::string::npos) stagings.push_back(entry.path());
  }
  for (const fs::path& jp : journals) {
    const nlohmann::json j = nlohmann::json::parse(ReadFileBytes(jp, 1u << 20), nullptr, false);
    if (j.is_discarded() || !j.contains("id") || !j.contains("entries") || !j["entries"].is_array()) {
      throw FormatError(jp.string(), "an interrupted commit's journal is unreadable; remove it by hand after "
                                     "checking the result folders it names");
    }
    const std::string id = j["id"].get<std::string>();
    if (ProcessAlive(IdPid(id))) continue;  // still committing (in this process too: another thread)
    for (const auto& e : j["entries"]) {
      const fs::path final_dir = e.at("final").get<std::string>();
      const fs::path staging = e.at("staging").get<std::string>();
      if (MarkerId(final_dir) != id && MarkerId(staging) == id) {
        SwapIn(staging, final_dir, AsidePath(staging));
        done.push_back("finished an interrupted commit of " + final_dir.string() + " (" +
                       j.value("stage", std::string("?")) + ")");
      }
      fs::remove_all(staging, ec);
      fs::remove_all(AsidePath(staging), ec);
      if (MarkerId(final_dir) == id) fs::remove(final_dir / kMarker, ec);
    }
    fs::remove(jp, ec);
    done.push_back("an interrupted `" + j.value("stage", std::string("?")) + "` commit in " + folder.string() +
                   " is complete (its journal and old copies removed)");
  }
  for (const fs::path& s : stagings) {
    if (!fs::exists(s, ec)) continue;
    const std::string name = s.filename().string();
    std::string id = name.substr(name.find(kStagingTag) + std::strlen(kStagingTag));
    if (id.size() > 4 && id.compare(id.size() - 4, 4, ".old") == 0) id.resize(id.size() - 4);
    if (ProcessAlive(IdPid(id))) continue;  // someone is writing it
    fs::remove_all(s, ec);
    done.push_back("removed " + s.string() + ", left by an interrupted run");
  }
  return done;
}

}  // namespace resectar::base
