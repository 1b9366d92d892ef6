#include "core/recon/reconstruct.h"

#include "core/base/staged_dir.h"
#include "core/base/option_set.h"

#include <algorithm>
#include <chrono>
#include <sstream>
#include <memory>
#include <cmath>

#include <opencv2/imgcodecs.hpp>

#include "core/base/error.h"
#include "core/base/log.h"
#include "core/base/file_util.h"
#include "core/base/options.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/ports.h"
#include "core/io/pose_csv.h"
#include "core/io/video.h"

namespace resectar::recon {

namespace fs = std::filesystem;
using nlohmann::json;

const char* ToString(StereoMode m) {
  switch (m) {
    case StereoMode::kOff: return "off";
    case StereoMode::kSideBySide: return "side-by-side";
    case StereoMode::kInterlaced: return "interlaced";
    default: return "auto";
  }
}

void ReconstructOptions::Declare(base::OptionSet& set) {
  set.Enum("poses", poses, {{PoseSource::kSfm, "sfm"}, {PoseSource::kDirect, "direct"}},
           "sfm: COLMAP on the keyframes; direct: binocular direct odometry over every frame (stereo videos)");
  set.Int("keyframes", keyframes.intervals, "", "keyframe intervals N (§2.3)", {2, 500});
  set.NoFlag("odometry-features", odometry.feature_start,
             "--poses direct: photometric starts only (no ORB + PnP start and check)");
  set.NoFlag("odometry-tracks", odometry.feature_tracks,
             "--poses direct: the feature start from ORB matches alone (no Lucas–Kanade tracks of the keyframe's features "
             "beside them)");
  set.Int("odometry-trust", odometry.feature_trust_inliers, "",
          "--poses direct: keep the features' own pose over a photometric fit that disagrees with them when this many "
          "feature inliers agree (0: never)",
          {0, 100000});
  set.Int("odometry-map", odometry.map_keyframes, "",
          "--poses direct: a new keyframe is posed against the features of this many earlier keyframes (0: the chain alone)",
          {0, 100});
  set.NoFlag("odometry-adjust", odometry.bundle_adjust,
             "--poses direct: keep the odometry's chained keyframe poses (no keyframe bundle adjustment)");
  set.Double("odometry-adjust-prior", odometry.ba.chain_sigma_mm, "mm",
             "--poses direct: weight of the chain's relative poses in the keyframe adjustment (σ of a point's displacement)",
             {1e-3, 1e3});
  set.Double("odometry-feature-check", odometry.feature_check_px, "px",
             "--poses direct: realign from the features' pose when the photometric one puts them this far off", {0.1, 100});
  set.Enum("stereo", stereo,
           {{StereoMode::kAuto, "auto"}, {StereoMode::kOff, "off"}, {StereoMode::kSideBySide, "side-by-side"},
            {StereoMode::kInterlaced, "interlaced"}},
           "auto (two videos in case.json), off, side-by-side, interlaced");
  set.NoFlag("retry", retry, "do not retry with twice the keyframes when SfM fails");
  set.Double("colmap-timeout", sfm.timeout_s, "s", "limit per COLMAP step", {1, 86400});
  set.Int("sift-features", sfm.max_num_features, "", "SIFT features per keyframe", base::AtLeast(500));
  set.Double("dense-scale", dense.image_scale, "", "image scale for stereo matching", {0.1, 1.0});
  set.Double("min-texture", min_texture, "corners/Mpx", "refuse keyframes with fewer corners per megapixel",
             base::AtLeast(0));
}

bool ReconstructOptions::Check() const {
  RESECTAR_CHECK_OPTION(keyframes.Check() && sfm.Check() && dense.Check());
  RESECTAR_CHECK_OPTION(min_texture >= 0);
  RESECTAR_CHECK_OPTION(odometry.Check());
  return true;
}

namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

KeyframeCamera ReadKeyframeCamera(const fs::path& case_dir, const Eigen::Matrix3d& fallback) {
  const json kj = json::parse(base::ReadFileBytes(case_dir / "keyframes" / "keyframes.json"), nullptr, false);
  KeyframeCamera c;
  c.K = fallback;
  if (kj.is_object() && kj.contains("camera_matrix") && kj["camera_matrix"].is_array() && kj["camera_matrix"].size() == 3) {
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) c.K(r, k) = kj["camera_matrix"][r][k].get<double>();
  }
  c.stereo_scale = kj.is_object() ? kj.value("scale_mm_per_sfm_unit", 0.0) : 0.0;
  return c;
}

