// The `fem` stage: the StVK energy of a deformed state and the per-node internal forces, element
// quality and inverted tets. How a user inspects a model, and how the mechanics are checked
// against other implementations. Meshes are taken in whatever unit they come.
#include <algorithm>
#include <cmath>
#include <memory>
#include <sstream>

#include "core/base/stats.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/io/tet_mesh_io.h"
#include "core/pipeline/stages.h"
#include "fem/quality.h"
#include "fem/stvk.h"

namespace resectar::pipeline {

void FemOptions::Declare(base::OptionSet& set) {
  set.Path("rest", rest, "rest-state tetrahedral mesh (.vtu or .msh)", true);
  set.Path("deformed", deformed, "deformed state with the same topology", true);
  set.Double("young", young, "", "Young's modulus when the mesh has no young_modulus cell data (in --young-unit)",
             {1e-12, 1e12});
  set.Double("poisson", poisson, "", "Poisson's ratio when the mesh has no poisson_ratio cell data", {-0.999, 0.499999});
  set.String("young-unit", young_unit, "unit of the Young's modulus (for the report)");
  set.String("length-unit", length_unit, "unit of the coordinates (for the report)");
  set.Path("out", out, "write the deformed mesh with point data internal_force (.vtu)");
  set.Path("report", report, "write a JSON report with the energy and forces");
}

bool FemOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!rest.empty() && !deformed.empty(), "--rest and --deformed are required");
  RESECTAR_CHECK_OPTION_MSG(young > 0 && std::isfinite(young), "--young: must be a positive number");
  RESECTAR_CHECK_OPTION_MSG(poisson > -1.0 && poisson < 0.5, "--poisson: must be in (-1, 0.5)");
  return true;
}

