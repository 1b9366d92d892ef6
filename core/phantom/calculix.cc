#include "core/phantom/calculix.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/process.h"

namespace resectar::phantom {

namespace fs = std::filesystem;

double NeoHookean::C10_mpa() const { return 1e-3 * young_kpa / (4.0 * (1.0 + poisson)); }
double NeoHookean::D1_per_mpa() const { return 6.0 * (1.0 - 2.0 * poisson) / (1e-3 * young_kpa); }

std::string CalculixDeck(const prep::QuadraticTetMesh& mesh, const CcxLoadCase& load) {
  const int regions = mesh.region.size() ? mesh.region.maxCoeff() + 1 : 0;
  if (static_cast<int>(load.materials.size()) < regions)
    throw base::InputError("calculix: " + std::to_string(regions) + " mesh regions but " +
                           std::to_string(load.materials.size()) + " materials");
  std::ostringstream o;
  o.precision(12);
  o << "*HEADING\nResectAR phantom ground truth (neo-Hookean, NLGEOM; units mm N s t)\n*NODE, NSET=NALL\n";
  for (Eigen::Index i = 0; i < mesh.V.rows(); ++i)
    o << i + 1 << ", " << mesh.V(i, 0) << ", " << mesh.V(i, 1) << ", " << mesh.V(i, 2) << "\n";
  for (int r = 0; r < regions; ++r) {
    o << "*ELEMENT, TYPE=C3D10, ELSET=E_" << load.materials[r].name << "\n";
    for (Eigen::Index t = 0; t < mesh.T.rows(); ++t) {
      if (mesh.region[t] != r) continue;
      o << t + 1;
      for (int k = 0; k < 10; ++k) o << ", " << mesh.T(t, k) + 1;
      o << "\n";
    }
  }
  auto node_set = [&](const char* name, const std::vector<int>& nodes) {
    o << "*NSET, NSET=" << name << "\n";
    for (std::size_t i = 0; i < nodes.size(); ++i) o << nodes[i] + 1 << (i % 12 == 11 || i + 1 == nodes.size() ? "\n" : ", ");
  };
  if (!load.fixed_nodes.empty()) node_set("N_FIXED", load.fixed_nodes);
  if (!load.reaction_nodes.empty()) node_set("N_REACTION", load.reaction_nodes);
  o << "*ELSET, ELSET=EALL\n";  // every region (gravity acts on all)
  for (int r = 0; r < regions; ++r) o << "E_" << load.materials[r].name << (r + 1 == regions ? "\n" : ", ");
  for (int r = 0; r < regions; ++r) {
    const NeoHookean& m = load.materials[r];
    o << "*MATERIAL, NAME=M_" << m.name << "\n*HYPERELASTIC, NEO HOOKE\n" << m.C10_mpa() << ", " << m.D1_per_mpa()
      << "\n*DENSITY\n" << m.density_kg_m3 * 1e-12 << "\n*SOLID SECTION, ELSET=E_" << m.name << ", MATERIAL=M_" << m.name
      << "\n";
  }
  if (!load.fixed_nodes.empty()) o << "*BOUNDARY\nN_FIXED, 1, 3\n";
  // Results are printed at the end of the step only (a time point at 1.0): every increment's
  // displacements made job.dat 7 MB for a 5 mm phantom.
  o << "*TIME POINTS, NAME=T_END\n1.0\n";
  o << "*STEP, NLGEOM, INC=" << load.max_increments << "\n*STATIC\n"
    << load.initial_increment << ", 1.0, " << load.min_increment << ", " << load.initial_increment << "\n";
  if (!load.prescribed.empty()) {
    o << "*BOUNDARY\n";
    for (const auto& p : load.prescribed) o << p.node + 1 << ", " << p.dof + 1 << ", " << p.dof + 1 << ", " << p.value_mm << "\n";
  }
  const double g = load.gravity_mm_s2.norm();
  if (g > 0) {
    const Eigen::Vector3d d = load.gravity_mm_s2 / g;
    o << "*DLOAD\nEALL, GRAV, " << g << ", " << d.x() << ", " << d.y() << ", " << d.z() << "\n";
  }
  o << "*NODE PRINT, NSET=NALL, TIME POINTS=T_END\nU\n";
  if (!load.reaction_nodes.empty()) o << "*NODE PRINT, NSET=N_REACTION, TOTALS=ONLY, TIME POINTS=T_END\nRF\n";
  o << "*END STEP\n";
  return o.str();
}

namespace {

// The last block of node displacements and the last total reaction in job.dat.
void ParseDat(const fs::path& dat, Eigen::Index nodes, CcxResult* r) {
  std::ifstream in(dat);
  if (!in) throw base::FormatError(dat.string(), "ccx wrote no .dat output");
  std::string line;
  enum { kNone, kDisp, kTotal } block = kNone;
  Eigen::MatrixX3d U = Eigen::MatrixX3d::Zero(nodes, 3);
  Eigen::Index seen = 0;
  bool any = false;
  while (std::getline(in, line)) {
    if (line.find("displacements (vx,vy,vz)") != std::string::npos) {
      block = kDisp;
      seen = 0;
      any = true;
      continue;
    }
    if (line.find("total force") != std::string::npos) {
      block = kTotal;
      continue;
    }
    if (line.find("(") != std::string::npos && line.find("for set") != std::string::npos) {
      block = kNone;
      continue;
    }
    std::istringstream ls(line);
    if (block == kDisp) {
      long id;
      double x, y, z;
      if (!(ls >> id >> x >> y >> z)) continue;
      if (id < 1 || id > nodes) throw base::FormatError(dat.string(), "displacement of unknown node " + std::to_string(id));
      U.row(id - 1) << x, y, z;
      ++seen;
      if (seen == nodes) r->displacement_mm = U;
    } else if (block == kTotal) {
      double x, y, z;
      if (ls >> x >> y >> z) {
        r->reaction_n << x, y, z;
        block = kNone;
      }
    }
  }
  if (!any || r->displacement_mm.rows() != nodes)
    throw base::FormatError(dat.string(), "no complete displacement block (" + std::to_string(seen) + " of " +
                                              std::to_string(nodes) + " nodes)");
}

double NumberAfter(const std::string& line, const std::string& key) {
  const auto at = line.find(key);
  if (at == std::string::npos) return NAN;
  try {
    return std::stod(line.substr(at + key.size()));
  } catch (const std::exception&) {
    return NAN;
  }
}

}  // namespace

CcxResult RunCalculix(const prep::QuadraticTetMesh& mesh, const CcxLoadCase& load, const CcxOptions& options,
                      const fs::path& work_dir, const base::Progress& progress) {
  base::CheckOptions(options, "calculix");
  fs::create_directories(work_dir);
  CcxResult result;
  result.deck = work_dir / "job.inp";
  base::WriteFileAtomic(result.deck, CalculixDeck(mesh, load));
  std::error_code ec;
  fs::remove(work_dir / "job.dat", ec);  // a stale result must not be read as this run's
  base::ProcessOptions p;
  p.argv = {"ccx", "-i", "job"};
  p.debian_package = "calculix-ccx";
  p.working_dir = work_dir;
  p.timeout_s = options.timeout_s;
  p.cancel = progress.token();
  p.environment = {{"OMP_NUM_THREADS", std::to_string(options.threads)},
                   {"CCX_NPROC_EQUATION_SOLVER", std::to_string(options.threads)}};
  p.keep_existing = false;  // the thread count is part of the result's reproducibility
  double time = 0.0;
  std::vector<std::string> errors, tail;
  bool converged_last = false, finished = false;
  p.on_line = [&](const std::string& line) {
    base::LogDebug() << "ccx: " << line;
    tail.push_back(line);
    if (tail.size() > 12) tail.erase(tail.begin());
    if (line.find("*ERROR") != std::string::npos) errors.push_back(line);
    if (line.rfind(" iteration ", 0) == 0) ++result.iterations;
    if (line.find("actual total time=") != std::string::npos) time = NumberAfter(line, "actual total time=");
    const auto first = line.find_first_not_of(' ');
    const std::string trimmed = first == std::string::npos ? "" : line.substr(first);
    if (trimmed.rfind("convergence", 0) == 0) {  // "convergence" or "convergence; the increment size is ..."
      ++result.increments;
      converged_last = true;
      progress.Report(std::min(0.99, time), "CalculiX: increment " + std::to_string(result.increments) + ", time " +
                                                std::to_string(time).substr(0, 5));
    } else if (trimmed.rfind("no convergence", 0) == 0) {
      converged_last = false;
    }
    if (trimmed.rfind("Job finished", 0) == 0) finished = true;
    // "CalculiX Version 2.20, Copyright ..." (a run) or "This is Version 2.20" (ccx -v).
    if (result.version.empty() && line.find("Version ") != std::string::npos) {
      std::istringstream vs(line.substr(line.find("Version ") + 8));
      vs >> result.version;
      if (!result.version.empty() && result.version.back() == ',') result.version.pop_back();
    }
  };
  progress.Report(0.0, "CalculiX: solving " + std::to_string(mesh.T.rows()) + " C3D10 elements");
  const base::ProcessResult r = base::RunProcess(p);
  result.elapsed_s = r.elapsed_s;
  if (r.cancelled) throw base::CancelledError();
  auto last_lines = [&] {
    std::string s;
    for (const auto& l : tail) s += "\n  " + l;
    return s;
  };
  if (r.timed_out)
    throw base::ExternalProgramError("ccx did not finish within " + std::to_string(static_cast<int>(options.timeout_s)) +
                                     " s (" + std::to_string(result.increments) + " increments converged)");
  if (!errors.empty()) throw base::ExternalProgramError("ccx: " + errors.front() + last_lines());
  if (!r.ok()) throw base::ExternalProgramError("ccx exited with code " + std::to_string(r.exit_code) + last_lines());
  if (!finished || !converged_last || std::abs(time - 1.0) > 1e-9)
    throw base::ExternalProgramError("ccx did not converge to the end of the step (reached time " + std::to_string(time) +
                                     ")" + last_lines());
  // The residual: ccx's own convergence log (job.cvg: the force residual of each iteration in %
  // of the average force, in E format); its console prints fixed 6 decimals, too coarse.
  {
    std::ifstream cvg(work_dir / "job.cvg");
    std::string line;
    double last = NAN;
    while (std::getline(cvg, line)) {
      std::istringstream ls(line);
      int step, inc, att, iter, cont;
      double resid;
      if (ls >> step >> inc >> att >> iter >> cont >> resid) last = resid;
    }
    if (!std::isfinite(last)) throw base::FormatError((work_dir / "job.cvg").string(), "ccx wrote no convergence log");
    result.relative_residual = last / 100.0;
  }
  ParseDat(work_dir / "job.dat", mesh.V.rows(), &result);
  progress.Report(1.0, "CalculiX: converged in " + std::to_string(result.increments) + " increments");
  return result;
}

Eigen::VectorXd VolumeChange(const prep::QuadraticTetMesh& mesh, const Eigen::MatrixX3d& u) {
  // At the centroid (all barycentric coordinates 1/4) the corner shape functions L(2L − 1) have
  // zero gradient; each midside node's 4 L_i L_j has gradient 1 along L_i and L_j. With
  // ξ = (L1, L2, L3) and L4 = 1 − ξ1 − ξ2 − ξ3: dN/dξ_a = dN/dL_a − dN/dL_4.
  Eigen::VectorXd out(mesh.T.rows());
  for (Eigen::Index t = 0; t < mesh.T.rows(); ++t) {
    Eigen::Matrix3d JX = Eigen::Matrix3d::Zero(), Jx = Eigen::Matrix3d::Zero();
    for (int e = 0; e < 6; ++e) {
      Eigen::Vector4d dL = Eigen::Vector4d::Zero();
      dL[prep::kC3D10Edges[e][0]] = 1.0;
      dL[prep::kC3D10Edges[e][1]] = 1.0;
      const Eigen::Vector3d dxi(dL[0] - dL[3], dL[1] - dL[3], dL[2] - dL[3]);
      const int n = mesh.T(t, 4 + e);
      const Eigen::Vector3d X = mesh.V.row(n).transpose(), x = X + u.row(n).transpose();
      JX += X * dxi.transpose();
      Jx += x * dxi.transpose();
    }
    out[t] = std::abs((Jx * JX.inverse()).determinant() - 1.0);
  }
  return out;
}

}  // namespace resectar::phantom
