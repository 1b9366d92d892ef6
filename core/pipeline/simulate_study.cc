#include "core/pipeline/simulate_study.h"

#include <algorithm>
#include <cstdio>
#include <map>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/eval/study.h"
#include "core/io/case_manifest.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/io/ports.h"
#include "core/pipeline/stages.h"
#include "core/pipeline/study_stage.h"
#include "core/track/live.h"

namespace resectar::pipeline {

using nlohmann::json;

void SimulateStudyOptions::Declare(base::OptionSet& set) {
  set.Path("out", out, "new or empty folder for the simulated kidneys, the study file and its report", true);
  set.Int("cases", cases, "", "simulated kidneys (two tumours each)", {1, 500});
  set.Seed("seed", seed, "random seed of the kidneys and the surgeons (same seed, same study)");
  set.Int("participants", participants, "", "simulated surgeons, each resecting every tumour in every condition", {1, 20});
  set.Int("dots", surgeon.dots, "", "TAV: dots marked along the drawn ring", {3, 100});
  set.Double("hand-sigma", surgeon.hand_sigma_mm, "mm", "TAV: each dot's placement error (per axis, perpendicular to the line of sight)",
             {0, 20});
  set.Double("memory-sigma", surgeon.memory_sigma_mm, "mm", "none: the remembered tumour position's error (per axis)", {0, 50});
  set.Enum("deformation-model", deformation_model,
           {{phantom::PhantomOptions::DeformationModel::kAnalytic, "analytic"}, {phantom::PhantomOptions::DeformationModel::kFem, "fem"}},
           "the kidneys' intra-operative state (fem: a CalculiX solve per kidney, ~3.5 min each)");
  set.Double("live-s", live_s, "s", "live video length of each kidney", {2, 120});
  set.Flag("keep-videos", keep_videos, "keep each kidney's videos, clouds and keyframe images (deleted by default: ~60 MB each)");
}

bool SimulateStudyOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!out.empty(), "--out: give a folder");
  RESECTAR_CHECK_OPTION(cases >= 1 && participants >= 1);
  return true;
}

namespace {

double MeanRadius(const geometry::TriMesh& m) {
  if (m.V.rows() == 0) return 0.0;
  const Eigen::RowVector3d c = m.V.colwise().mean();
  return (m.V.rowwise() - c).rowwise().norm().mean();
}

// The direction of the mean pixel of a mesh seen from a camera: where its blended image appears.
Eigen::Vector3d ApparentCentre(const geometry::TriMesh& m, const Eigen::Isometry3d& camera_from_mesh) {
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  int n = 0;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::Vector3d x = camera_from_mesh * Eigen::Vector3d(m.V.row(i).transpose());
    if (x.z() <= 1e-6) continue;
    sum += Eigen::Vector2d(x.x() / x.z(), x.y() / x.z());
    ++n;
  }
  if (n == 0) return Eigen::Vector3d::Zero();
  return Eigen::Vector3d(sum.x() / n, sum.y() / n, 1.0);
}

const guide::RingLoop* LargestLoop(const std::vector<guide::OverlayRing>& rings, int tumour, const std::string& port) {
  for (const auto& r : rings) {
    if (r.tumour == tumour && r.port == port && r.ring.status == guide::RingStatus::kOk && !r.ring.loops.empty()) {
      return &r.ring.loops.front();
    }
  }
  return nullptr;
}

struct Resection {
  std::string kidney, tumour, group, participant, port, reason;
  int frame = -1;
  eval::Outcome outcome = eval::Outcome::kExcluded;
  eval::ResectionOutcome judged;
  int dots = 0;
};

