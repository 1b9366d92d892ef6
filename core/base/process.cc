#include "core/base/process.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <sstream>

#include "core/base/error.h"
#include "core/base/options.h"

extern char** environ;

namespace resectar::base {

bool ProcessOptions::Check() const {
  RESECTAR_CHECK_OPTION(!argv.empty());
  RESECTAR_CHECK_OPTION(!argv[0].empty());
  RESECTAR_CHECK_OPTION(timeout_s == timeout_s);  // not NaN
  return true;
}

std::string FindProgram(const std::string& program) {
  auto executable = [](const std::string& p) {
    struct stat st;
    return ::stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(p.c_str(), X_OK) == 0;
  };
  if (program.find('/') != std::string::npos) return executable(program) ? program : "";
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "/usr/local/bin:/usr/bin:/bin");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    if (dir.empty()) dir = ".";
    const std::string candidate = dir + "/" + program;
    if (executable(candidate)) return candidate;
  }
  return "";
}

namespace {
constexpr std::size_t kMaxCapturedBytes = 16u << 20;

std::string Quote(const std::vector<std::string>& argv) {
  std::string s;
  for (const auto& a : argv) s += (s.empty() ? "" : " ") + a;
  return s;
}
}  // namespace

ProcessResult RunProcess(const ProcessOptions& options) {
  CheckOptions(options, "process");
  const std::string exe = FindProgram(options.argv[0]);
  if (exe.empty()) {
    std::string msg = "program '" + options.argv[0] + "' not found on PATH";
    if (!options.debian_package.empty()) {
      msg += "; install the Debian package '" + options.debian_package +
             "' (apt-get install " + options.debian_package + ")";
    }
    throw ExternalProgramError(msg);
  }

  int pipe_fds[2];
  if (::pipe2(pipe_fds, O_CLOEXEC) != 0) {
    throw ExternalProgramError("cannot create a pipe for '" + exe + "': " + std::strerror(errno));
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDERR_FILENO);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  if (!options.working_dir.empty()) {
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 29))
    posix_spawn_file_actions_addchdir_np(&actions, options.working_dir.c_str());
#else
#error "posix_spawn_file_actions_addchdir_np is required"
#endif
  }
  // A process group of its own, so that a timeout kills the program and its children.
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP);
  posix_spawnattr_setpgroup(&attr, 0);

  std::vector<char*> argv;
  for (const auto& a : options.argv) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  // The child's environment: ours plus the options' variables (never set in our own process).
  std::vector<std::string> env_strings;
  for (char** e = environ; e && *e; ++e) {
    const std::string entry = *e;
    const std::string name = entry.substr(0, entry.find('='));
    bool replaced = false;
    for (const auto& [n, v] : options.environment) replaced = replaced || (n == name && !options.keep_existing);
    if (!replaced) env_strings.push_back(entry);
  }
  for (const auto& [n, v] : options.environment) {
    if (options.keep_existing && std::getenv(n.c_str())) continue;
    env_strings.push_back(n + "=" + v);
  }
  std::vector<char*> envp;
  for (auto& e : env_strings) envp.push_back(e.data());
  envp.push_back(nullptr);
  pid_t pid = 0;
  const int rc = ::posix_spawn(&pid, exe.c_str(), &actions, &attr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attr);
  ::close(pipe_fds[1]);
  if (rc != 0) {
    ::close(pipe_fds[0]);
    throw ExternalProgramError("cannot start '" + Quote(options.argv) + "': " + std::strerror(rc));
  }

  ProcessResult result;
  const auto start = std::chrono::steady_clock::now();
  auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  std::string pending;
  auto emit_lines = [&](bool flush) {
    std::size_t pos;
    while ((pos = pending.find_first_of("\n\r")) != std::string::npos) {
      std::string line = pending.substr(0, pos);
      pending.erase(0, pos + 1);
      if (!line.empty() && options.on_line) options.on_line(line);
    }
    if (flush && !pending.empty()) {
      if (options.on_line) options.on_line(pending);
      pending.clear();
    }
  };
  bool killed = false;
  char buffer[65536];
  for (;;) {
    pollfd pfd{pipe_fds[0], POLLIN, 0};
    const int ready = ::poll(&pfd, 1, 100);
    if (ready > 0) {
      const ssize_t n = ::read(pipe_fds[0], buffer, sizeof(buffer));
      if (n > 0) {
        result.output.append(buffer, static_cast<std::size_t>(n));
        if (result.output.size() > kMaxCapturedBytes) {
          result.output.erase(0, result.output.size() - kMaxCapturedBytes);
        }
        pending.append(buffer, static_cast<std::size_t>(n));
        emit_lines(false);
      } else if (n == 0 || (errno != EINTR && errno != EAGAIN)) {
        break;  // EOF: the program (and its children) closed the pipe
      }
    } else if (ready < 0 && errno != EINTR) {
      break;
    }
    if (!killed) {
      if (options.timeout_s > 0 && elapsed() > options.timeout_s) {
        result.timed_out = killed = true;
      } else if (options.cancel.IsCancelled()) {
        result.cancelled = killed = true;
      }
      if (killed) ::kill(-pid, SIGKILL);
    }
  }
  emit_lines(true);
  ::close(pipe_fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (WIFEXITED(status)) {
    result.exit_code = WEXITSTATUS(status);
  } else if (WIFSIGNALED(status)) {
    result.signal = WTERMSIG(status);
  }
  result.elapsed_s = elapsed();
  return result;
}

}  // namespace resectar::base
