// `resectar evaluate --case DIR`: compares the case's results with its ground truth and writes
// reports/evaluate.json.
#include <iostream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/eval/evaluate.h"
#include "core/io/case_manifest.h"

namespace resectar::app {

namespace {
struct EvaluateCli {
  std::string case_dir;
  eval::EvaluateOptions options;
};

}  // namespace

eval::EvaluateResult RunEvaluateStage(const fs::path& case_dir, const eval::EvaluateOptions& options,
                                      const nlohmann::json& effective_options, CommandContext& context) {
  const eval::EvaluateResult r = eval::RunEvaluate(case_dir, options, context.progress());
  context.console().Finish();
  base::Report report;
  report.command = "evaluate";
  report.options = effective_options;
  for (const auto& in : r.inputs) report.inputs.push_back(base::RecordFile(case_dir, in));
  report.metrics = r.metrics;
  report.status = r.ok ? "ok" : "failed";
  report.message = r.message;
  context.WriteReport(case_dir, report);
  for (const auto& p : r.problems) base::LogError() << p;
  return r;
}

namespace {
int RunEvaluateCommand(EvaluateCli& cli, const CLI::App& sub, CommandContext& context) {
  const fs::path case_dir = cli.case_dir;
  io::LoadCase(case_dir);
  context.AttachCaseLog(case_dir);
  const eval::EvaluateResult r = RunEvaluateStage(case_dir, cli.options, EffectiveOptions(sub), context);
  std::cout << "evaluate: " << r.message << "\n" << r.metrics.dump(2) << "\nreport "
            << (case_dir / "reports" / "evaluate.json").string() << std::endl;
  if (!r.ok) {
    std::cerr << "resectar evaluate: " << r.message << std::endl;
    return kExitFailed;
  }
  return kExitOk;
}
}  // namespace

Command EvaluateCommand() {
  Command c;
  c.name = "evaluate";
  c.summary = "compare a case's results with its ground truth (phantoms)";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<EvaluateCli>();
    sub->add_option("--case", cli->case_dir, "case folder with ground_truth/")->required();
    sub->add_option("--frames", cli->options.frames_per_video, "frames checked against the truth poses per video")
        ->capture_default_str();
    return [cli, sub](CommandContext& context) { return RunEvaluateCommand(*cli, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
