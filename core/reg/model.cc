#include "core/reg/model.h"

#include <cmath>

#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/mesh_io.h"
#include "core/io/tet_mesh_io.h"

namespace resectar::reg {

namespace fs = std::filesystem;
using nlohmann::json;

NodeCombination EmbeddedSurface::Combination(int face, const Eigen::Vector3d& bary) const {
  // At most 3 × (nodes per vertex) entries: a linear search beats a map here (the registration
  // calls this for every cloud point in every iteration).
  NodeCombination c;
  for (int k = 0; k < 3; ++k) {
    const int v = rest.F(face, k);
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(W, v); it; ++it) {
      const int node = static_cast<int>(it.col());
      const double w = bary[k] * it.value();
      std::size_t i = 0;
      while (i < c.nodes.size() && c.nodes[i] != node) ++i;
      if (i == c.nodes.size()) {
        c.nodes.push_back(node);
        c.weights.push_back(w);
      } else {
        c.weights[i] += w;
      }
    }
  }
  // Drop nodes with no weight (a barycentric of 0), keeping at least one.
  std::size_t kept = 0;
  for (std::size_t i = 0; i < c.nodes.size(); ++i) {
    if (c.weights[i] == 0.0 && !(kept == 0 && i + 1 == c.nodes.size())) continue;
    c.nodes[kept] = c.nodes[i];
    c.weights[kept] = c.weights[i];
    ++kept;
  }
  c.nodes.resize(kept);
  c.weights.resize(kept);
  return c;
}

namespace {

EmbeddedSurface ReadEmbedded(const fs::path& path, int num_nodes) {
  const io::MeshFile f = io::ReadMesh(path);
  const auto nodes = f.point_data.find("embedding_nodes");
  const auto weights = f.point_data.find("embedding_weights");
  if (nodes == f.point_data.end() || weights == f.point_data.end() || nodes->second.rows() != f.mesh.V.rows() ||
      weights->second.rows() != f.mesh.V.rows() || nodes->second.cols() != weights->second.cols()) {
    throw base::FormatError(path.string(), "has no embedding in the FEM (point data embedding_nodes / embedding_weights); "
                                           "run prepare again");
  }
  EmbeddedSurface s;
  s.rest = f.mesh;
  std::vector<Eigen::Triplet<double>> t;
  for (Eigen::Index v = 0; v < f.mesh.V.rows(); ++v) {
    double sum = 0.0;
    for (Eigen::Index k = 0; k < nodes->second.cols(); ++k) {
      const double w = weights->second(v, k);
      if (w == 0.0) continue;
      const double id = nodes->second(v, k);
      if (id < 0 || id >= num_nodes || id != std::floor(id)) {
        throw base::FormatError(path.string(), "names FEM node " + std::to_string(id) + " of " + std::to_string(num_nodes),
                                "vertex " + std::to_string(v));
      }
      t.emplace_back(static_cast<int>(v), static_cast<int>(id), w);
      sum += w;
    }
    if (std::abs(sum - 1.0) > 1e-6) {
      throw base::FormatError(path.string(), "embedding weights sum to " + std::to_string(sum) + ", not 1",
                              "vertex " + std::to_string(v));
    }
  }
  s.W.resize(f.mesh.V.rows(), num_nodes);
  s.W.setFromTriplets(t.begin(), t.end());
  return s;
}

}  // namespace

RegistrationModel LoadRegistrationModel(const fs::path& case_dir) {
  const fs::path dir = case_dir / "model";
  if (!fs::exists(dir / "model.json")) {
    throw base::InputError((dir / "model.json").string() + " is missing: run resectar prepare --case " + case_dir.string() +
                           " first");
  }
  const json j = json::parse(base::ReadFileBytes(dir / "model.json"), nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw base::FormatError((dir / "model.json").string(), "is not valid JSON");
  RegistrationModel m;
  m.organ_type = j.contains("organ_type") && j["organ_type"].is_string() ? j["organ_type"].get<std::string>() : "kidney";
  const io::TetMesh fem = io::ReadTetMesh(dir / "fem.vtu").mesh;
  m.rest_nodes = fem.V;
  m.tets = fem.T;
  const auto young = fem.cell_data.find("young_modulus"), poisson = fem.cell_data.find("poisson_ratio");
  if (young == fem.cell_data.end() || poisson == fem.cell_data.end()) {
    throw base::FormatError((dir / "fem.vtu").string(), "has no cell data young_modulus / poisson_ratio");
  }
  try {
    m.young = young->second.col(0);
    m.poisson = poisson->second.col(0);
    m.stvk = std::make_unique<fem::StvkModel>(fem.V, fem.T, m.young, m.poisson);
  } catch (const std::invalid_argument& e) {
    throw base::FormatError((dir / "fem.vtu").string(), e.what());
  }
  const int n = static_cast<int>(fem.V.rows());
  m.organ = ReadEmbedded(dir / "organ.vtp", n);
  for (const json& t : j.value("tumours", json::array())) {
    if (t.contains("surface") && t["surface"].is_string()) m.tumours.push_back(ReadEmbedded(dir / t["surface"].get<std::string>(), n));
    if (t.contains("margin") && t["margin"].is_string()) m.margins.push_back(ReadEmbedded(dir / t["margin"].get<std::string>(), n));
  }
  return m;
}

}  // namespace resectar::reg
