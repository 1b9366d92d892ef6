#include "core/prep/tetgen.h"

#include <Eigen/Dense>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/process.h"

namespace resectar::prep {

namespace fs = std::filesystem;

namespace {

std::vector<std::vector<double>> ReadTable(const fs::path& path, int* columns) {
  std::istringstream in(base::ReadFileBytes(path));
  std::string line;
  std::vector<std::vector<double>> rows;
  long expected = -1;
  while (std::getline(in, line)) {
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream ls(line);
    std::vector<double> v;
    double x;
    while (ls >> x) v.push_back(x);
    if (v.empty()) continue;
    if (expected < 0) {  // header: count, then dimension / nodes per element, ...
      expected = static_cast<long>(v[0]);
      *columns = v.size() > 1 ? static_cast<int>(v[1]) : 0;
      continue;
    }
    rows.push_back(std::move(v));
  }
  if (expected < 0 || static_cast<long>(rows.size()) != expected) {
    throw base::FormatError(path.string(), "tetgen output is incomplete");
  }
  return rows;
}

}  // namespace

TetgenMesh RunTetgen(const geometry::TriMesh& surface, const std::string& name,
                     const TetgenOptions& options, const fs::path& work_dir,
                     const base::Progress& progress) {
  base::CheckOptions(options, "tetgen");
  fs::create_directories(work_dir);
  const fs::path smesh = work_dir / "surface.smesh";
  std::ostringstream o;
  o.precision(17);
  o << "# " << name << "\n" << surface.V.rows() << " 3 0 0\n";
  for (Eigen::Index i = 0; i < surface.V.rows(); ++i) {
    o << i << ' ' << surface.V(i, 0) << ' ' << surface.V(i, 1) << ' ' << surface.V(i, 2) << '\n';
  }
  o << surface.F.rows() << " 0\n";
  for (Eigen::Index f = 0; f < surface.F.rows(); ++f) {
    o << "3 " << surface.F(f, 0) << ' ' << surface.F(f, 1) << ' ' << surface.F(f, 2) << '\n';
  }
  o << "0\n0\n";
  base::WriteFileAtomic(smesh, o.str());
  std::ostringstream switches;
  switches << "-pzQq" << options.radius_edge_ratio;
  if (options.max_volume_mm3 > 0) switches << "a" << options.max_volume_mm3;
  base::ProcessOptions p;
  p.argv = {"tetgen", switches.str(), smesh.string()};
  p.debian_package = "tetgen";
  p.timeout_s = options.timeout_s;
  p.cancel = progress.token();
  std::vector<std::string> intersections;
  p.on_line = [&](const std::string& line) {
    base::LogDebug() << "tetgen: " << line;
    if (line.find("ntersect") != std::string::npos) intersections.push_back(line);
  };
  progress.Report(0.0, "tetgen: meshing " + name);
  const base::ProcessResult r = base::RunProcess(p);
  if (r.cancelled) throw base::CancelledError();
  if (r.timed_out) {
    throw base::ExternalProgramError("tetgen did not finish meshing " + name + " within " +
                                     std::to_string(static_cast<int>(options.timeout_s)) + " s");
  }
  const fs::path node = work_dir / "surface.1.node", ele = work_dir / "surface.1.ele";
  std::error_code ec;
  if (!r.ok() || !fs::exists(ele, ec)) {
    std::string why = intersections.empty() ? "" : ": " + intersections.front();
    if (intersections.size() > 1) why += " (and " + std::to_string(intersections.size() - 1) + " more)";
    throw base::ExternalProgramError("tetgen refused the surface of " + name +
                                     (intersections.empty() ? " (exit code " + std::to_string(r.exit_code) + ")"
                                                            : why) +
                                     "; its output is in the log");
  }
  int dims = 0, per = 0;
  const auto nodes = ReadTable(node, &dims);
  const auto tets = ReadTable(ele, &per);
  if (dims != 3 || per != 4) throw base::FormatError(ele.string(), "not a linear tetrahedral mesh");
  TetgenMesh m;
  m.log = r.output;
  m.V.resize(static_cast<Eigen::Index>(nodes.size()), 3);
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    if (nodes[i].size() < 4 || static_cast<std::size_t>(nodes[i][0]) != i) {
      throw base::FormatError(node.string(), "unexpected node numbering");
    }
    m.V.row(i) << nodes[i][1], nodes[i][2], nodes[i][3];
  }
  m.T.resize(static_cast<Eigen::Index>(tets.size()), 4);
  for (std::size_t t = 0; t < tets.size(); ++t) {
    if (tets[t].size() < 5) throw base::FormatError(ele.string(), "short element line");
    for (int k = 0; k < 4; ++k) m.T(t, k) = static_cast<int>(tets[t][1 + k]);
    if ((m.T.row(t).array() < 0).any() || (m.T.row(t).array() >= m.V.rows()).any()) {
      throw base::FormatError(ele.string(), "element refers to a missing node");
    }
    Eigen::Matrix3d D;
    for (int k = 0; k < 3; ++k) D.col(k) = (m.V.row(m.T(t, k + 1)) - m.V.row(m.T(t, 0))).transpose();
    if (D.determinant() < 0) std::swap(m.T(t, 1), m.T(t, 2));
  }
  progress.Report(1.0, "tetgen: " + std::to_string(m.T.rows()) + " tetrahedra");
  return m;
}

}  // namespace resectar::prep