std::vector<KeyframeRecord> ReadKeyframes(const fs::path& case_dir) {
  const fs::path path = case_dir / "keyframes" / "keyframes.json";
  const json j = json::parse(base::ReadFileBytes(path), nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("keyframes") || !j["keyframes"].is_array()) {
    throw base::FormatError(path.string(), "is not a keyframes file (no 'keyframes' array)");
  }
  std::vector<KeyframeRecord> out;
  for (std::size_t i = 0; i < j["keyframes"].size(); ++i) {
    const json& k = j["keyframes"][i];
    const std::string where = "keyframes[" + std::to_string(i) + "]";
    try {
      KeyframeRecord r;
      r.frame = k.at("frame").get<int>();
      r.time_s = k.value("time_s", 0.0);
      r.score = k.value("score", 0.0);
      r.image = k.at("image").get<std::string>();
      r.camera_from_world = io::TransformFromJson(k.at("camera_from_world"), path.string(), where + ".camera_from_world");
      out.push_back(r);
    } catch (const json::exception&) {
      throw base::FormatError(path.string(), "needs frame, image and camera_from_world (4×4)", where);
    }
  }
  return out;
}

namespace {

// The dense cloud of a stereo reconstruction: each posed keyframe's own stereo pair in mm, the
// SfM frame's scale (mm per unit, into `scale_mm`) as the median ratio of stereo to SfM depth at
// the sparse points, the depth maps fused in the SfM frame.
DenseResult DensifyStereoKeyframes(const std::vector<Keyframe>& keyframes, const SfmResult& sfm,
                                   const std::vector<Eigen::Vector3d>& sparse, const io::Calibration& calibration,
                                   const ReconstructOptions& o, const base::Progress& pd, double* scale_mm,
                                   bool fixed_scale = false) {
  // Each keyframe's own stereo pair, in mm; the SfM frame's scale from the sparse points.
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  right_from_left.linear() = calibration.stereo->right_from_left_R;
  right_from_left.translation() = calibration.stereo->right_from_left_t;
  std::vector<DepthMap> maps;
  std::vector<double> ratios;
  for (std::size_t i = 0; i < keyframes.size(); ++i) {
    pd.Sub(0.0, 0.8).Report(static_cast<double>(i) / keyframes.size(), "stereo depth maps");
    const Keyframe& k = keyframes[i];
    if (!sfm.camera_from_world.count(k.frame) || k.image_right.empty()) continue;
    DepthMap map = DepthFromPair(k.image, calibration.left.K, k.image_right, calibration.right->K, right_from_left,
                                 20.0, 400.0, o.dense);
    if (map.points.empty()) continue;
    map.frame = k.frame;
    map.camera_from_world = sfm.camera_from_world.at(k.frame);
    for (const auto& p : sparse) {
      const Eigen::Vector3d q = map.camera_from_world * p;
      if (q.z() <= 0) continue;
      const Eigen::Vector3d h = map.K_scaled * q;
      const int x = static_cast<int>(std::lround(h.x() / h.z())), y = static_cast<int>(std::lround(h.y() / h.z()));
      if (x < 0 || y < 0 || x >= map.depth.cols || y >= map.depth.rows) continue;
      const float d = map.depth.at<float>(y, x);
      if (d > 0) ratios.push_back(d / q.z());
    }
    maps.push_back(std::move(map));
  }
  if (maps.empty() || (!fixed_scale && ratios.size() < 20)) {
    DenseResult failed;
    failed.message = maps.empty() ? "no keyframe pair gave a stereo depth map"
                                  : "too few sparse SfM points fall on valid stereo depth to fix the scale (stereo)";
    return failed;
  }
  if (!fixed_scale) {
    std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
    *scale_mm = ratios[ratios.size() / 2];
  }
  std::vector<double> medians;
  for (auto& map : maps) {
    const Eigen::Isometry3d world_from_cam = map.camera_from_world.inverse();
    std::vector<double> z;
    for (auto& p : map.points) {
      z.push_back(p.z());
      p = world_from_cam * (p / *scale_mm);
    }
    for (auto& n : map.normals) n = world_from_cam.linear() * n;
    map.depth /= *scale_mm;
    std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
    medians.push_back(z[z.size() / 2] / *scale_mm / map.K_scaled(0, 0));
  }
  std::sort(medians.begin(), medians.end());
  return FuseDepthMaps(std::move(maps), o.dense.voxel_px * medians[medians.size() / 2], o.dense, pd.Sub(0.8, 1.0));
}

// keyframes/keyframes.json: the posed keyframes with camera_from_world [SfM units], the
// unposed ones, the undistorted images' camera matrix and (stereo) the SfM frame's scale.
json KeyframesJson(const std::vector<Keyframe>& keyframes, const SfmResult& sfm, const Eigen::Matrix3d& K,
                   const std::string& video, int intervals, double scale_mm,
                   const std::string& world = "the SfM frame (arbitrary scale; the registration's reference frame is it scaled by s)") {
  json kf = json::array(), unposed = json::array();
  for (const auto& k : keyframes) {
    if (!sfm.camera_from_world.count(k.frame)) {
      unposed.push_back(k.frame);
      continue;
    }
    json e = {{"frame", k.frame}, {"time_s", k.time_s}, {"score", k.score}, {"forced", k.forced},
              {"image", "keyframes/images/" + KeyframeImageName(k.frame)},
              {"camera_from_world", io::TransformJson(sfm.camera_from_world.at(k.frame))}};
    if (!k.image_right.empty()) e["image_right"] = "keyframes/images_right/" + KeyframeImageName(k.frame);
    kf.push_back(e);
  }
  json camera = json::array();
  for (int r = 0; r < 3; ++r) camera.push_back({K(r, 0), K(r, 1), K(r, 2)});
  json kj = {{"schema_version", 1},
             {"video", video},
             {"intervals", intervals},
             {"images", "undistorted with the calibration: camera_matrix below, zero distortion"},
             {"camera_matrix", camera},
             {"world", world},
             {"keyframes", kf},
             {"unposed", unposed}};
  if (scale_mm > 0) kj["scale_mm_per_sfm_unit"] = scale_mm;
  return kj;
}

// The keyframes' median texture strength (corners per megapixel).
double MedianTexture(const std::vector<Keyframe>& keyframes) {
  std::vector<double> texture;
  for (const auto& k : keyframes) texture.push_back(TextureStrength(k.image));
  std::sort(texture.begin(), texture.end());
  return texture[texture.size() / 2];
}

// keyframes/images/ (and images_right/ for stereo) of the staged keyframes folder; returns the
// frame indices. Throws IoError when an image cannot be written.
std::vector<int> WriteKeyframeImages(const std::vector<Keyframe>& keyframes, const fs::path& kf_dir) {
  std::error_code ec;
  fs::create_directories(kf_dir / "images", ec);
  std::vector<int> frames;
  for (const auto& k : keyframes) {
    frames.push_back(k.frame);
    if (!cv::imwrite((kf_dir / "images" / KeyframeImageName(k.frame)).string(), k.image)) {
      throw base::IoError((kf_dir / "images").string(), "cannot write keyframe images");
    }
    if (k.image_right.empty()) continue;
    fs::create_directories(kf_dir / "images_right", ec);
    if (!cv::imwrite((kf_dir / "images_right" / KeyframeImageName(k.frame)).string(), k.image_right)) {
      throw base::IoError((kf_dir / "images_right").string(), "cannot write keyframe images");
    }
  }
  return frames;
}

// The files reconstruct committed into the case (keyframes/ and cloud/), case-relative, sorted.
std::vector<std::string> CommittedOutputs(const fs::path& case_dir) {
  std::vector<std::string> out;
  for (const char* dir : {"keyframes", "cloud"}) {
    for (const auto& e : fs::recursive_directory_iterator(case_dir / dir)) {
      if (e.is_regular_file() && e.path().filename().string()[0] != '.') out.push_back(fs::relative(e.path(), case_dir).generic_string());
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

// --poses direct: the odometry rides on the keyframe selection's pass over every frame; the
// keyframes take their poses from it, the dense cloud is their stereo depth in mm.
ReconstructResult ReconstructDirect(const fs::path& case_dir, const io::CaseManifest& m, const io::Calibration& calibration,
                                    StereoLayout layout, const KeyframeOptions& kopt, const ReconstructOptions& o,
                                    const base::Progress& progress, ReconstructResult result, base::ResultTransaction& tx,
                                    const fs::path& kf_dir, const fs::path& cloud_dir,
                                    std::chrono::steady_clock::time_point t_start) {
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path video = case_dir / m.exploration_video;
  const double fps = io::VideoReader::OpenFile(video).info().fps;
  std::unique_ptr<DirectOdometry> odometry;
  std::vector<OdometryFrame> frames;
  const std::vector<Keyframe> keyframes = SelectKeyframes(
      video, calibration, kopt, layout, layout == StereoLayout::kTwoFiles ? case_dir / m.exploration_video_right : fs::path(),
      progress.Sub(0.0, 0.6), [&](int, const cv::Mat& left, const cv::Mat& right) {
        if (!odometry) odometry = std::make_unique<DirectOdometry>(calibration, left.size(), o.odometry);
        frames.push_back(odometry->Track(left, right));
        const OdometryFrame& f = frames.back();
        const Eigen::Vector3d c = f.camera_from_world.inverse().translation();
        base::LogDebug() << "odometry: frame " << frames.size() - 1 << (f.tracked ? " tracked" : " LOST") << (f.keyframe ? " keyframe" : "")
                         << ", rms " << f.rms << ", " << f.points << " px, centre " << c.x() << " " << c.y() << " " << c.z();
      });
  // The keyframes' poses adjusted jointly, loops closed (recon/keyframe_ba.h); every frame follows
  // its keyframe.
  KeyframeBaResult ba;
  if (odometry && o.odometry.bundle_adjust) {
    progress.Report(0.6, "adjusting the odometry's keyframes");
    const auto t_ba = std::chrono::steady_clock::now();
    const std::vector<Eigen::Isometry3d> adjusted = odometry->AdjustedPoses(&ba);
    result.metrics["seconds_odometry_adjustment"] = Seconds(t_ba);
    if (adjusted.size() == frames.size()) {
      for (std::size_t i = 0; i < frames.size(); ++i) frames[i].camera_from_world = adjusted[i];
    } else {
      base::LogInfo() << video.string() << ": the odometry's keyframes were not adjusted (" << ba.message << ")";
    }
  }
  const double t_odometry = Seconds(t0);
  int lost = 0, odometry_keyframes = 0;
  double ms = 0;
  for (const auto& f : frames) {
    lost += !f.tracked;
    odometry_keyframes += f.keyframe;
    ms += f.ms;
  }
  auto& mt = result.metrics;
  mt["poses"] = "direct";
  mt["odometry_frames"] = static_cast<int>(frames.size());
  mt["odometry_lost"] = lost;
  mt["odometry_keyframes"] = odometry_keyframes;
  mt["odometry_feature_starts"] = odometry ? odometry->feature_starts() : 0;
  mt["odometry_map_anchors"] = odometry ? odometry->map_anchors() : 0;
  mt["odometry_feature_overrides"] = odometry ? odometry->feature_overrides() : 0;
  mt["odometry_ms_per_frame"] = frames.empty() ? 0.0 : ms / frames.size();
  if (o.odometry.bundle_adjust) {
    mt["odometry_adjustment"] = {{"adjusted", ba.adjusted},
                                 {"pairs", ba.pairs},
                                 {"loop_pairs", ba.loop_pairs},
                                 {"observations", ba.observations},
                                 {"rms_before_px", ba.rms_before_px},
                                 {"rms_after_px", ba.rms_after_px},
                                 {"max_correction_mm", ba.max_correction_mm},
                                 {"frames_relocated", ba.frames_relocated},
                                 {"solver_iterations", ba.solver_iterations},
                                 {"seconds_matching", ba.seconds_matching},
                                 {"seconds_solve", ba.seconds_solve},
                                 {"message", ba.message}};
  }
  if (frames.empty() || lost * 2 > static_cast<int>(frames.size())) {
    result.message = video.string() + ": the direct odometry lost " + std::to_string(lost) + " of " +
                     std::to_string(frames.size()) + " frames (too little texture, or motion too fast for it)";
    return result;
  }
  if (lost > 0) result.warnings.push_back(std::to_string(lost) + " frames lost by the odometry (their poses predicted)");
  SfmResult poses;
  poses.ok = true;
  for (const auto& k : keyframes) {
    if (k.frame < static_cast<int>(frames.size()) && frames[k.frame].tracked) {
      poses.camera_from_world[k.frame] = frames[k.frame].camera_from_world;
    } else {
      poses.unposed.push_back(k.frame);
    }
  }
  WriteKeyframeImages(keyframes, kf_dir);
  const auto t_dense0 = std::chrono::steady_clock::now();
  double scale_mm = 1.0;
  const DenseResult dense =
      DensifyStereoKeyframes(keyframes, poses, {}, calibration, o, progress.Sub(0.6, 0.97), &scale_mm, true);
  if (!dense.ok) {
    result.message = "densification failed: " + dense.message;
    return result;
  }
  const json kj = KeyframesJson(keyframes, poses, calibration.left.K, m.exploration_video, kopt.intervals, 1.0,
                                "the first frame's left camera, mm (binocular direct odometry)");
  base::WriteFileAtomic(kf_dir / "keyframes.json", kj.dump(1) + "\n");
  std::ostringstream csv;
  csv.precision(10);
  // The project's pose CSV (io/pose_csv.h); frames the odometry lost are left out.
  csv << "frame,time_s,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz\n";
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (!frames[i].tracked) continue;
    const Eigen::Isometry3d& T = frames[i].camera_from_world;
    csv << i << ',' << (fps > 0 ? i / fps : 0.0);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) csv << ',' << T(r, c);
    csv << ',' << T(0, 3) << ',' << T(1, 3) << ',' << T(2, 3) << '\n';
  }
  base::WriteFileAtomic(kf_dir / "trajectory.csv", csv.str());
  io::WritePointCloud(cloud_dir / "dense.ply", dense.cloud);
  progress.ThrowIfCancelled();
  tx.Commit();
  result.outputs = CommittedOutputs(case_dir);
  mt["keyframes_asked"] = kopt.intervals;
  mt["keyframes_chosen"] = static_cast<int>(keyframes.size());
  mt["keyframes_posed"] = static_cast<int>(poses.camera_from_world.size());
  mt["dense_points"] = dense.cloud.size();
  mt["depth_maps"] = dense.depth_maps;
  mt["stereo"] = true;
  mt["scale_mm_per_sfm_unit"] = 1.0;
  mt["seconds_odometry"] = t_odometry;
  mt["seconds_dense"] = Seconds(t_dense0);
  mt["seconds_total"] = Seconds(t_start);
  result.ok = true;
  result.message = "direct odometry over " + std::to_string(frames.size()) + " frames (" + std::to_string(lost) + " lost), " +
                   std::to_string(dense.cloud.size()) + " dense points";
  progress.Report(1.0, "reconstructed");
  return result;
}

}  // namespace

ReconstructResult RunReconstruct(const fs::path& case_dir, const ReconstructOptions& o, const base::Progress& progress,
                                 const std::function<void(const std::string&)>& log_line) {
  base::CheckOptions(o, "reconstruct");
  const auto t_start = std::chrono::steady_clock::now();
  const io::CaseManifest m = io::LoadCase(case_dir);
  if (m.exploration_video.empty()) {
    throw base::InputError((case_dir / "case.json").string() + ": the case names no exploration video (field 'video.exploration')");
  }
  if (m.calibration.empty()) throw base::InputError((case_dir / "case.json").string() + ": the case has no calibration");
  const io::Calibration calibration = io::ReadCalibration(case_dir / m.calibration);
  ReconstructResult result;
  result.inputs = {"case.json", m.calibration, m.exploration_video};
  // Stereo: two files named in case.json, or one video holding both views.
  StereoLayout layout = StereoLayout::kMono;
  if (o.stereo == StereoMode::kAuto && !m.exploration_video_right.empty()) layout = StereoLayout::kTwoFiles;
  if (o.stereo == StereoMode::kSideBySide) layout = StereoLayout::kSideBySide;
  if (o.stereo == StereoMode::kInterlaced) layout = StereoLayout::kInterlaced;
  if (layout != StereoLayout::kMono && !calibration.is_stereo()) {
    throw base::InputError((case_dir / m.calibration).string() + ": stereo video but the calibration has no right camera "
                           "(camera_matrix_right, distortion_coefficients_right, R, T); use --stereo off");
  }
  if (layout == StereoLayout::kTwoFiles) result.inputs.push_back(m.exploration_video_right);
  // The frame ports.json names enters the keyframes.
  KeyframeOptions kopt = o.keyframes;
  if (!m.ports.empty()) {
    // A malformed ports.json is an error here, not a silently missing reference keyframe.
    kopt.extra_frame = io::ReadPorts(case_dir / m.ports).frame;
    result.inputs.push_back(m.ports);
  }
  // keyframes/, sfm/ and cloud/ are replaced as one unit, only when the new ones are complete.
  std::error_code ec;
  std::unique_ptr<base::ResultTransaction> tx;
  fs::path kf_dir, sfm_dir, cloud_dir;
  auto restage = [&] {
    tx.reset();  // drops an earlier attempt's staging folders
    tx = std::make_unique<base::ResultTransaction>("reconstruct");
    kf_dir = tx->Stage(case_dir / "keyframes");
    sfm_dir = tx->Stage(case_dir / "sfm");
    cloud_dir = tx->Stage(case_dir / "cloud");
  };
  restage();

  if (o.poses == PoseSource::kDirect) {
    if (layout == StereoLayout::kMono) {
      throw base::InputError((case_dir / "case.json").string() +
                             ": --poses direct needs a stereo exploration video (a right-eye video in case.json, or "
                             "--stereo side-by-side|interlaced)");
    }
    return ReconstructDirect(case_dir, m, calibration, layout, kopt, o, progress, std::move(result), *tx, kf_dir, cloud_dir,
                             t_start);
  }
  std::vector<Keyframe> keyframes;
  SfmResult sfm;
  double t_keyframes = 0, t_sfm = 0;
  int attempts = 0;
  for (;;) {
    ++attempts;
    const base::Progress p = progress.Sub(attempts == 1 ? 0.0 : 0.35, attempts == 1 ? 0.35 : 0.7);
    auto t0 = std::chrono::steady_clock::now();
    keyframes = SelectKeyframes(case_dir / m.exploration_video, calibration, kopt, layout,
                                layout == StereoLayout::kTwoFiles ? case_dir / m.exploration_video_right : fs::path(),
                                p.Sub(0.0, 0.15));
    // A video without texture cannot be reconstructed; say so before COLMAP does obscurely.
    const double median_texture = MedianTexture(keyframes);
    result.metrics["keyframe_texture"] = median_texture;
    if (median_texture < o.min_texture) {
      result.message = (case_dir / m.exploration_video).string() + ": the keyframes show almost no texture (median " +
                       std::to_string(static_cast<int>(median_texture)) + " corners per megapixel, below " +
                       std::to_string(static_cast<int>(o.min_texture)) + "); SfM needs surface detail";
      result.metrics["keyframes_asked"] = kopt.intervals;
      return result;
    }
    const std::vector<int> frames = WriteKeyframeImages(keyframes, kf_dir);
    t_keyframes += Seconds(t0);
    t0 = std::chrono::steady_clock::now();
    sfm = RunColmapSfm(sfm_dir, kf_dir / "images", calibration.left, frames, o.sfm, p.Sub(0.15, 1.0), log_line);
    t_sfm += Seconds(t0);
    const bool enough = sfm.ok && sfm.camera_from_world.size() * 2 >= frames.size();
    if (enough) break;
    if (!o.retry || attempts >= 2) {
      if (sfm.ok) {
        sfm.ok = false;
        sfm.message = "SfM posed only " + std::to_string(sfm.camera_from_world.size()) + " of " +
                      std::to_string(frames.size()) + " keyframes";
      }
      result.message = sfm.message + (attempts > 1 ? " (also after retrying with " + std::to_string(kopt.intervals) + " intervals)" : "");
      result.metrics["keyframes_asked"] = kopt.intervals;
      result.metrics["sfm_attempts"] = attempts;
      return result;
    }
    if (log_line) log_line("reconstruct: " + sfm.message + "; retrying with " + std::to_string(2 * kopt.intervals) + " intervals");
    result.warnings.push_back("SfM failed with " + std::to_string(kopt.intervals) + " keyframe intervals (" + sfm.message +
                              "); retried with " + std::to_string(2 * kopt.intervals));
    kopt.intervals *= 2;
    restage();
  }
  if (!sfm.unposed.empty()) {
    std::string list;
    for (int f : sfm.unposed) list += (list.empty() ? "" : ", ") + std::to_string(f);
    result.warnings.push_back("keyframes without a pose, dropped: " + list);
  }

  // ---- Dense cloud.
  const auto t_dense0 = std::chrono::steady_clock::now();
  const base::Progress pd = progress.Sub(0.7, 0.97);
  std::vector<Eigen::Vector3d> sparse;
  for (const auto& [id, p] : sfm.model.points) sparse.push_back(p.xyz);
  DenseResult dense;
  double scale_mm = 0.0;  // mm per SfM unit (stereo only)
  if (layout == StereoLayout::kMono) {
    std::vector<PosedView> views;
    for (const auto& k : keyframes) {
      if (!sfm.camera_from_world.count(k.frame)) continue;
      views.push_back({k.frame, k.image, calibration.left.K, sfm.camera_from_world.at(k.frame)});
    }
    dense = DensifyKeyframes(views, sparse, o.dense, pd);
  } else {
    dense = DensifyStereoKeyframes(keyframes, sfm, sparse, calibration, o, pd, &scale_mm);
    if (dense.ok) result.metrics["scale_mm_per_sfm_unit"] = scale_mm;
  }
  const double t_dense = Seconds(t_dense0);
  if (!dense.ok) {
    result.message = "densification failed: " + dense.message;
    return result;
  }

  // ---- Write, then move into the case.
  const json kj = KeyframesJson(keyframes, sfm, calibration.left.K, m.exploration_video, kopt.intervals, scale_mm);
  base::WriteFileAtomic(kf_dir / "keyframes.json", kj.dump(1) + "\n");
  io::WritePointCloud(cloud_dir / "dense.ply", dense.cloud);
  progress.ThrowIfCancelled();
  tx->Commit();
  result.outputs = CommittedOutputs(case_dir);
  auto& mt = result.metrics;
  mt["keyframes_asked"] = kopt.intervals;
  mt["keyframes_chosen"] = static_cast<int>(keyframes.size());
  mt["keyframes_posed"] = static_cast<int>(sfm.camera_from_world.size());
  mt["sfm_attempts"] = attempts;
  mt["sfm_models"] = sfm.models_found;
  mt["sparse_points"] = static_cast<int>(sfm.model.points.size());
  mt["mean_reprojection_error_px"] = sfm.mean_reprojection_error_px;
  mt["dense_points"] = dense.cloud.size();
  mt["depth_maps"] = dense.depth_maps;
  mt["depth_points_consistent_fraction"] = dense.raw_points ? static_cast<double>(dense.consistent_points) / dense.raw_points : 0.0;
  mt["stereo"] = layout != StereoLayout::kMono;
  mt["seconds_keyframes"] = t_keyframes;
  for (const auto& [step, s] : sfm.seconds) mt["seconds_colmap_" + step] = s;
  mt["seconds_sfm"] = t_sfm;
  mt["seconds_dense"] = t_dense;
  mt["seconds_total"] = Seconds(t_start);
  result.ok = true;
  result.message = sfm.message + ", " + std::to_string(dense.cloud.size()) + " dense points";
  progress.Report(1.0, "reconstructed");
  return result;
}

}  // namespace resectar::recon