// Every resection of one registered, tracked kidney.
std::vector<Resection> Resect(const fs::path& c, const std::string& kidney, const SimulateStudyOptions& o, std::uint32_t seed,
                              json* case_metrics) {
  const io::CaseManifest m = io::LoadCase(c);
  const fs::path gt = c / "ground_truth";
  const json truth = json::parse(base::ReadFileBytes(gt / "truth.json"));
  const Eigen::Isometry3d scene_from_preop =
      io::TransformFromJson(truth.at("scene_from_preop_without_deformation"), (gt / "truth.json").string(), "scene_from_preop_without_deformation");
  const geometry::TriMesh organ = io::ReadMesh(gt / "organ.vtp").mesh;
  std::vector<std::string> names;
  for (std::size_t i = 0; i < m.tumours.size(); ++i) names.push_back(m.tumours[i].name.empty() ? "T" + std::to_string(i + 1) : m.tumours[i].name);
  const std::vector<guide::OverlayRing> true_rings =
      guide::RingsFromJson(json::parse(base::ReadFileBytes(gt / "rings.json")), names, (gt / "rings.json").string());
  // The ports in the scene: ports.json is in the laparoscope frame at an exploration frame.
  const io::PortsFile ports = io::ReadPorts(c / m.ports);
  const std::vector<io::PoseRow> exploration = io::ReadPoseCsv(gt / "exploration_camera_from_scene.csv");
  const auto at_frame = [](const std::vector<io::PoseRow>& rows, int frame) -> const io::PoseRow* {
    for (const auto& r : rows)
      if (r.frame == frame) return &r;
    return nullptr;
  };
  const io::PoseRow* port_frame = at_frame(exploration, ports.frame);
  if (!port_frame) throw base::InputError(kidney + ": no true pose for the ports' frame " + std::to_string(ports.frame));
  std::map<std::string, Eigen::Vector3d> port_scene;
  for (const auto& p : ports.ports) port_scene[p.name] = port_frame->camera_from_scene.inverse() * p.position;
  // The frame the surgeon marks on: the confident one with the most organ inliers.
  const std::vector<track::TrackedFrame> tracked = track::ReadTrackedPoses(c / "tracking" / "poses.csv");
  const std::vector<io::PoseRow> live_truth = io::ReadPoseCsv(gt / "live_camera_from_scene.csv");
  const track::TrackedFrame* best = nullptr;
  for (const auto& t : tracked) {
    if (t.status == track::TrackStatus::kTracking && (!best || t.organ_inliers > best->organ_inliers)) best = &t;
  }
  const int frame = best ? best->frame : static_cast<int>(live_truth.size() / 2);
  const io::PoseRow* true_pose = at_frame(live_truth, frame);
  if (!true_pose) throw base::InputError(kidney + ": no true live pose at frame " + std::to_string(frame));
  const Eigen::Isometry3d camera_from_scene = true_pose->camera_from_scene, scene_from_camera = camera_from_scene.inverse();
  const track::LiveCase live = track::LoadLiveCase(c);
  std::vector<Resection> out;
  std::vector<double> registration_error;
  for (std::size_t i = 0; i < names.size(); ++i) {
    const geometry::TriMesh true_tumour = io::ReadMesh(gt / io::StructureFileName("tumour", i)).mesh;
    const Eigen::Vector3d true_centroid = true_tumour.V.colwise().mean().transpose();
    const geometry::TriMesh& reg_tumour = live.scene.tumours.at(i).tumour;
    const double margin = m.tumours[i].margin_mm;
    if (best) {
      const Eigen::Vector3d reg_centroid = reg_tumour.V.colwise().mean().transpose();
      registration_error.push_back((best->camera_from_reference * reg_centroid - camera_from_scene * true_centroid).norm());
    }
    // The port: the first whose registered ring exists (else the first).
    std::string port = ports.ports.front().name;
    for (const auto& p : ports.ports) {
      if (LargestLoop(live.scene.rings, static_cast<int>(i), p.name)) {
        port = p.name;
        break;
      }
    }
    const Eigen::Vector3d apex = port_scene.at(port);
    const Eigen::Vector3d c_preop(truth["tumours"][i]["centroid_preop_mm"][0].get<double>(), truth["tumours"][i]["centroid_preop_mm"][1].get<double>(),
                                  truth["tumours"][i]["centroid_preop_mm"][2].get<double>());
    for (int p = 0; p < o.participants; ++p) {
      std::mt19937 rng(seed ^ (0x9e3779b9u * static_cast<std::uint32_t>(i * 131 + p * 7 + 1)));
      auto add = [&](const std::string& group, const std::optional<eval::CutCone>& cut, const std::string& reason, int dots) {
        Resection r;
        r.kidney = kidney;
        r.tumour = names[i];
        r.group = group;
        r.participant = "S" + std::to_string(p + 1);
        r.port = port;
        r.frame = frame;
        r.dots = dots;
        if (cut) {
          r.judged = eval::JudgeResection(*cut, true_tumour);
          r.outcome = r.judged.outcome;
        } else {
          r.reason = reason;
        }
        out.push_back(r);
      };
      auto tav = [&](const guide::RingLoop* loop, const Eigen::Isometry3d& camera_from_ring, const std::string& group, bool confident) {
        if (!confident) return add(group, std::nullopt, "tracking was never confident in the live video: no overlay to follow", 0);
        if (!loop) return add(group, std::nullopt, "no guidance ring from port " + port + " (blocked or not reachable)", 0);
        std::vector<Eigen::Vector3d> dirs;
        for (const auto& x : eval::EvenlyAlongLoop(*loop, o.surgeon.dots)) dirs.push_back(camera_from_ring * x);
        const auto dots = eval::MarkDots(organ, scene_from_camera, dirs, o.surgeon.hand_sigma_mm, rng);
        if (dots.size() < 3) return add(group, std::nullopt, "fewer than 3 of the ring's dots land on the organ in view", static_cast<int>(dots.size()));
        add(group, eval::LoopCut(apex, dots), "", static_cast<int>(dots.size()));
      };
      auto tb = [&](const geometry::TriMesh& tumour, const Eigen::Isometry3d& camera_from_tumour, double radius, const std::string& group,
                    bool confident) {
        if (!confident) return add(group, std::nullopt, "tracking was never confident in the live video: no overlay to follow", 0);
        const Eigen::Vector3d d = ApparentCentre(tumour, camera_from_tumour);
        const auto s = d.squaredNorm() > 0 ? eval::FirstSurfaceHit(organ, scene_from_camera.translation(), scene_from_camera.linear() * d)
                                           : std::nullopt;
        if (!s) return add(group, std::nullopt, "the blended tumour is not over the organ in view", 0);
        add(group, eval::CircularCut(apex, *s, radius + margin), "", 0);
      };
      const double reg_radius = MeanRadius(reg_tumour);
      tav(LargestLoop(live.scene.rings, static_cast<int>(i), port), best ? best->camera_from_reference : Eigen::Isometry3d::Identity(), "tav",
          best != nullptr);
      tb(reg_tumour, best ? best->camera_from_reference : Eigen::Isometry3d::Identity(), reg_radius, "tb", best != nullptr);
      std::normal_distribution<double> memory(0.0, o.surgeon.memory_sigma_mm);
      const Eigen::Vector3d remembered = scene_from_preop * c_preop + Eigen::Vector3d(memory(rng), memory(rng), memory(rng));
      add("none", eval::CircularCut(apex, remembered, reg_radius + margin), "", 0);
      tav(LargestLoop(true_rings, static_cast<int>(i), port), camera_from_scene, "tav_true", true);
      tb(true_tumour, camera_from_scene, MeanRadius(true_tumour), "tb_true", true);
    }
  }
  (*case_metrics)["frame"] = frame;
  (*case_metrics)["tracked_confidently"] = best != nullptr;
  (*case_metrics)["tumour_error_camera_mm"] = registration_error;
  return out;
}

}  // namespace

