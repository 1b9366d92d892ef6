// `simulate-study`: the ex-vivo experiment of core paper §3 run on phantoms end to end (issue 10).
// Each simulated kidney is generated (`phantom`), prepared, reconstructed, annotated from its
// truth, registered and tracked on its live video with the real pipeline and default options;
// then simulated surgeons (eval/surgeon.h) resect each tumour in each condition at the live
// frame tracked with the most organ inliers:
//   tav, tb, none           — with the case's registration and tracking;
//   tav_true, tb_true       — with the true registration and pose (what the guidance alone
//                             gives, hand jitter included): the difference is the registration's.
// Writes into --out: kidneyNN/ (the cases; videos and clouds deleted unless --keep-videos),
// study.json ("design": "paired"), resections.csv (every resection's figures) and the study's
// report (reports/study.json, study_table.csv, study_chart.png, as `study` writes them), plus
// reports/simulate-study.json with the cases' registration errors and the models' parameters.
// A case whose pipeline fails has its tumours excluded with the stage's message as the reason.
#pragma once

#include <cstdint>
#include <string>

#include "core/base/option_set.h"
#include "core/eval/surgeon.h"
#include "core/phantom/phantom.h"
#include "core/pipeline/stage.h"

namespace resectar::pipeline {

struct SimulateStudyOptions {
  std::string out;
  int cases = 20;
  std::uint32_t seed = 1;
  int participants = 1;
  eval::SurgeonModel surgeon;
  // The phantoms: the default kidney with two tumours; analytic deformation by default (a
  // CalculiX solve per kidney adds ~3.5 min), live videos shortened to what the surgeon needs.
  phantom::PhantomOptions::DeformationModel deformation_model = phantom::PhantomOptions::DeformationModel::kAnalytic;
  double live_s = 6.0;
  bool keep_videos = false;
  void Declare(base::OptionSet& set);
  bool Check() const;
};

StageResult RunSimulateStudy(const SimulateStudyOptions& options, const base::ProgressCallback& progress = {},
                             const base::CancellationToken& cancel = {});

}  // namespace resectar::pipeline
