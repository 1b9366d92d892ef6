#include "core/pipeline/new_case.h"

#include <map>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/staged_dir.h"
#include "core/geometry/tri_mesh.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/io/label_volume.h"
#include "core/io/mesh_io.h"
#include "core/io/ports.h"
#include "core/io/video.h"
#include "core/pipeline/stages.h"

namespace resectar::pipeline {

namespace fs = std::filesystem;
using nlohmann::json;

void NewCaseOptions::Declare(base::OptionSet& set) {
  set.Path("out", out, "new or empty folder for the case", true);
  set.Path("organ", organ, "the organ's surface (stl, obj, ply, vtp, vtk) [mm]");
  set.PathList("tumour", tumours, "a tumour's surface (repeat for each tumour) [mm]");
  set.Path("label-volume", label_volume, "a label volume (nii, nii.gz, nrrd, mha) instead of surfaces");
  set.String("labels", labels, "the label volume's roles: organ=1,tumour=2,tumour=3,other=4");
  set.String("space", space, "the frame of the pre-operative files: RAS or LPS (empty: as the files declare)");
  set.Path("calibration", calibration, "the laparoscope's calibration (OpenCV yml/xml)", true);
  set.Path("exploration", exploration, "the exploration video", true);
  set.Path("exploration-right", exploration_right, "the exploration video's right eye, a separate file (stereo)");
  set.Path("live", live, "the live video (or --camera)");
  set.Path("live-right", live_right, "the live video's right eye, a separate file (stereo)");
  set.Int("camera", camera, "", "live camera device /dev/videoN instead of --live (-1: none)", {-1, 255});
  set.Path("ports", ports, "ports.json: the incision ports measured in the laparoscope frame");
  set.String("name", name, "the case's name (default: the folder's name)");
  set.String("organ-type", organ_type, "material preset of the organ (kidney, liver, uterus, ...)");
  set.Double("margin", margin_mm, "mm", "safe margin of every tumour", {0, 30});
  set.Flag("link", link, "link the files into the case instead of copying them");
  set.Flag("no-units-check", no_units_check, "accept surfaces whose size does not look like mm");
}

bool NewCaseOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!out.empty(), "--out is required");
  RESECTAR_CHECK_OPTION_MSG(organ.empty() != label_volume.empty(), "give the organ as --organ FILE or --label-volume FILE (one of them)");
  RESECTAR_CHECK_OPTION_MSG(label_volume.empty() || tumours.empty(), "--tumour goes with --organ; a label volume names its tumours in --labels");
  RESECTAR_CHECK_OPTION_MSG(label_volume.empty() == labels.empty(), "--labels goes with --label-volume (and is needed with it)");
  RESECTAR_CHECK_OPTION_MSG(space.empty() || space == "RAS" || space == "LPS", "--space must be RAS or LPS");
  RESECTAR_CHECK_OPTION_MSG(live.empty() || camera < 0, "give the live video as --live FILE or --camera N, not both");
  RESECTAR_CHECK_OPTION_MSG(!live.empty() || camera >= 0, "a live video is needed: --live FILE or --camera N");
  RESECTAR_CHECK_OPTION_MSG(live_right.empty() || !live.empty(), "--live-right goes with --live FILE (a camera device is one eye)");
  RESECTAR_CHECK_OPTION_MSG(margin_mm >= 0 && margin_mm <= 30, "--margin must be in [0, 30] mm");
  return true;
}

std::map<int, std::string> ParseLabelRoles(const std::string& text) {
  std::map<int, std::string> roles;
  std::stringstream ss(text);
  for (std::string entry; std::getline(ss, entry, ',');) {
    if (entry.empty()) continue;
    const auto eq = entry.find('=');
    const std::string role = entry.substr(0, eq);
    if (eq == std::string::npos || (role != "organ" && role != "tumour" && role != "other")) {
      throw base::InputError("--labels: \"" + entry + "\" is not ROLE=VALUE with ROLE organ, tumour or other");
    }
    int value = 0;
    try {
      std::size_t used = 0;
      value = std::stoi(entry.substr(eq + 1), &used);
      if (used != entry.size() - eq - 1) throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      throw base::InputError("--labels: \"" + entry + "\": the label value must be a whole number");
    }
    if (value == 0) throw base::InputError("--labels: \"" + entry + "\": 0 is the background");
    if (roles.count(value)) throw base::InputError("--labels: label " + std::to_string(value) + " is given twice");
    roles[value] = role;
  }
  int organs = 0, tumours = 0;
  for (const auto& [v, r] : roles) organs += r == "organ", tumours += r == "tumour";
  if (organs != 1) throw base::InputError("--labels: exactly one label must be the organ (organ=N)");
  if (tumours == 0) throw base::InputError("--labels: no tumour label (tumour=N)");
  return roles;
}