StageResult RunSimulateStudy(const SimulateStudyOptions& options, const base::ProgressCallback& progress,
                             const base::CancellationToken& cancel) {
  StageSpec spec{"simulate-study", {}, {}};
  spec.needs_case = false;
  return RunDeclaredStage(spec, options, options.out, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    std::error_code ec;
    if (fs::exists(c.dir, ec) && (!fs::is_directory(c.dir, ec) || !fs::is_empty(c.dir, ec))) {
      throw base::InputError(c.dir.string() + ": exists and is not an empty folder; a simulated study is written only into a new or empty one");
    }
    fs::create_directories(c.dir);
    StageOutcome out;
    std::mt19937 seeds(options.seed);
    std::vector<Resection> all;
    json cases = json::array();
    std::vector<double> errors;
    int failed = 0;
    for (int k = 0; k < options.cases; ++k) {
      char name[32];
      std::snprintf(name, sizeof name, "kidney%02d", k + 1);
      const fs::path dir = c.dir / name;
      const std::uint32_t seed = seeds();
      const double f0 = static_cast<double>(k) / options.cases, df = 1.0 / options.cases;
      auto sub = [&](double a) { return [&, a](double f, const std::string& what) { p.Report(f0 + df * (a + 0.15 * f), std::string(name) + ": " + what); }; };
      json cm = {{"case", name}, {"seed", seed}};
      std::string failure;
      auto run = [&](const char* stage, const StageResult& r) {
        if (!r.ok() && failure.empty()) failure = std::string(stage) + " failed: " + r.message;
        return r.ok();
      };
      phantom::PhantomOptions po;
      po.seed = seed;
      po.deformation_model = options.deformation_model;
      po.live_s = options.live_s;
      p.Report(f0, std::string(name) + ": generating the phantom");
      const bool made = run("phantom", RunPhantom(dir, po, sub(0.0), cancel));
      p.ThrowIfCancelled();
      if (made) {
        AnnotateOptions ao;
        ao.simulate = true;
        track::TrackCaseOptions to;
        to.composite = false;
        run("prepare", RunPrepare(dir, prep::PrepareOptions{}, sub(0.15), cancel)) &&
            run("reconstruct", RunReconstruct(dir, recon::ReconstructOptions{}, sub(0.3), cancel)) &&
            run("annotate", RunAnnotate(dir, ao, sub(0.45), cancel)) &&
            run("register", RunRegister(dir, reg::CaseRegisterOptions{}, sub(0.6), cancel)) &&
            run("track", RunTrack(dir, to, sub(0.75), cancel));
        p.ThrowIfCancelled();
      }
      if (!made) {
        // No case folder to name in the study: the kidney is reported, not listed.
        out.warnings.push_back(std::string(name) + ": " + failure + " (not in the study)");
        cm["failure"] = failure;
        ++failed;
      } else if (!failure.empty()) {
        const io::CaseManifest m = io::LoadCase(dir);
        for (std::size_t i = 0; i < m.tumours.size(); ++i) {
          for (const char* group : {"tav", "tb", "none", "tav_true", "tb_true"}) {
            for (int q = 0; q < options.participants; ++q) {
              Resection r;
              r.kidney = name;
              r.tumour = m.tumours[i].name.empty() ? "T" + std::to_string(i + 1) : m.tumours[i].name;
              r.group = group;
              r.participant = "S" + std::to_string(q + 1);
              r.reason = "the pipeline did not complete: " + failure;
              all.push_back(r);
            }
          }
        }
        out.warnings.push_back(std::string(name) + ": " + failure + " (its tumours excluded)");
        cm["failure"] = failure;
        ++failed;
      } else {
        try {
          for (auto& r : Resect(dir, name, options, seed, &cm)) all.push_back(r);
          for (const auto& e : cm["tumour_error_camera_mm"]) errors.push_back(e.get<double>());
        } catch (const base::Error& e) {
          out.warnings.push_back(std::string(name) + ": the resections could not be simulated: " + e.what());
          cm["failure"] = e.what();
          ++failed;
        }
      }
      if (!options.keep_videos && fs::exists(dir)) {
        for (const char* bulky : {"video", "cloud", "keyframes", "sfm", "overlay"}) fs::remove_all(dir / bulky, ec);
      }
      cases.push_back(cm);
      base::LogInfo() << "simulate-study: " << name << (cm.contains("failure") ? " — " + cm["failure"].get<std::string>() : std::string(" done"));
    }
    // The study file and the resections' table.
    eval::Study study;
    study.design = "paired";
    std::ostringstream csv;
    csv << "case,tumour,group,participant,outcome,port,frame,dots,inside_fraction,clearance_mm,axis_miss_mm,exclusion_reason\n";
    for (const Resection& r : all) {
      eval::StudyEntry e;
      e.case_dir = r.kidney;
      e.tumour = r.tumour;
      e.group = r.group;
      e.participant = r.participant;
      e.outcome = r.reason.empty() ? r.outcome : eval::Outcome::kExcluded;
      e.exclusion_reason = r.reason;
      if (r.reason.empty()) {
        char notes[160];
        std::snprintf(notes, sizeof notes, "port %s, frame %d, clearance %.2f mm, axis %.2f mm from the centroid", r.port.c_str(), r.frame,
                      r.judged.clearance_mm, r.judged.axis_miss_mm);
        e.notes = notes;
      }
      study.entries.push_back(e);
      char row[320];
      std::snprintf(row, sizeof row, "%s,%s,%s,%s,%s,%s,%d,%d,%.4f,%.3f,%.3f,\"%s\"\n", r.kidney.c_str(), r.tumour.c_str(), r.group.c_str(),
                    r.participant.c_str(), eval::ToString(e.outcome), r.port.c_str(), r.frame, r.dots, r.judged.inside_fraction,
                    r.reason.empty() ? r.judged.clearance_mm : 0.0, r.reason.empty() ? r.judged.axis_miss_mm : 0.0, r.reason.c_str());
      csv << row;
    }
    if (study.entries.empty()) throw base::InputError("no simulated kidney completed: nothing to study (see the warnings)");
    base::WriteFileAtomic(c.dir / "resections.csv", csv.str());
    WriteStudy(c.dir / "study.json", study);
    StudyOptions so;
    so.study = (c.dir / "study.json").string();
    const StageResult sr = RunStudy(so, {}, cancel);
    if (!sr.ok()) throw base::InputError("the simulated study's statistics failed: " + sr.message);
    out.metrics = sr.metrics;
    out.metrics.erase("participants");
    out.metrics["cases"] = cases;
    out.metrics["cases_failed"] = failed;
    out.metrics["registration_tumour_error_camera_mm"] = base::Distribution(errors);
    out.metrics["surgeon_model"] = {{"dots", options.surgeon.dots}, {"hand_sigma_mm", options.surgeon.hand_sigma_mm},
                                    {"memory_sigma_mm", options.surgeon.memory_sigma_mm}};
    out.outputs = {"study.json", "resections.csv", "reports/study.json", "study_table.csv", "study_chart.png"};
    out.summary = sr.summary;
    out.summary.push_back("study " + (c.dir / "study.json").string());
    out.message = std::to_string(options.cases - failed) + " of " + std::to_string(options.cases) + " kidneys resected in 5 conditions";
    return out;
  });
}

}  // namespace resectar::pipeline