namespace {

Eigen::VectorXd MaterialColumn(const io::TetMesh& mesh, const std::string& name, double fallback,
                               const std::string& source, bool* from_mesh) {
  const auto it = mesh.cell_data.find(name);
  *from_mesh = it != mesh.cell_data.end();
  if (!*from_mesh) return Eigen::VectorXd::Constant(1, fallback);
  if (it->second.cols() != 1 || it->second.rows() != mesh.T.rows()) {
    throw base::FormatError(source, "must have one value per tetrahedron", "cell data '" + name + "'");
  }
  return it->second.col(0);
}

double Median(const Eigen::VectorXd& v) { return base::Median(std::vector<double>(v.data(), v.data() + v.size())); }

StageOutcome InspectFem(const FemOptions& o) {
  CheckStageOptions(o, "fem");
  const io::TetMeshFile rest = io::ReadTetMesh(o.rest);
  const io::TetMeshFile def = io::ReadTetMesh(o.deformed);
  if (def.mesh.V.rows() != rest.mesh.V.rows() || def.mesh.T != rest.mesh.T) {
    throw base::InputError(o.deformed + ": not the same topology as " + o.rest + " (" +
                           std::to_string(def.mesh.V.rows()) + " vs " + std::to_string(rest.mesh.V.rows()) +
                           " nodes, tetrahedra " + (def.mesh.T.rows() == rest.mesh.T.rows() ? "reordered" : "differ") +
                           ")");
  }
  bool young_from_mesh = false, poisson_from_mesh = false;
  const Eigen::VectorXd young = MaterialColumn(rest.mesh, "young_modulus", o.young, o.rest, &young_from_mesh);
  const Eigen::VectorXd poisson = MaterialColumn(rest.mesh, "poisson_ratio", o.poisson, o.rest, &poisson_from_mesh);
  std::unique_ptr<fem::StvkModel> model;
  try {
    model = std::make_unique<fem::StvkModel>(rest.mesh.V, rest.mesh.T, young, poisson);
  } catch (const std::invalid_argument& e) {
    throw base::FormatError(o.rest, std::string(e.what()).substr(std::string("StVK model: ").size()));
  }
  fem::StvkStats stats;
  Eigen::VectorXd gradient;
  const double energy = model->EnergyAndGradient(def.mesh.V, &gradient, &stats);
  const Eigen::VectorXd quality = fem::TetQuality(rest.mesh.V, rest.mesh.T);
  const Eigen::VectorXd deformed_quality = fem::TetQuality(def.mesh.V, def.mesh.T);
  const Eigen::VectorXd rest_volume = fem::TetSignedVolumes(rest.mesh.V, rest.mesh.T);
  Eigen::MatrixX3d force(rest.mesh.V.rows(), 3);
  for (Eigen::Index i = 0; i < force.rows(); ++i) force.row(i) = -gradient.segment<3>(3 * i).transpose();
  StageOutcome out;
  // Rest tets of mixed orientation are legal input but worth a word.
  const int negative_rest = static_cast<int>((rest_volume.array() < 0).count());
  if (negative_rest > 0 && negative_rest < rest_volume.size()) {
    out.warnings.push_back(o.rest + ": " + std::to_string(negative_rest) +
                           " rest tetrahedra are negatively oriented (energy uses |volume|)");
  }
  // Inverted = orientation differs from the rest state (a negatively ordered rest tet that stays
  // negative is not inverted).
  const Eigen::VectorXd def_volume = fem::TetSignedVolumes(def.mesh.V, def.mesh.T);
  const int inverted = static_cast<int>(((rest_volume.array() * def_volume.array()) <= 0).count());

  const std::string energy_unit = o.young_unit + "·" + o.length_unit + "³";
  const std::string force_unit = o.young_unit + "·" + o.length_unit + "²";
  const double max_force = force.rowwise().norm().maxCoeff();
  auto num = [](double v) {  // six significant digits, as a stream prints them ("0", "18.3108")
    std::ostringstream s;
    s << v;
    return s.str();
  };
  out.summary = {
      "StVK energy: " + num(energy) + " " + energy_unit,
      "nodes: " + std::to_string(rest.mesh.V.rows()) + ", tetrahedra: " + std::to_string(rest.mesh.T.rows()),
      "material: E " + (young_from_mesh ? std::string("from cell data young_modulus") : num(o.young) + " " + o.young_unit) +
          ", nu " + (poisson_from_mesh ? std::string("from cell data poisson_ratio") : num(o.poisson)),
      "max |internal force|: " + num(max_force) + " " + force_unit,
      "rest quality (mean ratio): min " + num(quality.minCoeff()) + ", median " + num(Median(quality)),
      "inverted tetrahedra: " + std::to_string(inverted)};
  out.inputs = {fs::absolute(o.rest).string(), fs::absolute(o.deformed).string()};
  if (!o.out.empty()) {
    io::TetMesh mesh = def.mesh;
    mesh.point_data["internal_force"] = force;
    mesh.point_data["displacement"] = def.mesh.V - rest.mesh.V;
    mesh.cell_data["stvk_energy"] = model->TetEnergies(def.mesh.V);
    io::WriteTetMesh(o.out, mesh);
    base::LogInfo() << "wrote " << o.out << " (point data internal_force, displacement)";
    out.outputs.push_back(fs::absolute(o.out).string());
  }
  auto& m = out.metrics;
  m["energy"] = energy;
  m["energy_unit"] = energy_unit;
  m["nodes"] = static_cast<int>(rest.mesh.V.rows());
  m["tets"] = static_cast<int>(rest.mesh.T.rows());
  m["inverted_tets"] = inverted;
  m["max_internal_force"] = max_force;
  m["force_unit"] = force_unit;
  m["quality_min"] = quality.minCoeff();
  m["quality_median"] = Median(quality);
  m["deformed_quality_min"] = deformed_quality.minCoeff();
  m["rest_volume"] = rest_volume.cwiseAbs().sum();
  nlohmann::json forces = nlohmann::json::array();
  for (Eigen::Index i = 0; i < force.rows(); ++i) forces.push_back({force(i, 0), force(i, 1), force(i, 2)});
  m["internal_force"] = forces;
  out.message = "StVK energy " + num(energy) + " " + energy_unit;
  return out;
}

}  // namespace

StageResult RunFem(const FemOptions& options, const ProgressCallback& progress, const CancellationToken& cancel) {
  StageSpec spec{"fem", base::EffectiveOptions(options, "fem"), {}};
  spec.has_case = false;
  StageResult r = RunStage(spec, {}, progress, cancel,
                           [&](const OpenedCase&, const base::Progress&) { return InspectFem(options); });
  if (!options.report.empty() && r.status != StageStatus::kCancelled) {
    try {
      base::WriteReportFile(options.report, ToReport(r, spec.options));
      r.report = options.report;
    } catch (const base::Error& e) {
      r.status = StageStatus::kFailed;
      r.message = e.what();
    }
  }
  return r;
}

}  // namespace resectar::pipeline
