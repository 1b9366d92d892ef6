#include "core/io/describe.h"

#include "core/io/ports.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/report.h"
#include "core/geometry/tri_mesh.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/colmap_model.h"
#include "core/io/label_volume.h"
#include "core/io/mesh_io.h"
#include "core/io/parse_util.h"
#include "core/io/ply.h"
#include "core/io/point_cloud.h"
#include "core/io/tet_mesh_io.h"
#include "core/io/video.h"

namespace resectar::io {

using nlohmann::ordered_json;
namespace fs = std::filesystem;

namespace {

constexpr double kRadToDeg = 180.0 / 3.14159265358979323846;

double Round(double v, int digits = 3) {
  const double s = std::pow(10.0, digits);
  return std::round(v * s) / s;
}

ordered_json Vec3(const Eigen::Vector3d& v, int digits = 3) {
  return ordered_json::array({Round(v[0], digits), Round(v[1], digits), Round(v[2], digits)});
}

void AddBounds(ordered_json& d, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  d["bounds_min_mm"] = Vec3(lo);
  d["bounds_max_mm"] = Vec3(hi);
  d["size_mm"] = Vec3(hi - lo);
}

Description DescribeSurface(const fs::path& path) {
  const MeshFile f = ReadMesh(path);
  const geometry::MeshStats s = geometry::AnalyzeMesh(f.mesh);
  Description d;
  d.kind = "surface mesh";
  auto& j = d.details;
  j["format"] = f.format;
  j["space"] = SpaceName(f.declared_space);
  j["vertices"] = s.num_vertices;
  j["triangles"] = s.num_faces;
  AddBounds(j, s.bbox_min, s.bbox_max);
  j["closed"] = s.closed;
  j["manifold"] = s.manifold;
  j["consistently_oriented"] = s.oriented;
  j["components"] = s.num_components;
  j["boundary_edges"] = s.num_boundary_edges;
  j["nonmanifold_edges"] = s.num_nonmanifold_edges;
  j["degenerate_triangles"] = s.num_degenerate_faces;
  j["area_mm2"] = Round(s.area, 1);
  if (s.closed && s.oriented) j["volume_ml"] = Round(std::abs(s.signed_volume) / 1000.0, 3);
  for (const auto& n : f.notes) d.warnings.push_back(n);
  if (!s.closed) {
    d.warnings.push_back("surface is not closed (" + std::to_string(s.num_boundary_edges) +
                         " boundary edges, " + std::to_string(s.num_nonmanifold_edges) +
                         " non-manifold edges): `prepare` must repair it");
  }
  if (s.manifold && !s.oriented) {
    d.warnings.push_back(std::to_string(s.num_misoriented_edges) +
                         " edges join triangles of opposite orientation");
  }
  if (s.closed && s.oriented && s.signed_volume < 0) {
    d.warnings.push_back("triangles face inwards (negative volume)");
  }
  if (s.num_components > 1) {
    d.warnings.push_back(std::to_string(s.num_components) + " separate pieces (largest has " +
                         std::to_string(s.component_faces.front()) + " triangles)");
  }
  if (s.num_degenerate_faces > 0) {
    d.warnings.push_back(std::to_string(s.num_degenerate_faces) + " degenerate triangles");
  }
  const std::string units = geometry::UnitsHint(s.extent().maxCoeff());
  if (!units.empty()) d.warnings.push_back(units);
  if (f.declared_space == Space::kUnknown) {
    d.warnings.push_back("the file does not say whether it is in RAS or LPS; set preop.space in "
                         "case.json");
  }
  return d;
}

Description DescribeCloud(const fs::path& path) {
  const PointCloud c = ReadPointCloud(path);
  Description d;
  d.kind = "point cloud";
  auto& j = d.details;
  j["points"] = c.size();
  j["normals"] = c.has_normals();
  j["colours"] = c.has_colors();
  AddBounds(j, c.points.colwise().minCoeff().transpose(), c.points.colwise().maxCoeff().transpose());
  return d;
}

Description DescribeVolume(const fs::path& path) {
  const LabelVolume v = ReadLabelVolume(path);
  Description d;
  d.kind = "label volume";
  auto& j = d.details;
  j["format"] = v.format;
  j["space"] = SpaceName(v.space);
  j["voxels"] = ordered_json::array({v.size[0], v.size[1], v.size[2]});
  j["spacing_mm"] = Vec3(v.spacing, 4);
  j["origin_mm"] = Vec3(v.origin);
  ordered_json dir = ordered_json::array();
  for (int a = 0; a < 3; ++a) dir.push_back(Vec3(v.direction.col(a), 5));
  j["direction_axes"] = dir;
  // Bounds of the voxel centres in world coordinates.
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d ijk((c & 1) ? v.size[0] - 1 : 0, (c & 2) ? v.size[1] - 1 : 0,
                              (c & 4) ? v.size[2] - 1 : 0);
    const Eigen::Vector3d w = v.WorldFromIndex(ijk);
    lo = lo.cwiseMin(w);
    hi = hi.cwiseMax(w);
  }
  AddBounds(j, lo, hi);
  const double voxel_ml = v.spacing.prod() / 1000.0;
  ordered_json labels = ordered_json::object();
  for (const auto& [label, count] : v.LabelCounts()) {
    labels[std::to_string(label)] = {{"voxels", count}, {"volume_ml", Round(count * voxel_ml, 3)}};
  }
  j["labels"] = labels;
  if (v.LabelCounts().size() > 256) {
    d.warnings.push_back("more than 256 distinct values: this may be an intensity image, not labels");
  }
  const std::string units = geometry::UnitsHint((hi - lo).maxCoeff());
  if (!units.empty()) d.warnings.push_back(units);
  return d;
}

Description DescribeTets(const fs::path& path) {
  const TetMeshFile f = ReadTetMesh(path);
  const Eigen::VectorXd vol = SignedVolumes(f.mesh);
  Description d;
  d.kind = "tetrahedral mesh";
  auto& j = d.details;
  j["format"] = f.format;
  j["nodes"] = f.mesh.V.rows();
  j["tetrahedra"] = f.mesh.T.rows();
  AddBounds(j, f.mesh.V.colwise().minCoeff().transpose(), f.mesh.V.colwise().maxCoeff().transpose());
  const int inverted = static_cast<int>((vol.array() < 0).count());
  const int flat = static_cast<int>((vol.array() == 0).count());
  j["volume_ml"] = Round(vol.cwiseAbs().sum() / 1000.0, 3);
  j["tet_volume_min_mm3"] = Round(vol.cwiseAbs().minCoeff(), 6);
  j["tet_volume_max_mm3"] = Round(vol.cwiseAbs().maxCoeff(), 6);
  j["negatively_oriented_tets"] = inverted;
  j["zero_volume_tets"] = flat;
  ordered_json pd = ordered_json::array(), cd = ordered_json::array();
  for (const auto& [name, m] : f.mesh.point_data) pd.push_back(name);
  for (const auto& [name, m] : f.mesh.cell_data) cd.push_back(name);
  j["point_data"] = pd;
  j["cell_data"] = cd;
  for (const auto& n : f.notes) d.warnings.push_back(n);
  if (inverted > 0 && inverted < f.mesh.T.rows()) {
    d.warnings.push_back(std::to_string(inverted) + " tetrahedra have the opposite orientation "
                         "of the rest (inverted or mixed ordering)");
  }
  if (flat > 0) d.warnings.push_back(std::to_string(flat) + " tetrahedra have zero volume");
  const auto extent = (f.mesh.V.colwise().maxCoeff() - f.mesh.V.colwise().minCoeff()).maxCoeff();
  const std::string units = geometry::UnitsHint(extent, /*whole_organ=*/true);
  if (!units.empty()) d.warnings.push_back(units);
  return d;
}

ordered_json CameraJson(const CameraIntrinsics& c) {
  ordered_json j;
  j["image_size_px"] = ordered_json::array({c.width, c.height});
  j["focal_px"] = ordered_json::array({Round(c.fx()), Round(c.fy())});
  j["principal_point_px"] = ordered_json::array({Round(c.cx()), Round(c.cy())});
  j["fov_deg"] = ordered_json::array({Round(c.HorizontalFov() * kRadToDeg, 2),
                                      Round(c.VerticalFov() * kRadToDeg, 2)});
  ordered_json dist = ordered_json::array();
  for (Eigen::Index i = 0; i < c.distortion.size(); ++i) dist.push_back(Round(c.distortion[i], 6));
  j["distortion"] = dist;
  return j;
}

Description DescribeCalibration(const fs::path& path) {
  const Calibration c = ReadCalibration(path);
  Description d;
  d.kind = c.is_stereo() ? "stereo camera calibration" : "camera calibration";
  d.details["left"] = CameraJson(c.left);
  if (c.is_stereo()) {
    d.details["right"] = CameraJson(*c.right);
    d.details["baseline_mm"] = Round(c.stereo->baseline_mm(), 3);
  }
  const double cx_off = std::abs(c.left.cx() - (c.left.width - 1) / 2.0) / c.left.width;
  if (cx_off > 0.25) d.warnings.push_back("principal point is far from the image centre");
  return d;
}

Description DescribeColmap(const fs::path& folder) {
  const ColmapModel m = ReadColmapModel(folder);
  Description d;
  d.kind = "COLMAP sparse model";
  auto& j = d.details;
  j["format"] = m.format;
  j["cameras"] = m.cameras.size();
  ordered_json models = ordered_json::array();
  for (const auto& [id, c] : m.cameras) models.push_back(c.model);
  j["camera_models"] = models;
  j["images"] = m.images.size();
  j["points3D"] = m.points.size();
  double track = 0, err = 0;
  std::vector<double> errors;
  for (const auto& [id, p] : m.points) {
    track += p.track.size();
    errors.push_back(p.error);
  }
  if (!m.points.empty()) {
    j["mean_track_length"] = Round(track / m.points.size(), 2);
    for (double e : errors) err += e;
    j["mean_reprojection_error_px"] = Round(err / errors.size(), 3);
  }
  return d;
}

Description DescribeVideo(const fs::path& path) {
  VideoReader r = VideoReader::OpenFile(path);
  const VideoInfo& i = r.info();
  Description d;
  d.kind = "video";
  d.details["size_px"] = ordered_json::array({i.width, i.height});
  d.details["fps"] = Round(i.fps, 3);
  d.details["frames"] = i.frame_count;
  d.details["duration_s"] = Round(i.duration_s(), 2);
  d.details["codec"] = i.codec;
  return d;
}

Description DescribeReport(const fs::path& path) {
  nlohmann::json j = nlohmann::json::parse(base::ReadFileBytes(path, 64u << 20), nullptr, false);
  if (j.is_discarded()) throw base::FormatError(path.string(), "not valid JSON");
  const base::Report r = base::Report::FromJson(j, path.string());
  Description d;
  d.kind = "report";
  d.details["command"] = r.command;
  d.details["status"] = r.status;
  d.details["message"] = r.message;
  d.details["elapsed_s"] = r.elapsed_s;
  d.details["version"] = r.version;
  d.details["metrics"] = r.metrics;
  return d;
}

// One line per part of a case: what it is and its key numbers.
std::string Summary(const Description& d) {
  std::ostringstream o;
  o << d.kind;
  int shown = 0;
  for (const auto& [key, value] : d.details.items()) {
    if (value.is_object() || (value.is_array() && value.size() > 3) || key == "format") continue;
    if (shown++ == 4) break;
    o << (shown == 1 ? ": " : ", ") << key << " " << value.dump();
  }
  return o.str();
}

Description DescribeCase(const fs::path& dir) {
  Description d;
  d.kind = "case";
  const CaseManifest m = LoadCase(dir);  // structural errors are the case's one-line reason
  auto& j = d.details;
  j["name"] = m.name;
  j["schema_version"] = m.schema_version;
  j["organ_type"] = m.organ_type;
  j["tumours"] = m.tumours.size();
  ordered_json parts = ordered_json::object();
  for (const auto& [field, rel] : m.ReferencedPaths()) {
    const fs::path p = dir / rel;
    std::error_code ec;
    if (!fs::exists(p, ec)) {
      // A phantom committed without its bulky parts (the bundled sample): its videos and ground
      // truth are regenerated from phantom.json (by `demo`), so their absence is not an error.
      const bool regenerable = fs::exists(dir / "phantom.json", ec) &&
                               (field.rfind("video.", 0) == 0 || field == "ground_truth");
      if (regenerable) {
        d.warnings.push_back(field + ": " + rel + " is not here yet (regenerated from phantom.json by demo)");
        parts[field] = {{"path", rel}, {"status", "regenerable"}};
        continue;
      }
      d.errors.push_back(field + ": " + rel + " is missing");
      parts[field] = {{"path", rel}, {"status", "missing"}};
      continue;
    }
    if (field == "ports") {
      // Checked by its schema like every other file (a truncated ports.json once passed).
      try {
        const PortsFile ports = ReadPorts(p);
        parts[field] = {{"path", rel},
                        {"status", "ok"},
                        {"summary", std::to_string(ports.ports.size()) + " port(s) at exploration frame " +
                                        std::to_string(ports.frame)}};
      } catch (const base::Error& e) {
        d.errors.push_back(field + ": " + e.what());
        parts[field] = {{"path", rel}, {"status", "invalid"}, {"problem", e.what()}};
      }
      continue;
    }
    if (fs::is_directory(p, ec)) {
      parts[field] = {{"path", rel}, {"status", "present"}};
      continue;
    }
    try {
      Description part = Describe(p);
      if (field == "preop.organ" && part.details.contains("size_mm")) {
        double extent = 0;
        for (const auto& v : part.details["size_mm"]) extent = std::max(extent, v.get<double>());
        const std::string units = geometry::UnitsHint(extent, /*whole_organ=*/true);
        if (!units.empty() && geometry::UnitsHint(extent).empty()) part.warnings.push_back(units);
      }
      parts[field] = {{"path", rel}, {"status", "ok"}, {"summary", Summary(part)}};
      for (const auto& w : part.warnings) d.warnings.push_back(rel + ": " + w);
    } catch (const base::Error& e) {
      d.errors.push_back(field + ": " + e.what());
      parts[field] = {{"path", rel}, {"status", "invalid"}, {"problem", e.what()}};
    }
  }
  j["files"] = parts;
  // Results of the stages, at their conventional places (DESIGN.md §3).
  static const std::pair<const char*, const char*> kStages[] = {
      {"model", "model/model.json"},          {"keyframes", "keyframes/keyframes.json"},
      {"sfm", "sfm"},                         {"dense cloud", "cloud/dense.ply"},
      {"contours", "annotations/contours.json"}, {"registration", "registration/result.json"},
      {"tracking", "tracking/poses.csv"},     {"overlay", "overlay"}};
  ordered_json stages = ordered_json::object();
  for (const auto& [name, rel] : kStages) {
    std::error_code ec;
    stages[name] = fs::exists(dir / rel, ec) ? "present" : "not yet";
  }
  j["stage_results"] = stages;
  ordered_json reports = ordered_json::array();
  std::error_code ec;
  if (fs::is_directory(dir / "reports", ec)) {
    for (const auto& e : fs::directory_iterator(dir / "reports", ec)) {
      if (e.path().extension() == ".json") reports.push_back(e.path().filename().string());
    }
  }
  j["reports"] = reports;
  return d;
}

}  // namespace

