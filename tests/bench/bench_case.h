// The default phantom as a benchmark case, made once per run (not timed): phantom → prepare →
// reconstruct → simulated annotations, and → register when asked; or a copy of the case that
// the environment variable `env_var` names (to skip the minutes of making one).
#pragma once

#include <cstdlib>
#include <filesystem>
#include <string>

#include <unistd.h>

#include "core/io/annotations.h"
#include "core/phantom/annotate_sim.h"
#include "core/phantom/phantom.h"
#include "core/prep/prepare.h"
#include "core/recon/reconstruct.h"
#include "core/reg/register_case.h"

namespace resectar::bench {

struct BenchCase {
  std::filesystem::path dir;
  bool ok = false;  // the case was made (or copied)

  BenchCase(const std::string& name, const char* env_var, bool registered)
      : dir(std::filesystem::temp_directory_path() / ("resectar-bench-" + name + "-" + std::to_string(::getpid()))) {
    namespace fs = std::filesystem;
    fs::remove_all(dir);
    if (const char* given = std::getenv(env_var)) {
      fs::copy(given, dir, fs::copy_options::recursive);
      ok = true;
      return;
    }
    phantom::GeneratePhantom(dir, {});
    prep::RunPrepare(dir, {});
    if (!recon::RunReconstruct(dir, {}).ok) return;
    const phantom::SimulatedAnnotations a = phantom::SimulateAnnotations(dir, {});
    io::WriteAnnotation(dir / "annotations" / "contours.json", io::ToJson(a.contours));
    io::WriteAnnotation(dir / "annotations" / "init.json", io::ToJson(a.init));
    io::WriteAnnotation(dir / "annotations" / "crop.json", io::ToJson(a.crop));
    ok = !registered || reg::RunRegister(dir, {}).ok;
  }
  ~BenchCase() {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  BenchCase(const BenchCase&) = delete;
  BenchCase& operator=(const BenchCase&) = delete;
};

}  // namespace resectar::bench
