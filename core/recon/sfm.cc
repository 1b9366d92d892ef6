#include "core/recon/sfm.h"

#include <cstdlib>
#include <sstream>

#include "core/base/error.h"
#include "core/base/options.h"
#include "core/base/process.h"
#include "core/recon/keyframes.h"

namespace resectar::recon {

namespace fs = std::filesystem;

bool SfmOptions::Check() const {
  RESECTAR_CHECK_OPTION(timeout_s > 0);
  RESECTAR_CHECK_OPTION(max_image_size >= 320 && max_num_features >= 500);
  RESECTAR_CHECK_OPTION(exhaustive_up_to >= 2 && threads >= 1);
  RESECTAR_CHECK_OPTION(peak_threshold > 0 && peak_threshold < 0.1);
  RESECTAR_CHECK_OPTION(init_min_num_inliers >= 10 && abs_pose_min_num_inliers >= 6);
  RESECTAR_CHECK_OPTION(init_min_tri_angle_deg > 0 && init_min_tri_angle_deg < 60);
  return true;
}

namespace {

std::string Num(double v) {
  std::ostringstream o;
  o.precision(12);
  o << v;
  return o.str();
}

}  // namespace

SfmResult RunColmapSfm(const fs::path& workspace, const fs::path& image_dir, const io::CameraIntrinsics& camera,
                       const std::vector<int>& frames, const SfmOptions& options, const base::Progress& progress,
                       const std::function<void(const std::string&)>& log_line) {
  base::CheckOptions(options, "SfM");
  SfmResult result;
  std::error_code ec;
  fs::remove_all(workspace, ec);
  fs::create_directories(workspace / "sparse", ec);
  if (ec) throw base::IoError(workspace.string(), "cannot create the COLMAP workspace: " + ec.message());
  // Only the keyframe images, listed explicitly (the folder may hold others).
  {
    std::ostringstream list;
    for (int f : frames) list << KeyframeImageName(f) << "\n";
    std::FILE* out = std::fopen((workspace / "image_list.txt").c_str(), "w");
    if (!out) throw base::IoError((workspace / "image_list.txt").string(), "cannot write");
    std::fputs(list.str().c_str(), out);
    std::fclose(out);
  }
  const std::string db = (workspace / "database.db").string();
  // PINHOLE fx, fy, cx, cy with COLMAP's pixel-centre convention (+0.5).
  const std::string params = Num(camera.K(0, 0)) + "," + Num(camera.K(1, 1)) + "," + Num(camera.K(0, 2) + 0.5) +
                             "," + Num(camera.K(1, 2) + 0.5);
  const std::string threads = std::to_string(options.threads);
  const bool exhaustive = static_cast<int>(frames.size()) <= options.exhaustive_up_to;
  struct Step {
    std::string name;
    std::vector<std::string> argv;
    double weight;
  };
  const std::vector<Step> steps = {
      {"feature_extractor",
       {"colmap", "feature_extractor", "--database_path", db, "--image_path", image_dir.string(),
        "--image_list_path", (workspace / "image_list.txt").string(), "--ImageReader.camera_model", "PINHOLE",
        "--ImageReader.single_camera", "1", "--ImageReader.camera_params", params, "--SiftExtraction.use_gpu", "0",
        "--SiftExtraction.num_threads", threads, "--SiftExtraction.max_image_size", std::to_string(options.max_image_size),
        "--SiftExtraction.max_num_features", std::to_string(options.max_num_features),
        "--SiftExtraction.peak_threshold", Num(options.peak_threshold)},
       0.3},
      {exhaustive ? "exhaustive_matcher" : "sequential_matcher",
       {"colmap", exhaustive ? "exhaustive_matcher" : "sequential_matcher", "--database_path", db,
        "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", threads},
       0.3},
      {"mapper",
       {"colmap", "mapper", "--database_path", db, "--image_path", image_dir.string(), "--output_path",
        (workspace / "sparse").string(), "--Mapper.ba_refine_focal_length", "0", "--Mapper.ba_refine_principal_point",
        "0", "--Mapper.ba_refine_extra_params", "0", "--Mapper.num_threads", threads,
        "--Mapper.init_min_num_inliers", std::to_string(options.init_min_num_inliers),
        "--Mapper.abs_pose_min_num_inliers", std::to_string(options.abs_pose_min_num_inliers),
        "--Mapper.init_min_tri_angle", Num(options.init_min_tri_angle_deg)},
       0.4},
  };
  double done = 0.0;
  for (const Step& step : steps) {
    const base::Progress sub = progress.Sub(done, done + step.weight);
    sub.Report(0.0, "COLMAP " + step.name);
    base::ProcessOptions p;
    p.argv = step.argv;
    p.debian_package = "colmap";
    p.timeout_s = options.timeout_s;
    p.cancel = progress.token();
    // Debian's colmap is a Qt program even for its command-line steps; without a display it
    // needs Qt's offscreen platform (a user's own QT_QPA_PLATFORM is kept).
    // Its glog files go into the workspace, beside the database, instead of littering /tmp.
    p.environment = {{"QT_QPA_PLATFORM", "offscreen"}, {"GLOG_log_dir", workspace.string()}};
    int registered = 0;
    p.on_line = [&](const std::string& line) {
      if (log_line) log_line("colmap " + step.name + ": " + line);
      // The mapper's progress as ours: "Registering image #k (n)".
      if (step.name == "mapper" && line.find("Registering image #") != std::string::npos) {
        ++registered;
        sub.Report(std::min(0.95, static_cast<double>(registered) / std::max<std::size_t>(1, frames.size())),
                   "COLMAP mapper: " + std::to_string(registered) + " images registered");
      }
      if (step.name != "mapper" && line.find("Processed file") != std::string::npos) {
        ++registered;
        sub.Report(std::min(0.95, static_cast<double>(registered) / std::max<std::size_t>(1, frames.size())),
                   "COLMAP " + step.name);
      }
    };
    const base::ProcessResult r = base::RunProcess(p);
    result.seconds[step.name] = r.elapsed_s;
    if (r.cancelled) throw base::CancelledError();
    if (!r.ok()) {
      // The last line COLMAP printed usually says why.
      std::string last;
      std::istringstream lines(r.output);
      for (std::string l; std::getline(lines, l);) {
        if (!l.empty()) last = l;
      }
      result.message = "COLMAP " + step.name + (r.timed_out ? " timed out after " + Num(options.timeout_s) + " s"
                                                             : " failed (exit " + std::to_string(r.exit_code) + ")") +
                       (last.empty() ? "" : ": " + last);
      return result;
    }
    done += step.weight;
  }
  // The largest model the mapper wrote (sparse/0, sparse/1, ...).
  int best_images = -1;
  for (const auto& e : fs::directory_iterator(workspace / "sparse", ec)) {
    if (!e.is_directory()) continue;
    ++result.models_found;
    io::ColmapModel m = io::ReadColmapModel(e.path());
    if (static_cast<int>(m.images.size()) > best_images) {
      best_images = static_cast<int>(m.images.size());
      result.model = std::move(m);
    }
  }
  if (result.models_found == 0 || best_images < 2) {
    result.message = "COLMAP found no model: the keyframes do not share enough matched features (too little texture, "
                     "too much motion, or too few keyframes)";
    return result;
  }
  double err = 0.0;
  std::size_t n = 0;
  for (const auto& [id, p] : result.model.points) {
    err += p.error;
    ++n;
  }
  result.mean_reprojection_error_px = n ? err / n : 0.0;
  for (const auto& [id, img] : result.model.images) {
    const int frame = FrameFromImageName(img.name);
    if (frame < 0) continue;
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = img.camera_from_world_q.normalized().toRotationMatrix();
    T.translation() = img.camera_from_world_t;
    result.camera_from_world[frame] = T;
  }
  for (int f : frames) {
    if (!result.camera_from_world.count(f)) result.unposed.push_back(f);
  }
  result.ok = true;
  result.message = std::to_string(result.camera_from_world.size()) + " of " + std::to_string(frames.size()) +
                   " keyframes posed, " + std::to_string(result.model.points.size()) + " sparse points";
  return result;
}

}  // namespace resectar::recon
