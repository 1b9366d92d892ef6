#include "core/pipeline/study_stage.h"

#include <cstdio>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/options.h"
#include "core/eval/study.h"
#include "core/pipeline/stages.h"

namespace resectar::pipeline {

void StudyOptions::Declare(base::OptionSet& set) {
  set.Path("study", study, "the study file (JSON: one entry per tumour with its case, group and outcome)", true);
  set.Path("out", out, "folder of reports/study.json, study_table.csv and study_chart.png (default: the study file's)");
  set.NoFlag("case-check", check_cases, "open each case to check that its tumour exists (--no-case-check: do not)");
}

bool StudyOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!study.empty(), "--study: give the study file");
  return true;
}

StageResult RunStudy(const StudyOptions& options, const base::ProgressCallback& progress, const base::CancellationToken& cancel) {
  StageSpec spec{"study", {}, {}};
  spec.needs_case = false;
  const fs::path out_dir = !options.out.empty() ? fs::path(options.out)
                           : options.study.empty() ? fs::current_path()
                                                   : fs::absolute(options.study).parent_path();
  return RunDeclaredStage(spec, options, out_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    p.Report(0.0, "reading " + options.study);
    const eval::Study study = eval::ReadStudy(options.study, options.check_cases);
    const eval::StudyStatistics stats = eval::ComputeStatistics(study);
    StageOutcome out;
    out.metrics = eval::StatisticsJson(stats);
    out.metrics["study_file"] = study.file.string();
    fs::create_directories(c.dir);
    base::WriteFileAtomic(c.dir / "study_table.csv", eval::StatisticsCsv(stats));
    eval::WriteStudyChart(c.dir / "study_chart.png", stats);
    out.inputs.push_back(study.file.string());
    out.outputs = {"study_table.csv", "study_chart.png"};
    char line[256];
    for (const auto& [name, g] : stats.groups) {
      const eval::Interval ci = eval::WilsonInterval(g.negative, g.analysed());
      std::snprintf(line, sizeof line,
                    "%s: %d analysed (%d excluded): %d negative, %d contact, %d miss — negative margins %.1f %% (95 %% CI %.1f–%.1f %%)",
                    name.c_str(), g.analysed(), g.excluded, g.negative, g.contact, g.miss, 100.0 * g.negative_rate(), 100.0 * ci.lo,
                    100.0 * ci.hi);
      out.summary.push_back(line);
      if (g.analysed() == 0) out.warnings.push_back("group \"" + name + "\" has no analysed tumour (all excluded)");
    }
    for (const auto& cmp : stats.comparisons) {
      std::snprintf(line, sizeof line, "%s vs %s: two-tailed Fisher's exact p = %.4f", cmp.a.c_str(), cmp.b.c_str(), cmp.fisher_p);
      out.summary.push_back(line);
    }
    for (const eval::StudyEntry* e : stats.excluded) {
      out.summary.push_back("excluded: " + e->case_dir + " " + e->tumour + " (" + e->group + "): " + e->exclusion_reason);
    }
    if (stats.groups.size() < 2) out.warnings.push_back("only one group: no comparison");
    out.message = std::to_string(study.entries.size()) + " tumours in " + std::to_string(stats.groups.size()) + " group(s)";
    return out;
  });
}

}  // namespace resectar::pipeline