namespace {

std::string Num(double v) {
  std::ostringstream s;
  s.precision(4);
  s << v;
  return s.str();
}

// The extension kept in the case's copy (".nii.gz" whole).
std::string KeptExtension(const fs::path& p) { return "." + base::LowerExtension(p); }

io::Space CheckSpace(io::Space declared, const std::string& wanted, const std::string& file) {
  if (wanted.empty()) return declared;
  const io::Space w = io::ParseSpace(wanted);
  if (declared != io::Space::kUnknown && declared != w) {
    throw base::InputError(file + ": declares the " + std::string(io::SpaceName(declared)) + " frame, but --space says " + wanted +
                           "; give the space the file is in");
  }
  return w;
}

struct Planned {
  fs::path source;  // absolute
  std::string rel;  // case-relative target
};

}  // namespace

StageResult RunNewCase(const NewCaseOptions& options, const base::ProgressCallback& progress,
                       const base::CancellationToken& cancel) {
  StageSpec spec{"new-case", {}, {}};
  spec.needs_case = false;
  return RunDeclaredStage(spec, options, options.out, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    std::error_code ec;
    const fs::path out = c.dir;
    if (fs::exists(out, ec) && (!fs::is_directory(out, ec) || !fs::is_empty(out, ec))) {
      throw base::InputError(out.string() + ": exists and is not an empty folder; a new case is written only into a new or empty one");
    }
    StageOutcome result;
    io::CaseManifest m;
    m.name = options.name.empty() ? out.filename().string() : options.name;
    m.organ_type = options.organ_type;
    std::vector<Planned> files;
    auto source = [&](const std::string& path, const char* what) {
      const fs::path abs = fs::absolute(path).lexically_normal();
      if (!fs::exists(abs, ec)) throw base::IoError(abs.string(), std::string("the ") + what + " is not found");
      if (!fs::is_regular_file(abs, ec)) throw base::InputError(abs.string() + ": the " + what + " is not a file");
      return abs;
    };
    io::Space space = io::Space::kUnknown;
    json inputs = json::object();

    // ---- The pre-operative model.
    p.Report(0.0, "reading the pre-operative model");
    if (!options.organ.empty()) {
      const fs::path organ = source(options.organ, "organ surface");
      const io::MeshFile mesh = io::ReadMesh(organ);
      const double extent = mesh.mesh.V.size() ? (mesh.mesh.V.colwise().maxCoeff() - mesh.mesh.V.colwise().minCoeff()).maxCoeff() : 0.0;
      const std::string units = geometry::UnitsHint(extent, /*whole_organ=*/true);
      if (!units.empty() && !options.no_units_check) {
        throw base::InputError(organ.string() + ": the organ is " + Num(extent) + " across: " + units +
                               "; convert it to mm, or give --no-units-check");
      }
      space = CheckSpace(mesh.declared_space, options.space, organ.string());
      for (const auto& w : io::Describe(organ).warnings) result.warnings.push_back(organ.filename().string() + ": " + w);
      m.organ = "preop/organ" + KeptExtension(organ);
      files.push_back({organ, m.organ});
      inputs["organ"] = {{"vertices", mesh.mesh.V.rows()}, {"faces", mesh.mesh.F.rows()}, {"extent_mm", extent}};
      for (std::size_t i = 0; i < options.tumours.size(); ++i) {
        const fs::path t = source(options.tumours[i], "tumour surface");
        const io::MeshFile tm = io::ReadMesh(t);
        const double te = (tm.mesh.V.colwise().maxCoeff() - tm.mesh.V.colwise().minCoeff()).maxCoeff();
        const std::string tu = geometry::UnitsHint(te);
        if ((!tu.empty() || te > extent) && !options.no_units_check) {
          throw base::InputError(t.string() + ": the tumour is " + Num(te) + " across" +
                                 (tu.empty() ? ", larger than the organ (" + Num(extent) + ")" : ": " + tu) +
                                 "; are both in mm? (--no-units-check accepts it)");
        }
        const io::Space ts = CheckSpace(tm.declared_space, options.space, t.string());
        if (space != io::Space::kUnknown && ts != io::Space::kUnknown && ts != space) {
          throw base::InputError(t.string() + ": declares the " + std::string(io::SpaceName(ts)) + " frame, the organ " + io::SpaceName(space));
        }
        for (const auto& w : io::Describe(t).warnings) result.warnings.push_back(t.filename().string() + ": " + w);
        io::TumourEntry e;
        e.name = "T" + std::to_string(i + 1);
        e.surface = "preop/" + io::StructureFileName("tumour", i);
        e.surface = e.surface.substr(0, e.surface.size() - 4) + KeptExtension(t);  // tumour_01.<ext>
        e.margin_mm = options.margin_mm;
        m.tumours.push_back(e);
        files.push_back({t, e.surface});
      }
      if (options.tumours.empty()) result.warnings.push_back("no tumour given (--tumour FILE): there is nothing to guide to");
    } else {
      const fs::path volume = source(options.label_volume, "label volume");
      const std::map<int, std::string> roles = ParseLabelRoles(options.labels);
      const io::LabelVolume v = io::ReadLabelVolume(volume);
      const auto counts = v.LabelCounts();
      for (const auto& [value, role] : roles) {
        if (!counts.count(value) || counts.at(value) == 0) {
          throw base::InputError(volume.string() + ": has no voxel of label " + std::to_string(value) + " (the " + role +
                                 " of --labels)");
        }
      }
      const Eigen::Vector3d extent = v.spacing.cwiseProduct(v.size.cast<double>());
      const std::string units = geometry::UnitsHint(extent.maxCoeff(), /*whole_organ=*/true);
      if (!units.empty() && !options.no_units_check) {
        throw base::InputError(volume.string() + ": the volume is " + Num(extent.maxCoeff()) + " across: " + units +
                               "; is its spacing in mm? (--no-units-check accepts it)");
      }
      space = CheckSpace(v.space, options.space, volume.string());
      m.label_volume = "preop/labels" + KeptExtension(volume);
      int t = 0;
      for (const auto& [value, role] : roles) {
        io::LabelEntry e;
        e.role = role;
        e.name = role == "organ" ? options.organ_type : role == "tumour" ? "T" + std::to_string(++t) : "label " + std::to_string(value);
        m.labels[value] = e;
        if (role == "tumour") {
          io::TumourEntry te;
          te.name = e.name;
          te.margin_mm = options.margin_mm;
          m.tumours.push_back(te);
        }
      }
      files.push_back({volume, m.label_volume});
      inputs["label_volume"] = {{"size", {v.size.x(), v.size.y(), v.size.z()}}, {"extent_mm", extent.maxCoeff()}};
    }
    m.preop_space = space == io::Space::kUnknown ? "" : io::SpaceName(space);
    p.ThrowIfCancelled();

    // ---- Calibration and videos.
    p.Report(0.3, "checking the calibration and the videos");
    const fs::path calibration = source(options.calibration, "calibration");
    const io::Calibration cal = io::ReadCalibration(calibration);
    m.calibration = "calibration/camera" + KeptExtension(calibration);
    files.push_back({calibration, m.calibration});
    const int cw = cal.left.width, ch = cal.left.height;
    auto check_video = [&](const std::string& path, const char* what, const std::string& rel) {
      const fs::path video = source(path, what);
      const io::VideoInfo info = io::VideoReader::OpenFile(video).info();
      const bool same = info.width == cw && info.height == ch;
      const bool side_by_side = cal.is_stereo() && info.width == 2 * cw && info.height == ch;
      if (!same && !side_by_side) {
        throw base::InputError(video.string() + ": the " + what + " is " + std::to_string(info.width) + "×" +
                               std::to_string(info.height) + " px, the calibration " + calibration.filename().string() +
                               " is for " + std::to_string(cw) + "×" + std::to_string(ch) +
                               " px; the calibration must be of this camera at this resolution");
      }
      if (info.frame_count > 0 && info.frame_count < 30) {
        result.warnings.push_back(video.filename().string() + ": only " + std::to_string(info.frame_count) + " frames");
      }
      files.push_back({video, rel + KeptExtension(video)});
      return std::make_pair(rel + KeptExtension(video), info);
    };
    // A right eye in its own file: a stereo calibration, the left's size, and a left that is one eye.
    auto check_right = [&](const std::string& path, const char* what, const std::string& rel, const io::VideoInfo& left,
                           const std::string& left_path) {
      const fs::path video = source(path, what);
      if (!cal.is_stereo())
        throw base::InputError(video.string() + ": a right-eye video needs a stereo calibration; " +
                               calibration.filename().string() + " has one eye");
      if (left.width != cw)
        throw base::InputError(video.string() + ": " + left_path + " is side by side (both eyes), so there is no separate right eye");
      const io::VideoInfo info = io::VideoReader::OpenFile(video).info();
      if (info.width != left.width || info.height != left.height)
        throw base::InputError(video.string() + ": the " + what + " is " + std::to_string(info.width) + "×" +
                               std::to_string(info.height) + " px, the left eye's " + left_path + " " +
                               std::to_string(left.width) + "×" + std::to_string(left.height) + " px");
      if (info.frame_count > 0 && left.frame_count > 0 && info.frame_count != left.frame_count)
        result.warnings.push_back(video.filename().string() + ": " + std::to_string(info.frame_count) + " frames, the left eye " +
                                  std::to_string(left.frame_count) + ": the eyes are paired by frame number, so check they start together");
      files.push_back({video, rel + KeptExtension(video)});
      return rel + KeptExtension(video);
    };
    const auto [exploration_rel, exploration] = check_video(options.exploration, "exploration video", "video/exploration");
    m.exploration_video = exploration_rel;
    if (!options.exploration_right.empty())
      m.exploration_video_right = check_right(options.exploration_right, "exploration video's right eye", "video/exploration_right",
                                              exploration, options.exploration);
    inputs["exploration"] = {{"size_px", {exploration.width, exploration.height}}, {"fps", exploration.fps},
                             {"frames", exploration.frame_count}};
    if (!options.live.empty()) {
      const auto [live_rel, live] = check_video(options.live, "live video", "video/live");
      m.live_video = live_rel;
      inputs["live"] = {{"size_px", {live.width, live.height}}, {"fps", live.fps}, {"frames", live.frame_count}};
      if (!options.live_right.empty())
        m.live_video_right = check_right(options.live_right, "live video's right eye", "video/live_right", live, options.live);
    } else {
      m.extra["live_camera"] = options.camera;  // track --camera N
      inputs["live"] = {{"camera", options.camera}};
      if (!fs::exists("/dev/video" + std::to_string(options.camera), ec)) {
        result.warnings.push_back("/dev/video" + std::to_string(options.camera) + " is not present now; track --camera needs it");
      }
    }
    if (!options.ports.empty()) {
      const fs::path ports = source(options.ports, "ports file");
      const io::PortsFile pf = io::ReadPorts(ports);
      if (exploration.frame_count > 0 && pf.frame >= exploration.frame_count) {
        throw base::InputError(ports.string() + ": its frame " + std::to_string(pf.frame) + " is past the exploration video's " +
                               std::to_string(exploration.frame_count) + " frames");
      }
      m.ports = "ports.json";
      files.push_back({ports, m.ports});
    }
    p.ThrowIfCancelled();

    // ---- Written beside `out`, moved in complete.
    p.Report(0.5, options.link ? "linking the files" : "copying the files");
    const fs::path parent = out.parent_path();
    fs::create_directories(parent, ec);
    if (ec) throw base::IoError(parent.string(), "cannot create: " + ec.message());
    base::ResultTransaction tx("new-case");
    const fs::path stage = tx.Stage(out);
    for (std::size_t i = 0; i < files.size(); ++i) {
      const fs::path target = stage / files[i].rel;
      fs::create_directories(target.parent_path(), ec);
      if (options.link) {
        fs::create_symlink(files[i].source, target, ec);
      } else {
        fs::copy_file(files[i].source, target, ec);
      }
      if (ec) throw base::IoError(target.string(), std::string("cannot ") + (options.link ? "link" : "copy") + " " +
                                                      files[i].source.string() + ": " + ec.message());
      result.outputs.push_back(files[i].rel);
      p.Report(0.5 + 0.4 * (i + 1) / files.size(), files[i].rel);
      p.ThrowIfCancelled();
    }
    io::SaveCase(stage, m);
    const io::Description d = io::Describe(stage);
    if (!d.ok()) throw base::InputError("the new case does not check out: " + d.errors.front());
    for (const auto& w : d.warnings) result.warnings.push_back(w);
    tx.Commit();
    result.outputs.push_back("case.json");
    result.metrics = {{"tumours", m.tumours.size()}, {"linked", options.link}, {"files", files.size()}, {"inputs", inputs}};
    result.message = "new case with " + std::to_string(m.tumours.size()) + " tumour(s)";
    result.summary = {out.string() + ": " + std::to_string(files.size()) + " files " + (options.link ? "linked" : "copied") +
                          ", " + std::to_string(m.tumours.size()) + " tumour(s), exploration " +
                          std::to_string(exploration.width) + "×" + std::to_string(exploration.height) + " px, " +
                          std::to_string(exploration.frame_count) + " frames",
                      "next: resectar prepare --case " + out.string()};
    return result;
  });
}

}  // namespace resectar::pipeline
