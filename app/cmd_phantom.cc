// `resectar phantom --out DIR [--seed N] [--organ kidney|uterus|FILE] [options]`: a synthetic
// case with ground truth (videos, deformation, ports), for tests, benchmarks and rehearsals.
#include <iostream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/phantom/phantom.h"

namespace resectar::app {

namespace {
struct PhantomCli {
  std::string out;
  phantom::PhantomOptions options;
};

int RunPhantom(PhantomCli& cli, const CLI::App& sub, CommandContext& context) {
  const fs::path out = cli.out;
  const phantom::PhantomResult r = phantom::GeneratePhantom(out, cli.options, context.progress());
  context.console().Finish();
  context.AttachCaseLog(out);
  base::Report report;
  report.options = EffectiveOptions(sub);
  report.metrics = r.metrics;
  for (const auto& f : r.outputs) report.outputs.push_back(base::RecordFile(out, f));
  report.message = "phantom case with " + std::to_string(r.metrics["tumours"].get<int>()) + " tumour(s)";
  const fs::path path = context.WriteReport(out, report);
  std::cout << "phantom: " << out.string() << " ("
            << (cli.options.preop_only ? std::string("pre-operative files only, ")
                                       : r.metrics["exploration_frames"].dump() + " exploration and " +
                                             r.metrics["live_frames"].dump() + " live frames" +
                                             (cli.options.stereo ? " per eye, " : ", "))
            << r.metrics["tumours"] << " tumours, max strain "
            << r.metrics["max_edge_strain"] << "); report " << path.string() << std::endl;
  return kExitOk;
}
}  // namespace

Command PhantomCommand() {
  Command c;
  c.name = "phantom";
  c.summary = "generate a synthetic case with ground truth (organ, tumours, videos, ports)";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<PhantomCli>();
    auto& o = cli->options;
    sub->add_option("--out", cli->out, "new or empty folder for the case")->required();
    sub->add_option("--seed", o.seed, "random seed (same seed and options, same bytes)")->capture_default_str();
    sub->add_option("--organ", o.organ, "kidney, uterus, or a closed surface file [mm]")->capture_default_str();
    sub->add_option("--tumours", o.num_tumours, "number of tumours (1-4)")->capture_default_str();
    sub->add_flag("--lobulated", o.lobulated, "bumpy tumours");
    sub->add_option("--deformation", o.deformation, "intra-operative deformation magnitude (0 = rigid, 1 = default, 1.25 = strongest)")
        ->capture_default_str();
    sub->add_option("--exploration-s", o.exploration_s, "exploration video length [s]")->capture_default_str();
    sub->add_option("--live-s", o.live_s, "live video length [s]")->capture_default_str();
    sub->add_option("--fps", o.fps, "frame rate")->capture_default_str();
    sub->add_option("--width", o.width, "image width [px]")->capture_default_str();
    sub->add_option("--height", o.height, "image height [px]")->capture_default_str();
    sub->add_option("--noise", o.noise_sigma, "sensor noise [grey levels]")->capture_default_str();
    sub->add_option("--occlusion", o.occlusion, "tool occlusion amount in the live video (0-1)")->capture_default_str();
    sub->add_flag("--label-volume", o.label_volume, "also write preop/labels.nii.gz");
    sub->add_flag("--stereo", o.stereo, "add a right camera and right-eye videos");
    sub->add_option("--baseline", o.stereo_baseline_mm, "stereo baseline [mm]")->capture_default_str();
    sub->add_option("--background-detail", o.background_detail,
                    "texture contrast of the surroundings (0 = featureless, 1 = full): the share of "
                    "reconstructed points off the organ")->capture_default_str();
    sub->add_flag("--preop-only", o.preop_only,
                  "write only case.json, preop/, calibration/, ports.json and phantom.json (no videos or "
                  "ground truth), as the bundled sample case is committed");
    return [cli, sub](CommandContext& context) { return RunPhantom(*cli, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
