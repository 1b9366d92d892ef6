#include "core/pipeline/ports_stage.h"

#include <cmath>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/options.h"
#include "core/io/case_manifest.h"
#include "core/io/calibration.h"
#include "core/io/ports.h"
#include "core/io/video.h"
#include "core/recon/port_estimate.h"
#include "core/recon/reconstruct.h"
#include "core/reg/register_case.h"
#include "core/pipeline/stages.h"

namespace resectar::pipeline {

using nlohmann::json;

void PortsOptions::Declare(base::OptionSet& set) {
  set.String("measured", measured, "measured ports: NAME=X,Y,Z[;NAME=X,Y,Z...] in mm, laparoscope frame at --frame");
  set.Path("shafts", shafts, "shafts.json: tool shafts marked in keyframes, to estimate the ports from");
  set.Int("frame", frame, "", "exploration frame whose laparoscope frame the ports are in (-1: 0, or for --shafts "
                               "the first posed keyframe)", {-1, 1e9});
  set.Double("click-sigma", click_sigma_px, "px", "marking error assumed for the estimate's uncertainty", {0.1, 20});
  set.Flag("force", force, "replace an existing ports.json (kept as ports.previous.json)");
}

bool PortsOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(measured.empty() != shafts.empty(), "give the ports as --measured or --shafts (one of them)");
  RESECTAR_CHECK_OPTION(click_sigma_px > 0);
  return true;
}

namespace {

std::vector<io::Port> ParseMeasured(const std::string& text) {
  std::vector<io::Port> out;
  std::stringstream ss(text);
  for (std::string entry; std::getline(ss, entry, ';');) {
    if (entry.empty()) continue;
    const auto eq = entry.find('=');
    io::Port p;
    p.name = entry.substr(0, eq);
    std::vector<double> xyz;
    if (eq != std::string::npos) {
      std::stringstream vs(entry.substr(eq + 1));
      for (std::string t; std::getline(vs, t, ',');) {
        try {
          std::size_t used = 0;
          xyz.push_back(std::stod(t, &used));
          if (used != t.size()) xyz.clear();
        } catch (const std::exception&) {
          xyz.clear();
          break;
        }
      }
    }
    if (p.name.empty() || xyz.size() != 3) {
      throw base::InputError("--measured: \"" + entry + "\" is not NAME=X,Y,Z (mm)");
    }
    p.position = Eigen::Vector3d(xyz[0], xyz[1], xyz[2]);
    out.push_back(p);
  }
  if (out.empty()) throw base::InputError("--measured: no port given");
  return out;
}

Eigen::Vector2d Pixel(const json& j, const std::string& source, const std::string& field) {
  if (!j.is_array() || j.size() != 2 || !j[0].is_number() || !j[1].is_number()) {
    throw base::FormatError(source, "must be [x, y] in px", field);
  }
  const Eigen::Vector2d p(j[0].get<double>(), j[1].get<double>());
  if (!p.allFinite()) throw base::FormatError(source, "is not finite", field);
  return p;
}

}  // namespace

