#include "core/prep/prepare.h"

#include "core/base/stats.h"
#include "core/base/staged_dir.h"
#include "core/base/option_set.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <tuple>

#include <Eigen/Dense>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/sha256.h"
#include "core/geometry/tri_mesh.h"
#include "core/io/case_manifest.h"
#include "core/io/label_volume.h"
#include "core/io/mesh_io.h"
#include "core/io/tet_mesh_io.h"
#include "core/prep/materials.h"
#include "fem/grid_model.h"
#include "fem/quality.h"
#include "fem/stvk.h"

namespace resectar::prep {

namespace fs = std::filesystem;
using geometry::TriMesh;
using nlohmann::json;

const char* ToString(Mesher m) { return m == Mesher::kTetgen ? "tetgen" : "grid"; }

void PrepareOptions::Declare(base::OptionSet& set) {
  set.Enum("mesher", mesher, {{Mesher::kGrid, "grid"}, {Mesher::kTetgen, "tetgen"}},
           "grid (the paper's 6 mm vertex grid) or tetgen (conforming)");
  set.Double("spacing", spacing_mm, "mm", "grid spacing", {0.5, 50.0});
  set.OptionalDouble("margin", margin_mm, "mm", "safe margin for every tumour", "per tumour from case.json, else 5",
                     {0.1, 50.0});
  set.Double("margin-voxel", margin_voxel_mm, "mm", "distance-grid spacing for margins (0: w/8)", base::AtLeast(0));
  set.Double("tetgen-quality", tetgen.radius_edge_ratio, "", "TetGen radius-edge bound (-q)", base::AtLeast(1.0));
  set.Double("tetgen-max-volume", tetgen.max_volume_mm3, "mm³", "TetGen maximum tet volume (-a; 0: none)",
             base::AtLeast(0));
  set.Int("tetgen-surface-triangles", tetgen_surface_triangles, "",
          "decimate the organ surface to about this many triangles for TetGen", base::AtLeast(100));
  set.Int("target-triangles", label_surface.target_triangles, "",
          "decimate organ surfaces from label volumes to about this many triangles (0: keep all)", base::AtLeast(0));
  set.NoFlag("units-check", units_check, "accept an organ whose size looks like a unit mistake");
}

bool PrepareOptions::Check() const {
  RESECTAR_CHECK_OPTION(spacing_mm > 0.5 && spacing_mm <= 50.0);
  RESECTAR_CHECK_OPTION(!margin_mm || (*margin_mm > 0 && *margin_mm <= 50.0));
  RESECTAR_CHECK_OPTION(margin_voxel_mm >= 0);
  RESECTAR_CHECK_OPTION(tetgen.Check());
  RESECTAR_CHECK_OPTION(tetgen_surface_triangles >= 100);
  RESECTAR_CHECK_OPTION(repair.Check());
  RESECTAR_CHECK_OPTION(label_surface.Check());
  return true;
}

namespace {

struct Structure {
  std::string name;
  std::string source;  // case-relative input
  TriMesh mesh;
  geometry::RepairReport repair;
  double margin_mm = 5.0;
};

class Timer {
 public:
  double Lap() {
    const auto now = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(now - last_).count();
    last_ = now;
    return s;
  }

