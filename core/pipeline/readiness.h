// What each stage needs from a case before it can run, said as a person reads it: the GUI's step
// bar enables a step once this is empty and shows it otherwise; `demo` skips a stage with it.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace resectar::pipeline {

// "" when `stage` ("prepare", "reconstruct", "annotate", "register", "track", "overlay",
// "evaluate", "live") can run on the case, else what is missing and which command makes it
// ("no model: run Prepare"). Reads only file existence and case.json; never throws for a case
// it cannot read (it says so).
// "live" (the GUI's Live AR step) also needs the registration accepted.
std::string MissingInputs(const std::string& stage, const std::filesystem::path& case_dir);

// The operator's acceptance of a registration (the GUI's Register step, issue 9): Live AR uses
// an accepted registration only. registration/accepted.json holds result.json's SHA-256, so a
// new registration (Redo), which replaces the folder, is not accepted until accepted again.
// AcceptRegistration throws base::InputError when the case has no registration.
void AcceptRegistration(const std::filesystem::path& case_dir);
bool RegistrationAccepted(const std::filesystem::path& case_dir);

// A stage's last result as its report tells it, and whether it is stale: the GUI's Case step.
struct StageState {
  std::string stage;                       // "prepare", ...
  bool has_report = false;
  std::string status;                      // the report's: ok, warning, failed
  std::string message;
  std::vector<std::string> warnings;
  double elapsed_s = 0.0;
  std::vector<std::string> changed_inputs;  // case-relative inputs changed or gone since it ran
  std::string error;                        // an unreadable report, said
};
// Every stage that writes a report into a case (prepare, reconstruct, annotate, register, track,
// overlay, evaluate), in that order. Hashes the recorded inputs (the videos too: seconds for
// large ones — call it off the GUI thread). Never throws.
std::vector<StageState> StageStates(const std::filesystem::path& case_dir);

}  // namespace resectar::pipeline
