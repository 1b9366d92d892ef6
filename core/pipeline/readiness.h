// What each stage needs from a case before it can run, said as a person reads it: the GUI's step
// bar enables a step once this is empty and shows it otherwise; `demo` skips a stage with it.
#pragma once

#include <filesystem>
#include <string>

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

}  // namespace resectar::pipeline