 private:
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

using base::Median;

double Round(double v, int digits) {
  const double s = std::pow(10.0, digits);
  return std::round(v * s) / s;
}

// Embedding rows as point data: K node ids and K weights per vertex.
std::map<std::string, Eigen::MatrixXd> EmbeddingData(const fem::Embedding& e, int k) {
  Eigen::MatrixXd nodes = Eigen::MatrixXd::Zero(e.W.rows(), k), weights = Eigen::MatrixXd::Zero(e.W.rows(), k);
  for (int r = 0; r < e.W.rows(); ++r) {
    int c = 0;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(e.W, r); it && c < k; ++it, ++c) {
      nodes(r, c) = it.col();
      weights(r, c) = it.value();
    }
  }
  return {{"embedding_nodes", nodes}, {"embedding_weights", weights}};
}

}  // namespace

namespace {

// Everything the steps of RunPrepare hand each other, in the order they fill it.
struct PrepareContext {
  PrepareContext(const fs::path& dir, const PrepareOptions& o, const base::Progress& p, PrepareResult& r)
      : case_dir(dir), options(o), progress(p), result(r) {}
  const fs::path& case_dir;
  const PrepareOptions& options;
  const base::Progress& progress;
  PrepareResult& result;
  json timings = json::object();
  Timer timer;
  io::CaseManifest manifest;
  io::Space space = io::Space::kUnknown;
  Material healthy, tumour_material;
  // 1. Read.
  Structure organ;
  std::vector<Structure> tumours;
  json label_volumes = json::object();
  // 2. Repaired.
  geometry::MeshStats organ_stats;
  // 3. Placed, with margins.
  std::unique_ptr<geometry::SurfaceQuery> organ_query;
  json tumours_json = json::array();
  std::vector<TriMesh> margins;
  // 4. The FEM.
  std::vector<std::unique_ptr<geometry::SurfaceQuery>> tumour_queries;
  Eigen::MatrixX3d V;
  Eigen::MatrixX4i T;
  fem::GridModel grid;
  json mesher;
  // 5. Materials.
  Eigen::VectorXd fraction, young, poisson, quality, volumes;
  // 6. Embeddings.
  bool trilinear = true;
  int k = 8;
  fem::Embedding organ_embedding;
  std::vector<fem::Embedding> tumour_embeddings, margin_embeddings;
  int extrapolated_tumour = 0, extrapolated_margin = 0;
};

// Surfaces from files or from the label volume (with its label table).
void ReadSegmentation(PrepareContext& c) {
  // ---- 1. Surfaces, from files or from the label volume.
  c.progress.Report(0.0, "reading the segmentation");
  io::MeshReadOptions read;
  read.assume_space = c.space;
  read.convert_to = c.space;
  auto margin_for = [&](const io::TumourEntry* entry) {
    if (c.options.margin_mm) return *c.options.margin_mm;
    return entry ? entry->margin_mm : 5.0;
  };
  c.label_volumes = json::object();
  // case.json gives the margins, the organ type (materials) and the space: an input too, so a
  // margin edited there makes the model stale.
  c.result.inputs.push_back("case.json");
  if (!c.manifest.organ.empty()) {
    c.organ.name = "organ";
    c.organ.source = c.manifest.organ;
    c.organ.mesh = io::ReadMesh(c.case_dir / c.manifest.organ, read).mesh;
    c.result.inputs.push_back(c.manifest.organ);
    for (const auto& t : c.manifest.tumours) {
      if (t.surface.empty()) {
        if (c.manifest.label_volume.empty()) {
          throw base::InputError((c.case_dir / "case.json").string() + ": tumour '" + t.name +
                                 "' has no surface and the case has no label volume");
        }
        continue;  // from the label volume below
      }
      Structure s;
      s.name = t.name;
      s.source = t.surface;
      s.mesh = io::ReadMesh(c.case_dir / t.surface, read).mesh;
      s.margin_mm = margin_for(&t);
      c.tumours.push_back(std::move(s));
      c.result.inputs.push_back(t.surface);
    }
  }
  if (!c.manifest.label_volume.empty()) {
    io::LabelVolume volume = io::ReadLabelVolume(c.case_dir / c.manifest.label_volume);
    c.result.inputs.push_back(c.manifest.label_volume);
    if (c.space != io::Space::kUnknown && volume.space != io::Space::kUnknown) volume.ConvertTo(c.space);
    const auto counts = volume.LabelCounts();
    std::vector<std::int32_t> organ_labels, all_tissue;
    for (const auto& [label, entry] : c.manifest.labels) {
      if (!counts.count(label)) {
        throw base::InputError((c.case_dir / c.manifest.label_volume).string() + ": label " +
                               std::to_string(label) + " ('" + entry.name +
                               "') of case.json does not occur in the volume");
      }
      if (entry.role == "organ") organ_labels.push_back(label);
      if (entry.role != "other") all_tissue.push_back(label);
    }
    auto world = [&](const Eigen::Vector3d& ijk) { return volume.WorldFromIndex(ijk); };
    const double voxel_ml = volume.spacing.prod() / 1000.0;
    if (c.manifest.organ.empty()) {
      if (organ_labels.empty()) {
        throw base::InputError((c.case_dir / "case.json").string() +
                               ": the label table names no label with role 'organ'");
      }
      c.organ.name = "organ";
      c.organ.source = c.manifest.label_volume;
      // The organ is its own tissue plus the tumours inside it.
      c.organ.mesh = geometry::SurfaceFromLabels(volume.labels, volume.size, all_tissue, world,
                                               c.options.label_surface);
    }
    for (const auto& [label, entry] : c.manifest.labels) {
      if (entry.role != "tumour") continue;
      const io::TumourEntry* t = nullptr;
      for (const auto& e : c.manifest.tumours) {
        if (e.name == entry.name) t = &e;
      }
      if (t && !t->surface.empty()) continue;  // given as a surface
      Structure s;
      s.name = entry.name;
      s.source = c.manifest.label_volume;
      geometry::LabelSurfaceOptions small = c.options.label_surface;
      small.target_triangles = std::min(small.target_triangles == 0 ? 4000 : small.target_triangles, 4000);
      s.mesh = geometry::SurfaceFromLabels(volume.labels, volume.size, {label}, world, small);
      s.margin_mm = margin_for(t);
      c.label_volumes[entry.name] = Round(counts.at(label) * voxel_ml, 4);
      c.tumours.push_back(std::move(s));
    }
  }
}

// Validation and repair (CGAL), and the units check.
void RepairStructures(PrepareContext& c) {
  // ---- 2. Validation and repair.
  c.progress.Report(0.15, "checking and repairing surfaces");
  auto repair = [&](Structure& s) {
    s.mesh = geometry::RepairSurface(s.mesh, (c.case_dir / s.source).string() +
                                                 (s.name == "organ" ? "" : " (" + s.name + ")"),
                                     c.options.repair, &s.repair);
    for (const auto& a : s.repair.Actions()) {
      base::LogInfo() << s.name << ": " << a;
    }
  };
  repair(c.organ);
  for (auto& t : c.tumours) repair(t);
  c.organ_stats = geometry::AnalyzeMesh(c.organ.mesh);
  const double organ_extent = c.organ_stats.extent().maxCoeff();
  const std::string units = geometry::UnitsHint(organ_extent, /*whole_organ=*/true);
  if (!units.empty()) {
    if (c.options.units_check) {
      throw base::InputError((c.case_dir / c.organ.source).string() + ": " + units +
                             " (if the size is right, run with --no-units-check)");
    }
    c.result.warnings.push_back(c.organ.source + ": " + units);
  }
}

// Each tumour inside / exophytic / outside, and its safe margin (§2.1).
void PlaceTumoursAndMargins(PrepareContext& c) {
  // ---- 3. Tumour positions and safe margins.
  c.progress.Report(0.3, "tumour positions and safe margins");
  c.organ_query = std::make_unique<geometry::SurfaceQuery>(c.organ.mesh);
  const geometry::SurfaceQuery& organ_query = *c.organ_query;
  c.tumours_json = json::array();
  for (std::size_t i = 0; i < c.tumours.size(); ++i) {
    const Structure& t = c.tumours[i];
    int inside = 0;
    for (Eigen::Index v = 0; v < t.mesh.V.rows(); ++v) inside += organ_query.Inside(t.mesh.V.row(v).transpose());
    const double fraction_outside = 1.0 - static_cast<double>(inside) / static_cast<double>(t.mesh.V.rows());
    std::string position = "inside";
    if (inside == 0) {
      throw base::InputError((c.case_dir / t.source).string() + ": tumour '" + t.name +
                             "' lies entirely outside the organ (check the space: RAS vs LPS)");
    }
    if (inside < t.mesh.V.rows()) {
      position = "exophytic";
      c.result.warnings.push_back("tumour '" + t.name + "' is exophytic: " +
                                std::to_string(static_cast<int>(std::round(100 * fraction_outside))) +
                                " % of its surface lies outside the organ");
    }
    c.progress.Sub(0.3, 0.55).Report(static_cast<double>(i) / c.tumours.size(), "safe margin of " + t.name);
    c.margins.push_back(geometry::OffsetSurface(t.mesh, t.margin_mm, c.options.margin_voxel_mm));
    const geometry::MeshStats ts = geometry::AnalyzeMesh(t.mesh);
    const geometry::MeshStats ms = geometry::AnalyzeMesh(c.margins.back());
    json tj;
    tj["name"] = t.name;
    tj["source"] = t.source;
    tj["position"] = position;
    tj["fraction_of_surface_outside"] = Round(fraction_outside, 4);
    tj["margin_mm"] = t.margin_mm;
    tj["volume_ml"] = Round(std::abs(ts.signed_volume) / 1000.0, 4);
    tj["margin_volume_ml"] = Round(std::abs(ms.signed_volume) / 1000.0, 4);
    tj["centroid_mm"] = {Round(t.mesh.V.col(0).mean(), 3), Round(t.mesh.V.col(1).mean(), 3),
                         Round(t.mesh.V.col(2).mean(), 3)};
    if (c.label_volumes.contains(t.name)) tj["label_volume_ml"] = c.label_volumes[t.name];
    tj["repairs"] = t.repair.Actions();
    c.tumours_json.push_back(tj);
    c.progress.ThrowIfCancelled();
  }
}

// The core paper's vertex grid cropped to the cells touching the structures, or TetGen.
void BuildFem(PrepareContext& c) {
  // ---- 4. The FEM.
  c.progress.Report(0.55, std::string("building the FEM (") + ToString(c.options.mesher) + ")");
  for (const auto& t : c.tumours) c.tumour_queries.push_back(std::make_unique<geometry::SurfaceQuery>(t.mesh));
  const geometry::SurfaceQuery& organ_query = *c.organ_query;
  c.mesher = {{"type", ToString(c.options.mesher)}};
  if (c.options.mesher == Mesher::kGrid) {
    Eigen::Vector3d lo = c.organ_stats.bbox_min, hi = c.organ_stats.bbox_max;
    for (const auto& t : c.tumours) {
      lo = lo.cwiseMin(t.mesh.V.colwise().minCoeff().transpose());
      hi = hi.cwiseMax(t.mesh.V.colwise().maxCoeff().transpose());
    }
    auto touches = [&](const geometry::SurfaceQuery& q, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
      return q.BoxTouchesSurface(a, b) || q.Inside(0.5 * (a + b));
    };
    try {
      c.grid = fem::BuildGridModel(lo, hi, c.options.spacing_mm, [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
        if (touches(organ_query, a, b)) return true;
        for (const auto& q : c.tumour_queries) {
          if (touches(*q, a, b)) return true;
        }
        return false;
      });
    } catch (const std::invalid_argument& e) {
      throw base::InputError(std::string("grid model: ") + e.what());
    }
    c.V = c.grid.V;
    c.T = c.grid.T;
    c.mesher["spacing_mm"] = c.options.spacing_mm;
    c.mesher["origin_mm"] = {c.grid.origin.x(), c.grid.origin.y(), c.grid.origin.z()};
    c.mesher["num_cells"] = {c.grid.num_cells.x(), c.grid.num_cells.y(), c.grid.num_cells.z()};
    c.mesher["kept_cells"] = c.grid.num_kept_cells();
  } else {
    const fs::path work = fs::temp_directory_path() / ("resectar-tetgen-" + std::to_string(::getpid()));
    TetgenMesh m;
    try {
      TriMesh coarse = c.organ.mesh;
      if (coarse.num_faces() > c.options.tetgen_surface_triangles) {
        coarse = geometry::RepairSurface(geometry::DecimateSurface(coarse, c.options.tetgen_surface_triangles),
                                         c.organ.source + " (decimated for TetGen)", c.options.repair, nullptr);
        c.mesher["surface_triangles"] = coarse.num_faces();
      }
      m = RunTetgen(coarse, c.organ.source, c.options.tetgen, work, c.progress.Sub(0.55, 0.75));
    } catch (...) {
      std::error_code ec;
      fs::remove_all(work, ec);
      throw;
    }
    std::error_code ec;
    fs::remove_all(work, ec);
    base::LogDebug() << m.log;
    c.V = m.V;
    c.T = m.T;
    c.mesher["radius_edge_ratio"] = c.options.tetgen.radius_edge_ratio;
    c.mesher["max_volume_mm3"] = c.options.tetgen.max_volume_mm3;
  }
}

// Each tet blends healthy and tumour material by its tumour fraction.
void AssignMaterials(PrepareContext& c) {
  // ---- 5. Materials: each tet blends healthy and tumour material by its tumour fraction.
  c.progress.Report(0.75, "materials");
  c.fraction = Eigen::VectorXd::Zero(c.T.rows());
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> tumour_boxes;
  for (const auto& t : c.tumours) {
    tumour_boxes.emplace_back(t.mesh.V.colwise().minCoeff().transpose(), t.mesh.V.colwise().maxCoeff().transpose());
  }
  // 20 sample points per tet: the barycentric lattice of order 3.
  std::vector<Eigen::Vector4d> lattice;
  for (int a = 0; a <= 3; ++a)
    for (int b = 0; a + b <= 3; ++b)
      for (int e = 0; a + b + e <= 3; ++e) lattice.emplace_back(a / 3.0, b / 3.0, e / 3.0, (3 - a - b - e) / 3.0);
  for (Eigen::Index t = 0; t < c.T.rows(); ++t) {
    Eigen::Vector3d lo = c.V.row(c.T(t, 0)).transpose(), hi = lo;
    for (int k = 1; k < 4; ++k) {
      lo = lo.cwiseMin(c.V.row(c.T(t, k)).transpose());
      hi = hi.cwiseMax(c.V.row(c.T(t, k)).transpose());
    }
    for (std::size_t i = 0; i < c.tumours.size(); ++i) {
      if ((hi.array() < tumour_boxes[i].first.array()).any() || (lo.array() > tumour_boxes[i].second.array()).any()) continue;
      int in = 0;
      for (const auto& w : lattice) {
        Eigen::Vector3d p = Eigen::Vector3d::Zero();
        for (int k = 0; k < 4; ++k) p += w[k] * c.V.row(c.T(t, k)).transpose();
        in += c.tumour_queries[i]->Inside(p);
      }
      c.fraction[t] = std::min(1.0, c.fraction[t] + static_cast<double>(in) / lattice.size());
    }
  }
  c.young = (1.0 - c.fraction.array()) * c.healthy.young_modulus_kpa + c.fraction.array() * c.tumour_material.young_modulus_kpa;
  c.poisson = (1.0 - c.fraction.array()) * c.healthy.poisson_ratio + c.fraction.array() * c.tumour_material.poisson_ratio;
  try {
    const fem::StvkModel check(c.V, c.T, c.young, c.poisson);  // validates the mesh as the registration will
  } catch (const std::invalid_argument& e) {
    throw base::InputError(std::string("the tetrahedral mesh is unusable: ") + e.what());
  }
  c.quality = fem::TetQuality(c.V, c.T);
  c.volumes = fem::TetSignedVolumes(c.V, c.T);
}

// Organ, tumour and margin vertices as combinations of FEM nodes.
void EmbedSurfaces(PrepareContext& c) {
  // ---- 6. Embeddings.
  c.progress.Report(0.85, "embedding the surfaces");
  c.trilinear = c.options.mesher == Mesher::kGrid;
  auto embed = [&](const TriMesh& m) {
    return c.trilinear ? fem::EmbedTrilinear(c.grid, m.V) : fem::EmbedBarycentric(c.V, c.T, m.V);
  };
  c.k = c.trilinear ? 8 : 4;
  c.organ_embedding = embed(c.organ.mesh);
  for (std::size_t i = 0; i < c.tumours.size(); ++i) {
    c.tumour_embeddings.push_back(embed(c.tumours[i].mesh));
    c.margin_embeddings.push_back(embed(c.margins[i]));
    c.extrapolated_tumour += static_cast<int>(c.tumour_embeddings.back().extrapolated.size());
    c.extrapolated_margin += static_cast<int>(c.margin_embeddings.back().extrapolated.size());
    c.tumours_json[i]["margin_vertices_extrapolated"] = c.margin_embeddings.back().extrapolated.size();
  }
  if (!c.organ_embedding.extrapolated.empty()) {
    c.result.warnings.push_back(std::to_string(c.organ_embedding.extrapolated.size()) +
                              " organ surface vertices lie outside the FEM and are extrapolated" +
                              (c.trilinear ? "" : " (the TetGen mesh follows the decimated surface)"));
  }
  if (c.extrapolated_tumour > 0) {
    c.result.warnings.push_back(std::to_string(c.extrapolated_tumour) +
                              " tumour surface vertices lie outside the FEM and are extrapolated");
  }
}

// model/, staged and swapped in complete.
void WritePackage(PrepareContext& c) {
  // ---- 7. The package, written beside the old one and swapped in when complete.
  c.progress.Report(0.92, "writing the model package");
  const fs::path final_dir = c.case_dir / "model";
  base::ResultTransaction tx("prepare");
  const fs::path tmp_dir = tx.Stage(final_dir);
  {
    const auto name = io::StructureFileName;
    io::WriteVtpWithData(tmp_dir / "organ.vtp", c.organ.mesh, c.space, EmbeddingData(c.organ_embedding, c.k));
    for (std::size_t i = 0; i < c.tumours.size(); ++i) {
      io::WriteVtpWithData(tmp_dir / name("tumour", i), c.tumours[i].mesh, c.space, EmbeddingData(c.tumour_embeddings[i], c.k));
      io::WriteVtpWithData(tmp_dir / name("margin", i), c.margins[i], c.space, EmbeddingData(c.margin_embeddings[i], c.k));
      c.tumours_json[i]["surface"] = name("tumour", i);
      c.tumours_json[i]["margin"] = name("margin", i);
    }
    io::TetMesh fem_mesh;
    fem_mesh.V = c.V;
    fem_mesh.T = c.T;
    fem_mesh.cell_data["young_modulus"] = c.young;
    fem_mesh.cell_data["poisson_ratio"] = c.poisson;
    fem_mesh.cell_data["tumour_fraction"] = c.fraction;
    fem_mesh.cell_data["region"] = (c.fraction.array() >= 0.5).cast<double>().matrix();
    fem_mesh.cell_data["quality"] = c.quality;
    io::WriteTetMesh(tmp_dir / "fem.vtu", fem_mesh);
    json model;
    model["schema_version"] = 1;
    model["units"] = "mm";
    model["space"] = io::SpaceName(c.space);
    model["organ_type"] = c.manifest.organ_type;
    model["materials"] = {
        {"healthy", {{"preset", c.healthy.name}, {"young_modulus_kpa", c.healthy.young_modulus_kpa},
                     {"poisson_ratio", c.healthy.poisson_ratio}, {"source", c.healthy.source}}},
        {"tumour", {{"preset", c.tumour_material.name}, {"young_modulus_kpa", c.tumour_material.young_modulus_kpa},
                    {"poisson_ratio", c.tumour_material.poisson_ratio}, {"source", c.tumour_material.source}}},
        {"blend", "per tet, by the fraction of its volume inside a tumour (20 samples)"}};
    model["mesher"] = c.mesher;
    model["fem"] = {{"file", "fem.vtu"}, {"nodes", c.V.rows()}, {"tets", c.T.rows()},
                    {"embedding", c.trilinear ? "trilinear" : "barycentric"},
                    {"embedding_point_data", {"embedding_nodes", "embedding_weights"}}};
    model["organ"] = {{"surface", "organ.vtp"}, {"source", c.organ.source},
                      {"volume_ml", Round(c.organ_stats.signed_volume / 1000.0, 4)},
                      {"size_mm", {Round(c.organ_stats.extent().x(), 3), Round(c.organ_stats.extent().y(), 3),
                                   Round(c.organ_stats.extent().z(), 3)}},
                      {"repairs", c.organ.repair.Actions()}};
    model["tumours"] = c.tumours_json;
    json inputs = json::array();
    for (const auto& in : c.result.inputs) inputs.push_back({{"path", in}, {"sha256", base::Sha256File(c.case_dir / in)}});
    model["inputs"] = inputs;
    base::WriteFileAtomic(tmp_dir / "model.json", model.dump(2) + "\n");
    c.progress.ThrowIfCancelled();
    tx.Commit();
  }
  for (const auto& e : fs::directory_iterator(final_dir)) {
    if (e.path().filename().string()[0] == '.') continue;
    c.result.outputs.push_back(fs::relative(e.path(), c.case_dir).generic_string());
  }
  std::sort(c.result.outputs.begin(), c.result.outputs.end());
}

// The report's figures.
void FillMetrics(PrepareContext& c) {
  // ---- 8. Metrics.
  std::vector<double> q(c.quality.data(), c.quality.data() + c.quality.size());
  auto& m = c.result.metrics;
  m["nodes"] = static_cast<int>(c.V.rows());
  m["tets"] = static_cast<int>(c.T.rows());
  m["tumours"] = static_cast<int>(c.tumours.size());
  m["quality_min"] = Round(c.quality.minCoeff(), 4);
  m["quality_median"] = Round(Median(q), 4);
  m["fem_volume_ml"] = Round(c.volumes.cwiseAbs().sum() / 1000.0, 4);
  m["organ_volume_ml"] = Round(c.organ_stats.signed_volume / 1000.0, 4);
  double tumour_ml = 0, margin_ml = 0;
  for (const auto& t : c.tumours_json) {
    tumour_ml += t["volume_ml"].get<double>();
    margin_ml += t["margin_volume_ml"].get<double>();
  }
  m["tumour_volume_ml"] = Round(tumour_ml, 4);
  m["margin_volume_ml"] = Round(margin_ml, 4);
  m["exophytic_tumours"] = static_cast<int>(std::count_if(c.tumours_json.begin(), c.tumours_json.end(),
                                                          [](const json& t) { return t["position"] == "exophytic"; }));
  m["organ_vertices_extrapolated"] = static_cast<int>(c.organ_embedding.extrapolated.size());
  m["tumour_vertices_extrapolated"] = c.extrapolated_tumour;
  m["margin_vertices_extrapolated"] = c.extrapolated_margin;
  int repairs = static_cast<int>(c.organ.repair.Actions().size());
  for (const auto& t : c.tumours) repairs += static_cast<int>(t.repair.Actions().size());
  m["repairs"] = repairs;
  for (const auto& [key, value] : c.timings.items()) m["time_" + key] = Round(value.get<double>(), 4);
}

}  // namespace

PrepareResult RunPrepare(const fs::path& case_dir, const PrepareOptions& options,
                         const base::Progress& progress) {
  base::CheckOptions(options, "prepare");
  PrepareResult result;
  PrepareContext c{case_dir, options, progress, result};
  c.manifest = io::LoadCase(case_dir);
  c.space = io::ParseSpace(c.manifest.preop_space);
  std::tie(c.healthy, c.tumour_material) = DefaultMaterialPresets().ForOrgan(c.manifest.organ_type);
  // Each step, timed for the report.
  for (const auto& [step, name] : {std::pair{ReadSegmentation, "read_s"}, std::pair{RepairStructures, "repair_s"},
                                   std::pair{PlaceTumoursAndMargins, "margins_s"}, std::pair{BuildFem, "mesh_s"},
                                   std::pair{AssignMaterials, "materials_s"}, std::pair{EmbedSurfaces, "embedding_s"},
                                   std::pair{WritePackage, "write_s"}}) {
    step(c);
    c.timings[name] = c.timer.Lap();
  }
  FillMetrics(c);
  result.ok = true;
  result.message = "model with " + std::to_string(c.T.rows()) + " tets (" + ToString(options.mesher) + "), " +
                   std::to_string(c.tumours.size()) + " tumour(s) with safe margins";
  progress.Report(1.0, "done");
  return result;
}

}  // namespace resectar::prep
