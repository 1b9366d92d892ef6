#include "core/prep/tetgen.h"

#include <Eigen/Dense>
#include <memory>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/process.h"
#include "core/geometry/surface_repair.h"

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

// Runs tetgen with `switches` on `smesh` (its output beside it); returns the .node and .ele
// written. `what` names the input in messages ("the surface of the organ").
std::pair<fs::path, fs::path> RunTetgenOn(const fs::path& smesh, const std::string& switches, const std::string& what,
                                          const TetgenOptions& options, const base::Progress& progress,
                                          std::string* log) {
  base::ProcessOptions p;
  p.argv = {"tetgen", switches, smesh.string()};
  p.debian_package = "tetgen";
  p.timeout_s = options.timeout_s;
  p.cancel = progress.token();
  std::vector<std::string> intersections;
  p.on_line = [&](const std::string& line) {
    base::LogDebug() << "tetgen: " << line;
    if (line.find("ntersect") != std::string::npos) intersections.push_back(line);
  };
  progress.Report(0.0, "tetgen: meshing " + what);
  const base::ProcessResult r = base::RunProcess(p);
  if (r.cancelled) throw base::CancelledError();
  if (r.timed_out) {
    throw base::ExternalProgramError("tetgen did not finish meshing " + what + " within " +
                                     std::to_string(static_cast<int>(options.timeout_s)) + " s");
  }
  const fs::path stem = smesh.parent_path() / smesh.stem();
  const fs::path node = stem.string() + ".1.node", ele = stem.string() + ".1.ele";
  std::error_code ec;
  if (!r.ok() || !fs::exists(ele, ec)) {
    std::string why = intersections.empty() ? "" : ": " + intersections.front();
    if (intersections.size() > 1) why += " (and " + std::to_string(intersections.size() - 1) + " more)";
    throw base::ExternalProgramError("tetgen refused " + what +
                                     (intersections.empty() ? " (exit code " + std::to_string(r.exit_code) + ")"
                                                            : why) +
                                     "; its output is in the log");
  }
  *log = r.output;
  return {node, ele};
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
  TetgenMesh m;
  const auto [node, ele] = RunTetgenOn(smesh, switches.str(), "the surface of " + name, options, progress, &m.log);
  int dims = 0, per = 0;
  const auto nodes = ReadTable(node, &dims);
  const auto tets = ReadTable(ele, &per);
  if (dims != 3 || per != 4) throw base::FormatError(ele.string(), "not a linear tetrahedral mesh");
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

namespace resectar::prep {

const int kC3D10Edges[6][2] = {{0, 1}, {1, 2}, {2, 0}, {0, 3}, {1, 3}, {2, 3}};

namespace {

// A point well inside the solid bounded by `shell` and outside every surface of `exclude`:
// the deepest of candidates just inside the faces (a phantom's tumours are blobs, an organ's
// inside is everything minus its tumours, so a centroid alone would not do).
bool InteriorPoint(const geometry::TriMesh& shell, const std::vector<const geometry::TriMesh*>& exclude,
                   Eigen::Vector3d* point) {
  const geometry::SurfaceQuery q(shell);
  std::vector<std::unique_ptr<geometry::SurfaceQuery>> ex;
  for (const auto* e : exclude) ex.push_back(std::make_unique<geometry::SurfaceQuery>(*e));
  std::vector<Eigen::Vector3d> candidates = {shell.V.colwise().mean().transpose()};
  const Eigen::Index step = std::max<Eigen::Index>(1, shell.F.rows() / 200);
  for (Eigen::Index f = 0; f < shell.F.rows(); f += step) {
    const Eigen::Vector3d a = shell.V.row(shell.F(f, 0)), b = shell.V.row(shell.F(f, 1)), c = shell.V.row(shell.F(f, 2));
    const Eigen::Vector3d n = (b - a).cross(c - a).normalized(), centre = (a + b + c) / 3.0;
    for (double d : {0.5, 1.0, 2.0, 4.0}) candidates.push_back(centre - d * n);
  }
  double best = 0.0;
  bool found = false;
  for (const auto& p : candidates) {
    double depth = q.SignedDistance(p);  // negative inside
    if (depth >= 0) continue;
    bool excluded = false;
    for (const auto& e : ex) {
      const double d = e->SignedDistance(p);
      excluded = excluded || d <= 0;
      depth = std::max(depth, -d);  // distance to the excluded shells counts as well
    }
    if (excluded || depth >= best) continue;
    best = depth;
    *point = p;
    found = true;
  }
  return found;
}

}  // namespace

QuadraticTetMesh RunTetgenQuadratic(const geometry::TriMesh& outer, const std::vector<geometry::TriMesh>& inner,
                                    const std::string& name, const TetgenOptions& options, bool keep_boundary,
                                    const fs::path& work_dir, const base::Progress& progress) {
  base::CheckOptions(options, "tetgen");
  fs::create_directories(work_dir);
  // One PLC: the outer surface and every inner shell as facets, a region seed with an attribute
  // per solid (1: the outer solid minus the shells, k + 1: shell k).
  std::vector<const geometry::TriMesh*> shells = {&outer};
  for (const auto& t : inner) shells.push_back(&t);
  std::vector<Eigen::Vector3d> seeds;
  for (std::size_t s = 0; s < shells.size(); ++s) {
    std::vector<const geometry::TriMesh*> exclude;
    if (s == 0) exclude.assign(shells.begin() + 1, shells.end());
    Eigen::Vector3d p;
    if (!InteriorPoint(*shells[s], exclude, &p)) {
      throw base::InputError(name + (s == 0 ? ": no point inside the organ outside its tumours"
                                            : ": no interior point in tumour surface " + std::to_string(s)));
    }
    seeds.push_back(p);
  }
  std::ostringstream o;
  o.precision(17);
  Eigen::Index nv = 0, nf = 0;
  for (const auto* m : shells) nv += m->V.rows(), nf += m->F.rows();
  o << "# " << name << "\n" << nv << " 3 0 0\n";
  Eigen::Index base_index = 0;
  std::vector<Eigen::Index> offsets;
  for (const auto* m : shells) {
    offsets.push_back(base_index);
    for (Eigen::Index i = 0; i < m->V.rows(); ++i)
      o << base_index + i << ' ' << m->V(i, 0) << ' ' << m->V(i, 1) << ' ' << m->V(i, 2) << '\n';
    base_index += m->V.rows();
  }
  o << nf << " 1\n";  // facets with a boundary marker: the shell's index + 1
  for (std::size_t s = 0; s < shells.size(); ++s) {
    const auto* m = shells[s];
    for (Eigen::Index f = 0; f < m->F.rows(); ++f)
      o << "3 " << offsets[s] + m->F(f, 0) << ' ' << offsets[s] + m->F(f, 1) << ' ' << offsets[s] + m->F(f, 2) << ' '
        << s + 1 << '\n';
  }
  o << "0\n" << seeds.size() << "\n";
  for (std::size_t s = 0; s < seeds.size(); ++s)
    o << s + 1 << ' ' << seeds[s].x() << ' ' << seeds[s].y() << ' ' << seeds[s].z() << ' ' << s + 1 << " -1\n";
  const fs::path smesh = work_dir / "solid.smesh";
  base::WriteFileAtomic(smesh, o.str());
  std::ostringstream switches;
  switches << "-pzQAo2" << (keep_boundary ? "Y" : "") << "q" << options.radius_edge_ratio;
  if (options.max_volume_mm3 > 0) switches << "a" << options.max_volume_mm3;
  QuadraticTetMesh m;
  const auto [node, ele] = RunTetgenOn(smesh, switches.str(), "the surfaces of " + name + " (quadratic)", options,
                                       progress, &m.log);
  int dims = 0, per = 0;
  const auto nodes = ReadTable(node, &dims);
  const auto tets = ReadTable(ele, &per);
  if (dims != 3 || per != 10) throw base::FormatError(ele.string(), "not a quadratic (10-node) tetrahedral mesh");
  m.V.resize(static_cast<Eigen::Index>(nodes.size()), 3);
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    if (nodes[i].size() < 4 || static_cast<std::size_t>(nodes[i][0]) != i) throw base::FormatError(node.string(), "unexpected node numbering");
    m.V.row(static_cast<Eigen::Index>(i)) << nodes[i][1], nodes[i][2], nodes[i][3];
  }
  m.T.resize(static_cast<Eigen::Index>(tets.size()), 10);
  m.region.resize(static_cast<Eigen::Index>(tets.size()));
  for (std::size_t t = 0; t < tets.size(); ++t) {
    const auto& row = tets[t];
    if (row.size() < 12) throw base::FormatError(ele.string(), "element " + std::to_string(t) + ": no region attribute");
    int corner[4], mid[6];
    for (int k = 0; k < 4; ++k) corner[k] = static_cast<int>(row[1 + k]);
    for (int k = 0; k < 6; ++k) mid[k] = static_cast<int>(row[5 + k]);
    for (int k = 0; k < 10; ++k) {
      const int n = k < 4 ? corner[k] : mid[k - 4];
      if (n < 0 || n >= m.V.rows()) throw base::FormatError(ele.string(), "element " + std::to_string(t) + " refers to a missing node");
    }
    Eigen::Matrix3d D;
    for (int k = 0; k < 3; ++k) D.col(k) = (m.V.row(corner[k + 1]) - m.V.row(corner[0])).transpose();
    if (D.determinant() < 0) std::swap(corner[1], corner[2]);
    for (int k = 0; k < 4; ++k) m.T(t, k) = corner[k];
    // Each midside node goes to the slot of the edge it halves (within 1e-6 of the edge's length).
    bool filled[6] = {false, false, false, false, false, false};
    for (int k = 0; k < 6; ++k) {
      const Eigen::Vector3d x = m.V.row(mid[k]).transpose();
      int slot = -1;
      for (int e = 0; e < 6; ++e) {
        const Eigen::Vector3d a = m.V.row(corner[kC3D10Edges[e][0]]).transpose(), b = m.V.row(corner[kC3D10Edges[e][1]]).transpose();
        if ((x - 0.5 * (a + b)).norm() <= 1e-6 * std::max(1e-9, (a - b).norm())) slot = e;
      }
      if (slot < 0 || filled[slot])
        throw base::FormatError(ele.string(), "element " + std::to_string(t) + ": node " + std::to_string(mid[k]) +
                                                  " is not the midpoint of one of its edges");
      filled[slot] = true;
      m.T(t, 4 + slot) = mid[k];
    }
    m.region[static_cast<Eigen::Index>(t)] = static_cast<int>(row[11]) - 1;
  }
  progress.Report(1.0, "tetgen: " + std::to_string(m.T.rows()) + " quadratic tetrahedra");
  return m;
}

}  // namespace resectar::prep
