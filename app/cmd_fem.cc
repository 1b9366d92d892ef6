// `resectar fem --rest REST.vtu --deformed DEF.vtu [--young E] [--poisson NU] [--out OUT.vtu]
// [--report FILE.json]`: the StVK energy of a deformed state and the per-node internal forces,
// element quality and inverted tets. How a user inspects a model, and how the mechanics are
// checked against other implementations. Meshes are taken in whatever unit they come.
#include <algorithm>
#include <cmath>
#include <memory>
#include <iostream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/io/tet_mesh_io.h"
#include "fem/quality.h"
#include "fem/stvk.h"

namespace resectar::app {

namespace {

struct FemOptions {
  std::string rest;                // rest-state tet mesh (.vtu or .msh)
  std::string deformed;            // deformed state, same topology (.vtu or .msh)
  double young = 7.0;              // Young's modulus when the mesh has no young_modulus data
  double poisson = 0.43;           // Poisson's ratio when the mesh has no poisson_ratio data
  std::string young_unit = "kPa";  // unit of --young (and of young_modulus cell data)
  std::string length_unit = "mm";  // unit of the mesh coordinates
  std::string out;                 // write DEF with point data internal_force (.vtu)
  std::string report;              // write the report here (JSON)
  bool Check() const {
    RESECTAR_CHECK_OPTION(!rest.empty() && !deformed.empty());
    RESECTAR_CHECK_OPTION(young > 0 && std::isfinite(young));
    RESECTAR_CHECK_OPTION(poisson > -1.0 && poisson < 0.5);
    return true;
  }
};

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

double Median(Eigen::VectorXd v) {
  std::sort(v.data(), v.data() + v.size());
  const auto n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

int RunFem(const FemOptions& o, const CLI::App& sub, CommandContext& context) {
  base::CheckOptions(o, "fem");
  const io::TetMeshFile rest = io::ReadTetMesh(o.rest);
  const io::TetMeshFile def = io::ReadTetMesh(o.deformed);
  if (def.mesh.V.rows() != rest.mesh.V.rows() || def.mesh.T != rest.mesh.T) {
    throw base::InputError(o.deformed + ": not the same topology as " + o.rest + " (" +
                           std::to_string(def.mesh.V.rows()) + " vs " +
                           std::to_string(rest.mesh.V.rows()) + " nodes, tetrahedra " +
                           (def.mesh.T.rows() == rest.mesh.T.rows() ? "reordered" : "differ") + ")");
  }
  bool young_from_mesh = false, poisson_from_mesh = false;
  const Eigen::VectorXd young =
      MaterialColumn(rest.mesh, "young_modulus", o.young, o.rest, &young_from_mesh);
  const Eigen::VectorXd poisson =
      MaterialColumn(rest.mesh, "poisson_ratio", o.poisson, o.rest, &poisson_from_mesh);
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
  // Rest tets of mixed orientation are legal input but worth a word.
  const int negative_rest = static_cast<int>((rest_volume.array() < 0).count());
  if (negative_rest > 0 && negative_rest < rest_volume.size()) {
    base::LogWarning() << o.rest << ": " << negative_rest
                       << " rest tetrahedra are negatively oriented (energy uses |volume|)";
  }
  // Inverted = orientation differs from the rest state (a negatively ordered rest tet that stays
  // negative is not inverted).
  const Eigen::VectorXd def_volume = fem::TetSignedVolumes(def.mesh.V, def.mesh.T);
  const int inverted = static_cast<int>(((rest_volume.array() * def_volume.array()) <= 0).count());

  const std::string energy_unit = o.young_unit + "·" + o.length_unit + "³";
  const std::string force_unit = o.young_unit + "·" + o.length_unit + "²";
  std::cout << "StVK energy: " << energy << " " << energy_unit << "\n"
            << "nodes: " << rest.mesh.V.rows() << ", tetrahedra: " << rest.mesh.T.rows() << "\n"
            << "material: E " << (young_from_mesh ? "from cell data young_modulus" : std::to_string(o.young) + " " + o.young_unit)
            << ", nu " << (poisson_from_mesh ? "from cell data poisson_ratio" : std::to_string(o.poisson)) << "\n"
            << "max |internal force|: " << force.rowwise().norm().maxCoeff() << " " << force_unit << "\n"
            << "rest quality (mean ratio): min " << quality.minCoeff() << ", median " << Median(quality) << "\n"
            << "inverted tetrahedra: " << inverted << std::endl;

  if (!o.out.empty()) {
    io::TetMesh out = def.mesh;
    out.point_data["internal_force"] = force;
    out.point_data["displacement"] = def.mesh.V - rest.mesh.V;
    Eigen::VectorXd tet_energy = model->TetEnergies(def.mesh.V);
    out.cell_data["stvk_energy"] = tet_energy;
    io::WriteTetMesh(o.out, out);
    base::LogInfo() << "wrote " << o.out << " (point data internal_force, displacement)";
  }
  if (!o.report.empty()) {
    base::Report r;
    r.options = EffectiveOptions(sub);
    r.inputs.push_back(base::RecordFile(fs::current_path(), o.rest));
    r.inputs.push_back(base::RecordFile(fs::current_path(), o.deformed));
    if (!o.out.empty()) r.outputs.push_back(base::RecordFile(fs::current_path(), o.out));
    r.metrics["energy"] = energy;
    r.metrics["energy_unit"] = energy_unit;
    r.metrics["nodes"] = static_cast<int>(rest.mesh.V.rows());
    r.metrics["tets"] = static_cast<int>(rest.mesh.T.rows());
    r.metrics["inverted_tets"] = inverted;
    r.metrics["max_internal_force"] = force.rowwise().norm().maxCoeff();
    r.metrics["force_unit"] = force_unit;
    r.metrics["quality_min"] = quality.minCoeff();
    r.metrics["quality_median"] = Median(quality);
    r.metrics["deformed_quality_min"] = deformed_quality.minCoeff();
    r.metrics["rest_volume"] = rest_volume.cwiseAbs().sum();
    nlohmann::json forces = nlohmann::json::array();
    for (Eigen::Index i = 0; i < force.rows(); ++i) forces.push_back({force(i, 0), force(i, 1), force(i, 2)});
    r.metrics["internal_force"] = forces;
    r.message = "StVK energy " + std::to_string(energy) + " " + energy_unit;
    context.WriteReportFile(o.report, r);
  }
  return kExitOk;
}

}  // namespace

Command FemCommand() {
  Command c;
  c.name = "fem";
  c.summary = "StVK energy, internal forces and element quality of a deformed tet mesh";
  c.setup = [](CLI::App* sub) {
    auto o = std::make_shared<FemOptions>();
    sub->add_option("--rest", o->rest, "rest-state tetrahedral mesh (.vtu or .msh)")->required();
    sub->add_option("--deformed", o->deformed, "deformed state with the same topology")->required();
    sub->add_option("--young", o->young, "Young's modulus when the mesh has no young_modulus cell data")
        ->capture_default_str();
    sub->add_option("--poisson", o->poisson, "Poisson's ratio when the mesh has no poisson_ratio cell data")
        ->capture_default_str();
    sub->add_option("--young-unit", o->young_unit, "unit of the Young's modulus (for the report)")
        ->capture_default_str();
    sub->add_option("--length-unit", o->length_unit, "unit of the coordinates (for the report)")
        ->capture_default_str();
    sub->add_option("--out", o->out, "write the deformed mesh with point data internal_force (.vtu)");
    sub->add_option("--report", o->report, "write a JSON report with the energy and forces");
    return [o, sub](CommandContext& context) { return RunFem(*o, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
