// `study`: the ex-vivo study's statistics from a study file (issue 10; eval/study.h, core paper
// §3). Writes into --out (default: the study file's folder) reports/study.json (per group the
// outcome counts, the negative-margin rate with its 95 % Wilson interval; per pair of groups the
// two-tailed Fisher's exact p; per participant the same; the excluded tumours with reasons; the
// flat metrics negative_margin_rate_<group> and fisher_p_<a>_vs_<b>), study_table.csv and
// study_chart.png. Nothing is written when the study file does not read.
#pragma once

#include <string>

#include "core/base/option_set.h"
#include "core/pipeline/stage.h"

namespace resectar::pipeline {

struct StudyOptions {
  std::string study;  // the study file
  std::string out;    // "" = the study file's folder
  bool check_cases = true;
  void Declare(base::OptionSet& set);
  bool Check() const;
};

StageResult RunStudy(const StudyOptions& options, const base::ProgressCallback& progress = {},
                     const base::CancellationToken& cancel = {});

}  // namespace resectar::pipeline
