// `resectar <command> [options]` — one executable, a command table (app/commands.h).
// Exit codes: 0 ok, 1 failed (one-line reason on stderr), 2 bad usage.
#include <cstring>
#include <iostream>
#include <memory>

#include "app/cli.h"
#include "app/commands.h"
#include "app/option_cli.h"
#include "core/base/file_util.h"
#include "core/base/error.h"
#include "core/base/report.h"

namespace {

using resectar::app::kExitFailed;
using resectar::app::kExitOk;
using resectar::app::kExitUsage;

void PrintCommands(const std::vector<resectar::app::Command>& table) {
  std::cout << "ResectAR " << resectar::base::Version()
            << " — augmented-reality guided laparoscopic tumour resection\n\n"
               "usage: resectar <command> [options]\n\ncommands:\n";
  for (const auto& c : table) {
    std::cout << "  " << c.name << std::string(12 - std::min<std::size_t>(11, c.name.size()), ' ')
              << c.summary << "\n";
  }
  std::cout << "  help        list the commands\n\n"
               "`resectar <command> --help` shows a command's options; any command's options can "
               "also\ncome from `--options FILE.json` (a JSON object of option names and values).\n";
}

}  // namespace

int main(int argc, char** argv) {
  const auto table = resectar::app::CommandTable();
  std::vector<std::string> args(argv + 1, argv + argc);
  if (!args.empty() && args[0] == "--version") {
    std::cout << "resectar " << resectar::base::Version() << std::endl;
    return kExitOk;
  }
  if (args.empty() || args[0] == "help" || args[0] == "-h" || args[0] == "--help") {
    PrintCommands(table);
    return args.empty() ? kExitUsage : kExitOk;
  }

  CLI::App app{"ResectAR", "resectar"};
  bool verbose = false, quiet = false;
  app.add_flag("-v,--verbose", verbose, "print debug messages");
  app.add_flag("-q,--quiet", quiet, "print warnings and errors only");
  app.require_subcommand(1, 1);
  // The command line overrides values from --options: the last value given wins.
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  std::vector<std::function<int(resectar::app::CommandContext&)>> runners;
  std::vector<CLI::App*> subs;
  std::vector<std::unique_ptr<resectar::base::OptionSet>> sets;
  std::string options_file;
  for (const auto& c : table) {
    CLI::App* sub = app.add_subcommand(c.name, c.summary);
    sub->add_option("--options", options_file, "read option values from a JSON file {\"name\": value}");
    subs.push_back(sub);
    sets.push_back(std::make_unique<resectar::base::OptionSet>(c.name));
    runners.push_back(c.setup(*sets.back()));
    resectar::app::BindOptions(sub, *sets.back());
  }

  // Options from a file are applied before the command line is parsed, so the command line wins.
  for (std::size_t i = 0; i < args.size(); ++i) {
    std::string file;
    if (args[i] == "--options" && i + 1 < args.size()) {
      file = args[i + 1];
    } else if (args[i].rfind("--options=", 0) == 0) {
      file = args[i].substr(10);
    } else {
      continue;
    }
    std::size_t cmd = 0;
    while (cmd < args.size() && args[cmd].rfind("-", 0) == 0) ++cmd;
    std::size_t which = subs.size();
    for (std::size_t k = 0; k < subs.size(); ++k) {
      if (cmd < args.size() && subs[k]->get_name() == args[cmd]) which = k;
    }
    if (which == subs.size()) break;  // CLI11 reports the missing or unknown command
    try {
      const std::string text = resectar::base::ReadFileBytes(file, 16u << 20);
      const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
      if (j.is_discarded()) throw resectar::base::FormatError(file, "not valid JSON");
      sets[which]->ApplyJson(j, file);
    } catch (const resectar::base::Error& e) {
      std::cerr << "resectar: error: " << e.what() << std::endl;
      return kExitUsage;
    }
    break;
  }

  try {
    std::vector<std::string> reversed(args.rbegin(), args.rend());
    app.parse(reversed);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? kExitOk : kExitUsage;
  }

  std::size_t index = 0;
  while (index < subs.size() && !subs[index]->parsed()) ++index;
  if (index == subs.size()) return kExitUsage;
  const std::string name = subs[index]->get_name();
  const auto level = quiet     ? resectar::base::LogLevel::kWarning
                     : verbose ? resectar::base::LogLevel::kDebug
                               : resectar::base::LogLevel::kInfo;
  // Required options may come from --options FILE, so they are checked here, not by CLI11.
  for (const auto& f : sets[index]->fields()) {
    const nlohmann::json v = f.get();
    if (f.info.required && (v.is_null() || (v.is_string() && v.get<std::string>().empty()))) {
      std::cerr << "resectar " << name << ": " << f.info.Flag() << " is required (see resectar " << name
                << " --help)" << std::endl;
      return kExitUsage;
    }
  }
  resectar::app::CommandContext context(name, level);
  try {
    return runners[index](context);
  } catch (const resectar::base::CancelledError&) {
    context.console().Finish();
    std::cerr << "resectar " << name << ": cancelled" << std::endl;
    return kExitFailed;
  } catch (const resectar::base::Error& e) {
    context.console().Finish();
    std::cerr << "resectar " << name << ": error: " << e.what() << std::endl;
    return kExitFailed;
  } catch (const std::bad_alloc&) {
    context.console().Finish();
    std::cerr << "resectar " << name << ": error: out of memory" << std::endl;
    return kExitFailed;
  } catch (const std::exception& e) {
    context.console().Finish();
    std::cerr << "resectar " << name << ": internal error: " << e.what() << std::endl;
    return kExitFailed;
  }
}