std::vector<MarkedPort> ReadShafts(const fs::path& path, int width, int height) {
  const std::string source = path.string();
  const json j = json::parse(base::ReadFileBytes(path), nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw base::FormatError(source, "is not a JSON object");
  if (j.value("schema_version", 0) != 1) throw base::FormatError(source, "has no schema_version 1");
  if (!j.contains("ports") || !j["ports"].is_array() || j["ports"].empty()) throw base::FormatError(source, "lists no ports");
  std::vector<MarkedPort> out;
  for (std::size_t i = 0; i < j["ports"].size(); ++i) {
    const json& pj = j["ports"][i];
    const std::string field = "ports[" + std::to_string(i) + "]";
    MarkedPort mp;
    if (!pj.is_object() || !pj.contains("name") || !pj["name"].is_string() || pj["name"].get<std::string>().empty()) {
      throw base::FormatError(source, "needs a name", field);
    }
    mp.name = pj["name"].get<std::string>();
    if (!pj.contains("shafts") || !pj["shafts"].is_array()) throw base::FormatError(source, "needs a shafts array", field);
    for (std::size_t k = 0; k < pj["shafts"].size(); ++k) {
      const json& sj = pj["shafts"][k];
      const std::string sf = field + ".shafts[" + std::to_string(k) + "]";
      if (!sj.is_object() || !sj.contains("frame") || !sj["frame"].is_number_integer()) {
        throw base::FormatError(source, "needs the keyframe's frame number", sf);
      }
      if (!sj.contains("edges") || !sj["edges"].is_array() || sj["edges"].size() != 2) {
        throw base::FormatError(source, "needs two edges of two points each", sf + ".edges");
      }
      recon::ShaftMark m;
      m.frame = sj["frame"].get<int>();
      for (int e = 0; e < 2; ++e) {
        const json& ej = sj["edges"][e];
        if (!ej.is_array() || ej.size() != 2) throw base::FormatError(source, "must be two points", sf + ".edges[" + std::to_string(e) + "]");
        auto& edge = e == 0 ? m.edge_a : m.edge_b;
        for (int q = 0; q < 2; ++q) {
          const std::string pf = sf + ".edges[" + std::to_string(e) + "][" + std::to_string(q) + "]";
          edge[q] = Pixel(ej[q], source, pf);
          if (edge[q].x() < 0 || edge[q].y() < 0 || edge[q].x() > width || edge[q].y() > height) {
            throw base::FormatError(source, "lies outside the " + std::to_string(width) + "×" + std::to_string(height) + " image", pf);
          }
        }
      }
      mp.marks.push_back(m);
    }
    out.push_back(mp);
  }
  return out;
}

void WriteShafts(const fs::path& path, const std::vector<MarkedPort>& ports) {
  json j = {{"schema_version", 1}, {"ports", json::array()}};
  auto px = [](const Eigen::Vector2d& p) { return json::array({std::round(p.x() * 100) / 100, std::round(p.y() * 100) / 100}); };
  for (const MarkedPort& mp : ports) {
    json shafts = json::array();
    for (const recon::ShaftMark& m : mp.marks) {
      shafts.push_back({{"frame", m.frame},
                        {"edges", {{px(m.edge_a[0]), px(m.edge_a[1])}, {px(m.edge_b[0]), px(m.edge_b[1])}}}});
    }
    j["ports"].push_back({{"name", mp.name}, {"shafts", shafts}});
  }
  base::WriteFileAtomic(path, j.dump(1) + "\n");
}

StageResult RunPorts(const fs::path& case_dir, const PortsOptions& options, const base::ProgressCallback& progress,
                     const base::CancellationToken& cancel) {
  return RunDeclaredStage({"ports", {}, {}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    std::error_code ec;
    io::CaseManifest m = c.manifest;
    const fs::path target = c.dir / "ports.json";
    const bool exists = fs::exists(target, ec) || (!m.ports.empty() && fs::exists(c.dir / m.ports, ec));
    if (exists && !options.force) {
      throw base::InputError(c.dir.string() + ": already has " + (m.ports.empty() ? "ports.json" : m.ports) +
                             "; give --force to replace it (the old one is kept as ports.previous.json)");
    }
    StageOutcome out;
    io::PortsFile ports;
    std::vector<io::PortProvenance> provenance;
    if (!options.measured.empty()) {
      ports.frame = std::max(0, options.frame);
      ports.ports = ParseMeasured(options.measured);
      provenance.assign(ports.ports.size(), {"measured", Eigen::Vector3d::Zero(), 0});
      if (!m.exploration_video.empty() && fs::exists(c.dir / m.exploration_video, ec)) {
        const auto n = io::VideoReader::OpenFile(c.dir / m.exploration_video).info().frame_count;
        if (n > 0 && ports.frame >= n) {
          throw base::InputError("--frame " + std::to_string(ports.frame) + " is past the exploration video's " +
                                 std::to_string(n) + " frames");
        }
      }
      out.summary.push_back(std::to_string(ports.ports.size()) + " measured port(s) in the laparoscope frame at exploration frame " +
                            std::to_string(ports.frame));
      if (fs::exists(c.dir / "keyframes" / "keyframes.json", ec)) {
        bool keyframe = false;
        for (const auto& k : recon::ReadKeyframes(c.dir)) keyframe = keyframe || k.frame == ports.frame;
        if (!keyframe) {
          out.warnings.push_back("exploration frame " + std::to_string(ports.frame) +
                                 " is not a keyframe: run reconstruct again so that it becomes one (it puts the ports in the "
                                 "reference frame)");
        }
      }
    } else {
      // Keyframe poses in mm: the SfM poses with the registration's scale.
      if (!fs::exists(c.dir / "keyframes" / "keyframes.json", ec)) {
        throw base::InputError(c.dir.string() + ": has no keyframes; run reconstruct (and register) before estimating ports from shafts");
      }
      const reg::RegistrationRecord registration = reg::ReadRegistration(c.dir);
      const io::Calibration cal = io::ReadCalibration(c.dir / m.calibration);
      const recon::KeyframeCamera camera = recon::ReadKeyframeCamera(c.dir, cal.left.K);
      std::map<int, Eigen::Isometry3d> poses;
      for (const auto& k : recon::ReadKeyframes(c.dir)) {
        Eigen::Isometry3d T = k.camera_from_world;
        T.translation() *= registration.scale;
        poses[k.frame] = T;
      }
      if (poses.empty()) throw base::InputError(c.dir.string() + ": no keyframe is posed");
      ports.frame = options.frame >= 0 ? options.frame : poses.begin()->first;
      if (!poses.count(ports.frame)) {
        throw base::InputError("--frame " + std::to_string(ports.frame) + " is not a posed keyframe");
      }
      const fs::path shafts_path = fs::absolute(options.shafts);
      json estimates = json::array();
      for (const MarkedPort& mp : ReadShafts(shafts_path, cal.left.width, cal.left.height)) {
        std::vector<recon::ShaftPlane> planes;
        for (const recon::ShaftMark& mark : mp.marks) {
          const auto it = poses.find(mark.frame);
          if (it == poses.end()) {
            throw base::InputError(shafts_path.string() + ": port \"" + mp.name + "\": frame " + std::to_string(mark.frame) +
                                   " is not a posed keyframe");
          }
          planes.push_back(recon::PlaneOfShaft(mark, camera.K, it->second));
        }
        recon::PortEstimate e;
        try {
          e = recon::EstimatePort(planes, options.click_sigma_px);
        } catch (const base::InputError& err) {
          throw base::InputError(shafts_path.string() + ": port \"" + mp.name + "\": " + err.what());
        }
        io::Port port;
        port.name = mp.name;
        port.position = poses.at(ports.frame) * e.position;  // into the laparoscope frame at `frame`
        ports.ports.push_back(port);
        provenance.push_back({"shafts", e.sigma_mm, static_cast<int>(planes.size())});
        double worst = 0;
        for (double r : e.residual_mm) worst = std::max(worst, r);
        estimates.push_back({{"name", mp.name}, {"views", planes.size()}, {"sigma_mm", {e.sigma_mm[0], e.sigma_mm[1], e.sigma_mm[2]}},
                             {"residual_max_mm", worst}, {"conditioning", e.conditioning}});
        out.summary.push_back("port \"" + mp.name + "\" from " + std::to_string(planes.size()) + " shaft views: ±" +
                              std::to_string(e.sigma_mm[0]).substr(0, 4) + " mm (1σ, largest axis), residuals ≤ " +
                              std::to_string(worst).substr(0, 4) + " mm");
      }
      out.metrics["estimates"] = estimates;
      out.metrics["shafts_file"] = shafts_path.string();
    }
    p.ThrowIfCancelled();
    if (exists) {
      fs::copy_file(c.dir / (m.ports.empty() ? "ports.json" : m.ports), c.dir / "ports.previous.json",
                    fs::copy_options::overwrite_existing, ec);
      if (ec) throw base::IoError((c.dir / "ports.previous.json").string(), "cannot keep the old ports: " + ec.message());
    }
    io::WritePorts(target, ports, provenance);
    if (m.ports != "ports.json") {
      m.ports = "ports.json";
      io::SaveCase(c.dir, m);
    }
    out.outputs.push_back("ports.json");
    out.metrics["ports"] = static_cast<int>(ports.ports.size());
    out.metrics["frame"] = ports.frame;
    out.message = std::to_string(ports.ports.size()) + " port(s) written";
    return out;
  });
}

}  // namespace resectar::pipeline