Description Describe(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw base::IoError(path.string(), "not found");
  Description d;
  if (fs::is_directory(path, ec)) {
    if (IsCaseFolder(path)) {
      d = DescribeCase(path);
    } else if (fs::exists(path / "cameras.bin", ec) || fs::exists(path / "cameras.txt", ec)) {
      d = DescribeColmap(path);
    } else {
      throw base::InputError(path.string() + ": a folder that is neither a case (no case.json) "
                             "nor a COLMAP model (no cameras.bin/.txt)");
    }
  } else {
    const std::string ext = base::LowerExtension(path);
    const std::string stem = path.stem().string();
    if ((ext == "bin" || ext == "txt") &&
        (stem == "cameras" || stem == "images" || stem == "points3D")) {
      d = DescribeColmap(path.parent_path().empty() ? fs::path(".") : path.parent_path());
    } else if (path.filename() == "case.json") {
      d = DescribeCase(path.parent_path().empty() ? fs::path(".") : path.parent_path());
    } else if (ext == "ply") {
      // A PLY with faces is a surface, without faces a point cloud.
      const std::string bytes = base::ReadFileBytes(path);
      if (bytes.empty()) throw base::FormatError(path.string(), "file is empty");
      const PlyData ply = ParsePly(bytes, path.string());
      d = ply.faces.rows() > 0 ? DescribeSurface(path) : DescribeCloud(path);
    } else if (IsMeshExtension(ext)) {
      d = DescribeSurface(path);
    } else if (IsLabelVolumeExtension(ext)) {
      d = DescribeVolume(path);
    } else if (IsTetMeshExtension(ext)) {
      d = DescribeTets(path);
    } else if (ext == "yml" || ext == "yaml" || ext == "xml") {
      d = DescribeCalibration(path);
    } else if (IsVideoExtension(ext)) {
      d = DescribeVideo(path);
    } else if (ext == "json") {
      d = DescribeReport(path);
    } else {
      throw base::InputError(path.string() + ": unknown file type '." + ext + "'");
    }
  }
  d.path = path.string();
  return d;
}

ordered_json Description::ToJson() const {
  ordered_json j;
  j["path"] = path;
  j["kind"] = kind;
  j["ok"] = ok();
  j["details"] = details;
  j["warnings"] = warnings;
  j["errors"] = errors;
  return j;
}

namespace {
void PrintValue(std::ostringstream& o, const std::string& key, const ordered_json& v, int indent) {
  const std::string pad(indent, ' ');
  if (v.is_object() && !v.empty()) {
    o << pad << key << ":\n";
    for (const auto& [k, child] : v.items()) PrintValue(o, k, child, indent + 2);
  } else if (v.is_string()) {
    o << pad << key << ": " << v.get<std::string>() << "\n";
  } else {
    o << pad << key << ": " << v.dump() << "\n";
  }
}
}  // namespace

std::string Description::ToText() const {
  std::ostringstream o;
  o << path << ": " << kind << "\n";
  for (const auto& [k, v] : details.items()) PrintValue(o, k, v, 2);
  for (const auto& w : warnings) o << "  warning: " << w << "\n";
  for (const auto& e : errors) o << "  error: " << e << "\n";
  return o.str();
}

}  // namespace resectar::io
