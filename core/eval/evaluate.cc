#include "core/eval/evaluate.h"
#include "core/eval/metrics.h"

#include "core/base/option_set.h"

#include <algorithm>
#include <numeric>
#include <cmath>
#include <fstream>
#include <limits>
#include <functional>
#include <map>
#include <optional>
#include <sstream>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/stats.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/geometry/rasterizer.h"
#include "core/geometry/shading.h"
#include "core/geometry/surface_repair.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/mesh_io.h"
#include "core/io/point_cloud.h"
#include "core/io/pose_csv.h"
#include "core/io/tissue_motion.h"
#include "core/recon/reconstruct.h"
#include "core/reg/register.h"
#include "core/reg/register_case.h"
#include "core/io/video.h"
#include "core/guide/overlay.h"
#include "core/io/ports.h"
#include "core/track/live.h"
#include "core/track/roi_case.h"
#include "core/track/safety.h"
#include "core/track/safety_case.h"
#include "core/eval/safety_truth.h"

namespace resectar::eval {

void EvaluateOptions::Declare(base::OptionSet& set) {
  set.Int("frames", frames_per_video, "", "frames checked against the truth poses per video", base::AtLeast(1));
  set.Int("cut-stride", cut_frame_stride, "", "the cut-along-the-ray metric on every Nth confidently tracked frame",
          base::AtLeast(1));
  set.Double("max-outline-px", max_outline_px, "px",
             "a truth pose whose rendered outline lies farther (median) from the organ's edge in its frame fails",
             {0.5, 100});
}

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// A ground-truth JSON file; its malformed content is an error naming the file and what is wrong
// ("[json.exception.type_error.302] type must be number, but is string"), never an internal one.
json ReadTruthJson(const fs::path& path) {
  try {
    return json::parse(base::ReadFileBytes(path));
  } catch (const json::exception& e) {
    throw base::FormatError(path.string(), std::string("invalid JSON: ") + e.what());
  }
}
template <typename F>
void InTruthFile(const fs::path& path, F&& body) {
  try {
    body();
  } catch (const json::exception& e) {
    throw base::FormatError(path.string(), std::string("malformed content: ") + e.what());
  }
}

// A trajectory's figures for the report (metrics::CompareTrajectories).
json TrajectoryJson(const metrics::TrajectoryError& e, const char* alignment) {
  return {{"poses", e.poses},
          {"alignment", alignment},
          {"alignment_scale", e.scale},
          {"ape_mm", {{"rmse", e.ape_rmse_mm}, {"mean", e.ape_mean_mm}, {"median", e.ape_median_mm}, {"std", e.ape_std_mm},
                      {"min", e.ape_min_mm}, {"max", e.ape_max_mm}}},
          {"rpe_pairs", e.rpe_pairs},
          {"rpe_translation_mm_per_s", e.rpe_translation_mm_per_s},
          {"rpe_rotation_deg_per_s", e.rpe_rotation_deg_per_s}};
}

std::vector<Eigen::Isometry3d> ReadPoses(const fs::path& path) {
  std::vector<Eigen::Isometry3d> poses;
  for (const io::PoseRow& r : io::ReadPoseCsv(path)) poses.push_back(r.camera_from_scene);
  return poses;
}


// Live frames' visibility from the truth: visible (≥ kVisible of the camera-facing organ
// surface seen) or hidden (< kHidden); frames in between count in neither rate.
constexpr double kVisible = 0.3, kHidden = 0.05;

std::map<int, double> ReadVisibility(const fs::path& path, const std::string& video) {
  std::map<int, double> out;
  std::ifstream in(path);
  if (!in) throw base::IoError(path.string(), "cannot open");
  std::string line;
  std::getline(in, line);
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    std::stringstream ss(line);
    std::string v, f, x;
    if (!std::getline(ss, v, ',') || !std::getline(ss, f, ',') || !std::getline(ss, x, ',')) {
      if (line.empty()) continue;
      throw base::FormatError(path.string(), "line " + std::to_string(line_no) + ": expected video,frame,visible_fraction");
    }
    if (v != video) continue;
    try {
      out[std::stoi(f)] = std::stod(x);
    } catch (const std::exception&) {
      throw base::FormatError(path.string(), "line " + std::to_string(line_no) + ": not numbers");
    }
  }
  return out;
}

struct TruthRing {
  std::string tumour, port;
  std::vector<Eigen::Vector3d> points;  // all loops, scene frame
};

using metrics::DistanceToLine;
using geometry::FirstHit;
using metrics::SymmetricMean;

// The registration as the registration metrics read it, kept for the tracking metrics.
struct RegisteredScene {
  reg::RegistrationRecord rec;
  geometry::TriMesh organ;                // reference frame
  std::vector<Eigen::Vector3d> centroids;  // tumours', reference frame
};

void EvaluateTracking(const fs::path& case_dir, const io::CaseManifest& m, const io::CameraIntrinsics& camera,
                      const std::vector<recon::KeyframeRecord>& keyframes, const std::vector<Eigen::Isometry3d>& exploration,
                      const std::vector<Eigen::Isometry3d>& live, const RegisteredScene& registered,
                      const std::vector<Eigen::Vector3d>& truth_centroids, const EvaluateOptions& options,
                      EvaluateResult* out) {
  auto& metrics = out->metrics;
  const fs::path gt = case_dir / m.ground_truth;
  const std::vector<track::TrackedFrame> tracked = track::ReadTrackedPoses(case_dir / "tracking" / "poses.csv");
  out->inputs.push_back("tracking/poses.csv");
  const std::map<int, double> visible = ReadVisibility(gt / "visible_fraction.csv", "live");
  const reg::RegistrationRecord& rec = registered.rec;
  // The reference frame in the scene: the similarity fit of the keyframes' camera centres under
  // (R_i, s·t_i) to their true centres (a similarity, so that an error of s does not count as a
  // tracking error: tracking works in the reference frame as the registration scaled it). Only
  // the pose errors and the tracker's own ring shift below use it; rings and cuts do not.
  Eigen::Matrix3Xd ref_c(3, keyframes.size()), true_c(3, keyframes.size());
  int n = 0;
  for (const auto& k : keyframes) {
    if (k.frame < 0 || k.frame >= static_cast<int>(exploration.size())) continue;
    Eigen::Isometry3d T = k.camera_from_world;
    T.translation() *= rec.scale;
    ref_c.col(n) = T.inverse().translation();
    true_c.col(n) = exploration[k.frame].inverse().translation();
    ++n;
  }
  if (n < 3) {
    out->problems.push_back("fewer than 3 posed keyframes: tracking not evaluated");
    return;
  }
  const metrics::Similarity sim = metrics::FitSimilarity(ref_c.leftCols(n), true_c.leftCols(n));  // scene_from_reference
  const double sim_scale = sim.scale;
  const Eigen::Matrix3d sim_R = sim.R;
  const Eigen::Vector3d sim_t = sim.t;
  // camera_from_reference the truth implies for a frame: x_cam = R_f (c R_s x + t_s) + t_f, in
  // the reference frame's units (÷ c).
  auto implied = [&](const Eigen::Isometry3d& camera_from_scene) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = camera_from_scene.linear() * sim_R;
    T.translation() = (camera_from_scene.linear() * sim_t + camera_from_scene.translation()) / sim_scale;
    return T;
  };
  // Truth rings (scene) and the registration's (reference), matched by tumour and port.
  std::vector<TruthRing> truth_rings;
  if (fs::exists(gt / "rings.json")) {
    const json j = ReadTruthJson(gt / "rings.json");
    InTruthFile(gt / "rings.json", [&] {
      for (const json& rj : j.value("rings", json::array())) {
        TruthRing t{rj.value("tumour", ""), rj.value("port", ""), {}};
        for (const json& loop : rj.value("loops", json::array()))
          for (const json& q : loop) t.points.emplace_back(q.at(0).get<double>(), q.at(1).get<double>(), q.at(2).get<double>());
        truth_rings.push_back(std::move(t));
      }
    });
  }
  std::vector<std::string> names;
  for (const auto& t : m.tumours) names.push_back(t.name);
  std::vector<guide::OverlayRing> rings;
  const fs::path rings_path = case_dir / rec.dir / "rings.json";
  if (fs::exists(rings_path)) {
    rings = guide::RingsFromJson(json::parse(base::ReadFileBytes(rings_path)), names, rings_path.string());
    out->inputs.push_back(rec.dir + "/rings.json");
  }
  const geometry::TriMesh& organ = registered.organ;
  const std::vector<Eigen::Vector3d>& centroids = registered.centroids;
  std::string why;
  const std::vector<io::Port> ports = reg::PortsInReferenceFrame(case_dir, rec.scale, &why);
  const geometry::PinholeCamera pinhole = io::ToPinhole(camera);

  int visible_frames = 0, visible_confident = 0, hidden_frames = 0, hidden_confident = 0, confident = 0, wrong = 0;
  std::vector<double> rot, trans, ring_mm, ring_px, pose_ring_mm, pose_ring_px;
  int wrong_pose = 0;
  std::vector<json> worst;  // per confident frame, the tracker's own ring shift and its evidence
  std::vector<Eigen::Isometry3d> traj_est, traj_truth;  // the confident frames' tracked poses
  std::vector<double> traj_times;
  std::map<std::string, std::vector<double>> cut_view, cut_ring;
  int stride_count = 0;
  for (const track::TrackedFrame& f : tracked) {
    if (f.frame < 0 || f.frame >= static_cast<int>(live.size())) {
      out->problems.push_back("tracking/poses.csv has frame " + std::to_string(f.frame) + ", past the live video's truth");
      return;
    }
    const auto vit = visible.find(f.frame);
    const double vis = vit == visible.end() ? 0.0 : vit->second;
    const bool is_confident = f.status == track::TrackStatus::kTracking;
    if (vis >= kVisible) {
      ++visible_frames;
      visible_confident += is_confident;
    } else if (vis < kHidden) {
      ++hidden_frames;
      hidden_confident += is_confident;
    }
    if (!is_confident) continue;
    ++confident;
    traj_est.push_back(f.camera_from_reference);
    traj_truth.push_back(live[f.frame]);
    traj_times.push_back(f.time_s);
    const Eigen::Isometry3d& camera_from_scene = live[f.frame];
    const Eigen::Isometry3d true_camera_from_reference = implied(camera_from_scene);
    const Eigen::Isometry3d& T = f.camera_from_reference;
    rot.push_back(Eigen::AngleAxisd(T.linear() * true_camera_from_reference.linear().transpose()).angle() * 180.0 / M_PI);
    trans.push_back((T.translation() - true_camera_from_reference.translation()).norm());
    bool frame_wrong = false, pose_wrong = false;
    double frame_shift_px = 0.0, frame_shift_mm = 0.0;
    for (const guide::OverlayRing& ring : rings) {
      if (ring.ring.loops.empty()) continue;
      // The tracker's own share: the same registered ring under the tracked pose and under the
      // pose the keyframes imply for this frame's true camera.
      {
        std::vector<Eigen::Vector3d> a, b;
        std::vector<Eigen::Vector2d> pa, pb;
        for (const auto& loop : ring.ring.loops)
          for (const auto& p : loop) {
            a.push_back(T * p);
            b.push_back(true_camera_from_reference * p);
            if (a.back().z() > 1.0 && b.back().z() > 1.0) {
              pa.push_back(pinhole.Project(a.back()));
              pb.push_back(pinhole.Project(b.back()));
            }
          }
        double mm = 0, px = 0;
        for (std::size_t i = 0; i < a.size(); ++i) mm += (a[i] - b[i]).norm() / a.size();
        for (std::size_t i = 0; i < pa.size(); ++i) px += (pa[i] - pb[i]).norm() / pa.size();
        pose_ring_mm.push_back(mm);
        if (!pa.empty()) pose_ring_px.push_back(px);
        if (mm > 5.0 || px > 20.0) pose_wrong = true;
        frame_shift_px = std::max(frame_shift_px, px);
        frame_shift_mm = std::max(frame_shift_mm, mm);
      }
      const auto tr = std::find_if(truth_rings.begin(), truth_rings.end(), [&](const TruthRing& t) {
        return t.tumour == names[ring.tumour] && t.port == ring.port;
      });
      if (tr == truth_rings.end() || tr->points.empty()) continue;
      std::vector<Eigen::Vector3d> a, b;
      std::vector<Eigen::Vector2d> pa, pb;
      for (const auto& loop : ring.ring.loops)
        for (const auto& p : loop) {
          a.push_back(T * p);
          if (a.back().z() > 1.0) pa.push_back(pinhole.Project(a.back()));
        }
      for (const auto& p : tr->points) {
        b.push_back(camera_from_scene * p);
        if (b.back().z() > 1.0) pb.push_back(pinhole.Project(b.back()));
      }
      const double e_mm = SymmetricMean(a, b), e_px = SymmetricMean(pa, pb);
      ring_mm.push_back(e_mm);
      if (std::isfinite(e_px)) ring_px.push_back(e_px);
      if (e_mm > 5.0 || (std::isfinite(e_px) && e_px > 20.0)) frame_wrong = true;
    }
    wrong += frame_wrong;
    wrong_pose += pose_wrong;
    worst.push_back({{"frame", f.frame}, {"ring_shift_px", frame_shift_px}, {"ring_shift_mm", frame_shift_mm},
                     {"rotation_error_deg", rot.back()}, {"translation_error_mm", trans.back()}, {"inliers", f.inliers},
                     {"organ_inliers", f.organ_inliers}, {"ransac_inliers", f.ransac_inliers},
                     {"reprojection_px", f.reprojection_px}, {"pose_sigma_px", f.pose_sigma_px}});
    // The cut along the viewing ray against the ring's guidance (core paper §2.5, Fig. 3), every
    // few confident frames: a tool from the port entering where the camera's ray through the
    // blended tumour's centre meets the organ, or at the ring's centre; how far each line passes
    // from the true tumour centre. Reference frame; the truth mapped in through the tracked pose.
    if (stride_count++ % std::max(1, options.cut_frame_stride) != 0) continue;
    const Eigen::Vector3d eye = T.inverse().translation();
    for (const guide::OverlayRing& ring : rings) {
      if (ring.ring.status != guide::RingStatus::kOk || ring.ring.loops.empty()) continue;
      const auto port = std::find_if(ports.begin(), ports.end(), [&](const io::Port& p) { return p.name == ring.port; });
      if (port == ports.end() || ring.tumour >= static_cast<int>(centroids.size()) ||
          ring.tumour >= static_cast<int>(truth_centroids.size())) {
        continue;
      }
      const Eigen::Vector3d truth_c = T.inverse() * (camera_from_scene * truth_centroids[ring.tumour]);
      Eigen::Vector3d entry;
      if (!FirstHit(organ, eye, centroids[ring.tumour], &entry)) continue;
      Eigen::Vector3d ring_centre = Eigen::Vector3d::Zero();
      int count = 0;
      for (const auto& p : ring.ring.loops.front()) {
        ring_centre += p;
        ++count;
      }
      ring_centre /= count;
      const std::string key = names[ring.tumour] + "_" + ring.port;
      cut_view[key].push_back(DistanceToLine(truth_c, port->position, entry));
      cut_ring[key].push_back(DistanceToLine(truth_c, port->position, ring_centre));
    }
  }
  metrics["tracking_frames"] = static_cast<int>(tracked.size());
  metrics["tracking_visible_frames"] = visible_frames;
  metrics["tracking_hidden_frames"] = hidden_frames;
  metrics["tracking_success_rate"] = visible_frames ? static_cast<double>(visible_confident) / visible_frames : 0.0;
  {
    // The tracker's live trajectory (confident frames): APE after a rigid alignment of the
    // reference frame (mm, as the registration scaled it) to the scene.
    const metrics::TrajectoryError te = metrics::CompareTrajectories(traj_est, traj_truth, traj_times, false);
    if (te.poses > 0) metrics["tracking_trajectory"] = TrajectoryJson(te, "rigid");
  }
  metrics["tracking_confident_hidden_rate"] = hidden_frames ? static_cast<double>(hidden_confident) / hidden_frames : 0.0;
  metrics["tracking_confident_wrong_rate"] = confident ? static_cast<double>(wrong) / confident : 0.0;
  // The same with the registration's error taken out: rings moved by the tracking error alone.
  metrics["tracking_pose_wrong_rate"] = confident ? static_cast<double>(wrong_pose) / confident : 0.0;
  metrics["tracking_ring_shift_mm"] = base::Distribution(pose_ring_mm);
  // The confident frames whose pose moved the rings most: where to look when a pose was wrong.
  std::sort(worst.begin(), worst.end(), [](const json& a, const json& b) {
    return a["ring_shift_px"].get<double>() > b["ring_shift_px"].get<double>();
  });
  if (worst.size() > 5) worst.resize(5);
  metrics["tracking_worst_frames"] = worst;
  metrics["tracking_ring_shift_px"] = base::Distribution(pose_ring_px);
  metrics["tracking_rotation_error_deg"] = base::Distribution(rot);
  metrics["tracking_translation_error_mm"] = base::Distribution(trans);
  metrics["ring_error_mm"] = base::Distribution(ring_mm);
  metrics["ring_error_px"] = base::Distribution(ring_px);
  for (const auto& [key, v] : cut_view) metrics["cut_view_ray_miss_" + key + "_mm"] = base::Distribution(v);
  for (const auto& [key, v] : cut_ring) metrics["cut_ring_miss_" + key + "_mm"] = base::Distribution(v);
}

}  // namespace

namespace {

// Truth poses against the videos: the organ rendered under each checked exploration frame's
// truth pose against the red organ pixels of the recorded frame — the silhouettes' overlap
// (reported) and the outlines' distance (decides, see below) — and one truth pose per frame of
// every video (right eyes through the stereo calibration).
void CheckTruthAgainstVideos(const fs::path& case_dir, const io::CaseManifest& m, const io::Calibration& calibration,
                             const geometry::TriMesh& organ,
                             const std::function<const std::vector<Eigen::Isometry3d>&(const std::string&)>& truth,
                             const EvaluateOptions& options, const base::Progress& progress, EvaluateResult* out) {
  EvaluateResult& r = *out;
  auto& metrics = r.metrics;
  // Every video with its eye: the right eye's truth pose is the stereo extrinsics composed with
  // the left's (camera_from_scene is the left camera's).
  struct EyeVideo {
    std::string name, rel, poses;
    const io::CameraIntrinsics* intrinsics;
    Eigen::Isometry3d from_left = Eigen::Isometry3d::Identity();
  };
  Eigen::Isometry3d right_from_left = Eigen::Isometry3d::Identity();
  if (calibration.is_stereo()) {
    right_from_left.linear() = calibration.stereo->right_from_left_R;
    right_from_left.translation() = calibration.stereo->right_from_left_t;
  }
  std::vector<EyeVideo> videos = {{"exploration", m.exploration_video, "exploration", &calibration.left},
                                  {"live", m.live_video, "live", &calibration.left}};
  if (!m.exploration_video_right.empty() || !m.live_video_right.empty()) {
    if (!calibration.is_stereo()) {
      throw base::FormatError((case_dir / m.calibration).string(), "has no right camera, but case.json names right-eye videos");
    }
    videos.push_back({"exploration_right", m.exploration_video_right, "exploration", &*calibration.right, right_from_left});
    videos.push_back({"live_right", m.live_video_right, "live", &*calibration.right, right_from_left});
  }
  std::vector<double> ious, outline_px;
  struct FrameCheck {
    std::string video;
    int frame;
    double value;
  };
  std::vector<FrameCheck> outline_frames;
  int mismatched = 0;
  for (const EyeVideo& eye : videos) {
    const std::string& name = eye.name;
    const std::string& rel = eye.rel;
    if (rel.empty()) continue;
    const geometry::PinholeCamera cam = io::ToPinhole(*eye.intrinsics);
    const geometry::LensDistortion lens(eye.intrinsics->K, eye.intrinsics->distortion, cam.width, cam.height);
    std::vector<Eigen::Isometry3d> poses = truth(eye.poses);
    for (auto& T : poses) T = eye.from_left * T;
    r.inputs.push_back(m.ground_truth + "/" + eye.poses + "_camera_from_scene.csv");
    io::VideoReader video = io::VideoReader::OpenFile(case_dir / rel);
    r.inputs.push_back(rel);
    if (static_cast<std::int64_t>(poses.size()) != video.info().frame_count) {
      ++mismatched;
      r.problems.push_back(name + ": " + std::to_string(poses.size()) + " truth poses for " +
                           std::to_string(video.info().frame_count) + " frames");
    }
    if (eye.poses != "exploration") continue;  // the live video has tools over the organ
    geometry::RenderBuffers b;
    for (int k = 0; k < options.frames_per_video; ++k) {
      progress.Report(static_cast<double>(k) / options.frames_per_video, "checking truth poses");
      const int frame = static_cast<int>((poses.size() - 1) * k / std::max(1, options.frames_per_video - 1));
      video.Seek(frame);
      cv::Mat img;
      if (!video.Read(&img)) break;
      geometry::Rasterize(organ, poses[frame], cam, &b);
      cv::Mat mask(cam.height, cam.width, CV_8UC3, cv::Scalar(0, 0, 0));
      for (int y = 0; y < cam.height; ++y)
        for (int x = 0; x < cam.width; ++x)
          if (b.covered(x, y)) mask.at<cv::Vec3b>(y, x) = cv::Vec3b(255, 255, 255);
      cv::Mat rendered;
      cv::cvtColor(lens.Apply(mask), rendered, cv::COLOR_BGR2GRAY);
      // The organ's capsule is deep red (R > 2.6 G; the neighbouring tissue is about 2 G, fat
      // 1.4 G). Thin red vessels of the surroundings are
      // removed by an opening; both masks are compared where the image is lit (R > 40), as the
      // grazing rim and the field stop are dark in the video.
      cv::Mat f;
      img.convertTo(f, CV_32FC3);
      std::vector<cv::Mat> ch;
      cv::split(f, ch);
      const cv::Mat lit = ch[2] > 40;
      cv::Mat red = (ch[2] > 2.6 * ch[1]) & lit;
      cv::morphologyEx(red, red, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(9, 9)));
      const cv::Mat organ_px = (rendered > 127) & lit;
      const double inter = cv::countNonZero(red & organ_px);
      const double uni = cv::countNonZero(red | organ_px);
      if (uni > 0) ious.push_back(inter / uni);
      // The outlines: the rendered silhouette's, against the nearest edge of the red organ
      // pixels. Highlights and the lit centre of a frontal view wash the capsule's red out and
      // punch holes into the red area (seed 5: IoU 0.67 at a correct pose), but they never move
      // the organ's outline, which a wrong pose does.
      {
        const cv::Mat organ_bin = rendered > 127;
        cv::Mat eroded;
        cv::erode(organ_bin, eroded, cv::Mat());
        const cv::Mat rendered_edge = organ_bin & ~eroded;
        cv::erode(red, eroded, cv::Mat());
        const cv::Mat red_edge = red & ~eroded;
        cv::Mat dist;
        cv::distanceTransform(~red_edge, dist, cv::DIST_L2, 3);
        std::vector<double> d;
        const int border = 12;  // the image border and the field stop cut the outline
        for (int y = border; y < dist.rows - border; ++y)
          for (int x = border; x < dist.cols - border; ++x)
            if (rendered_edge.at<unsigned char>(y, x) && lit.at<unsigned char>(y, x)) d.push_back(dist.at<float>(y, x));
        if (d.size() >= 50) {
          outline_px.push_back(base::Median(d));
          outline_frames.push_back({name, frame, outline_px.back()});
        }
      }
    }
  }
  metrics["truth_pose_frame_mismatches"] = mismatched;
  metrics["truth_videos"] = static_cast<int>(std::count_if(videos.begin(), videos.end(),
                                                           [](const EyeVideo& v) { return !v.rel.empty(); }));

  // The silhouette overlap is reported; the outline decides. Measured at correct poses (seeds
  // 1, 2, 3, 5; 24 frames each): outline medians ≤ 5.5 px while the IoU fell to 0.67 where the
  // lit centre of a frontal view is not red enough; a 1° rotation of the truth pose gives
  // 6–15 px (and IoUs still up to 0.96).
  metrics["truth_video_silhouette_iou"] = base::Distribution(ious);
  metrics["truth_video_outline_px"] = base::Distribution(outline_px);
  std::string wrong;
  for (const FrameCheck& c : outline_frames) {
    if (c.value <= options.max_outline_px) continue;
    char buf[96];
    std::snprintf(buf, sizeof(buf), "%s%s frame %d (%.1f px)", wrong.empty() ? "" : ", ", c.video.c_str(), c.frame,
                  c.value);
    wrong += buf;
  }
  if (!wrong.empty()) {
    r.problems.push_back("a truth pose does not match its video frame: the organ's outline under the truth pose "
                         "lies more than " + std::to_string(static_cast<int>(options.max_outline_px)) +
                         " px (median) from the organ's edge in " + wrong);
  }
}

// True guidance rings: on the true organ surface, and as many as tumours × ports.
void CheckTruthRings(const fs::path& gt, const std::string& gt_rel, const geometry::SurfaceQuery& organ_query,
                     EvaluateResult* out) {
  EvaluateResult& r = *out;
  auto& metrics = r.metrics;
  if (fs::exists(gt / "rings.json")) {
    r.inputs.push_back(gt_rel + "/rings.json");
    const json rings = ReadTruthJson(gt / "rings.json");
    std::vector<double> off;
    int drawn = 0, unreachable = 0;
    InTruthFile(gt / "rings.json", [&] {
      for (const json& ring : rings.value("rings", json::array())) {
        if (ring.value("status", "") != "ok" && ring.value("status", "") != "blocked") ++unreachable;
        for (const json& loop : ring.value("loops", json::array())) {
          ++drawn;
          for (const json& q : loop) {
            off.push_back(organ_query.Distance(Eigen::Vector3d(q.at(0).get<double>(), q.at(1).get<double>(), q.at(2).get<double>())));
          }
        }
      }
    });
    metrics["truth_ring_loops"] = drawn;
    metrics["truth_rings_unreachable"] = unreachable;
    metrics["truth_ring_off_organ_mm"] = base::Distribution(off);
    if (!off.empty() && *std::max_element(off.begin(), off.end()) > 0.1) {
      r.problems.push_back("a true guidance ring leaves the true organ surface (by " +
                           std::to_string(*std::max_element(off.begin(), off.end())) + " mm)");
    }
  }
}

// The reconstruction: posed keyframes, and the cloud's shape after a similarity alignment of the
// SfM camera centres to the true ones (SfM has no scale); for stereo, the scale it measured.
void EvaluateReconstruction(const fs::path& case_dir, const Eigen::Matrix3d& K,
                            const std::vector<recon::KeyframeRecord>& keyframes,
                            const std::vector<Eigen::Isometry3d>& exploration, const std::vector<double>& exploration_times,
                            const geometry::SurfaceQuery& organ_query, EvaluateResult* out) {
  EvaluateResult& r = *out;
  auto& metrics = r.metrics;
  r.inputs.push_back("keyframes/keyframes.json");
  metrics["keyframes_posed"] = static_cast<int>(keyframes.size());
  Eigen::Matrix3Xd sfm_c(3, keyframes.size()), true_c(3, keyframes.size());
  int n = 0;
  for (const auto& k : keyframes) {
    if (k.frame < 0 || k.frame >= static_cast<int>(exploration.size())) continue;
    sfm_c.col(n) = k.camera_from_world.inverse().translation();
    true_c.col(n) = exploration[k.frame].inverse().translation();
    ++n;
  }
  {
    // The keyframes' SfM trajectory: APE after a similarity alignment (SfM has no scale).
    std::vector<Eigen::Isometry3d> est, truth;
    std::vector<double> times;
    for (const auto& k : keyframes) {
      if (k.frame < 0 || k.frame >= static_cast<int>(exploration.size())) continue;
      est.push_back(k.camera_from_world);
      truth.push_back(exploration[k.frame]);
      times.push_back(k.frame < static_cast<int>(exploration_times.size()) ? exploration_times[k.frame] : 0.0);
    }
    std::vector<int> order(est.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return times[a] < times[b]; });
    std::vector<Eigen::Isometry3d> e2, t2;
    std::vector<double> s2;
    for (int i : order) {
      e2.push_back(est[i]);
      t2.push_back(truth[i]);
      s2.push_back(times[i]);
    }
    const metrics::TrajectoryError te = metrics::CompareTrajectories(e2, t2, s2, true);
    if (te.poses > 0) metrics["keyframe_trajectory"] = TrajectoryJson(te, "similarity");
  }
  {
    // The direct odometry's every-frame trajectory (reconstruct --poses direct): APE after a
    // rigid alignment (it is in mm).
    const fs::path traj = case_dir / "keyframes" / "trajectory.csv";
    if (fs::exists(traj)) {
      std::vector<Eigen::Isometry3d> est, truth;
      std::vector<double> times;
      for (const io::PoseRow& row : io::ReadPoseCsv(traj)) {
        if (row.frame < 0 || row.frame >= static_cast<int>(exploration.size())) continue;
        est.push_back(row.camera_from_scene);
        truth.push_back(exploration[row.frame]);
        times.push_back(row.frame < static_cast<int>(exploration_times.size()) ? exploration_times[row.frame] : row.time_s);
      }
      r.inputs.push_back("keyframes/trajectory.csv");
      const metrics::TrajectoryError te = metrics::CompareTrajectories(est, truth, times, false);
      if (te.poses > 0) metrics["odometry_trajectory"] = TrajectoryJson(te, "rigid");
      metrics["odometry_frames_tracked"] = static_cast<int>(est.size());
    }
  }
  // The coloured lesion (localize, issue 18 item 6): its triangulated centre against the true
  // one, through the same similarity alignment of the keyframe cameras.
  const fs::path lesion_path = case_dir / "lesion" / "lesion.json";
  const fs::path truth_path = case_dir / "ground_truth" / "truth.json";
  const json truth_json = fs::exists(lesion_path) && fs::exists(truth_path)
                              ? json::parse(base::ReadFileBytes(truth_path), nullptr, false)
                              : json();
  if (n >= 3 && truth_json.is_object() && truth_json.contains("lesion")) {
    const json lj = json::parse(base::ReadFileBytes(lesion_path), nullptr, false);
    if (!lj.is_object() || !lj.contains("centre_world") || lj["centre_world"].size() != 3) {
      r.problems.push_back(lesion_path.string() + ": no centre_world");
    } else {
      const Eigen::Matrix4d scene_from_sfm = metrics::FitSimilarity(sfm_c.leftCols(n), true_c.leftCols(n)).Matrix();
      const Eigen::Vector3d c(lj["centre_world"][0].get<double>(), lj["centre_world"][1].get<double>(), lj["centre_world"][2].get<double>());
      const auto& t = truth_json["lesion"]["centre_mm"];
      const Eigen::Vector3d truth(t[0].get<double>(), t[1].get<double>(), t[2].get<double>());
      metrics["lesion_error_mm"] = ((scene_from_sfm * c.homogeneous()).head<3>() - truth).norm();
      // In each keyframe's camera, the estimate through its own pose (scaled by the alignment's
      // scale), the truth through the true pose: the error guidance would see, free of the
      // global alignment's.
      const double scale = std::cbrt(scene_from_sfm.topLeftCorner<3, 3>().determinant());
      std::vector<double> in_cameras;
      for (const auto& k : keyframes) {
        if (k.frame < 0 || k.frame >= static_cast<int>(exploration.size())) continue;
        in_cameras.push_back((scale * (k.camera_from_world * c) - exploration[k.frame] * truth).norm());
      }
      if (!in_cameras.empty()) metrics["lesion_error_keyframes_mm"] = base::Distribution(in_cameras);
      r.inputs.push_back("lesion/lesion.json");
    }
  }
  const fs::path cloud_path = case_dir / "cloud" / "dense.ply";
  if (n >= 3 && fs::exists(cloud_path)) {
    const Eigen::Matrix4d scene_from_sfm = metrics::FitSimilarity(sfm_c.leftCols(n), true_c.leftCols(n)).Matrix();
    const Eigen::Matrix3Xd aligned = (scene_from_sfm * sfm_c.leftCols(n).colwise().homogeneous()).topRows(3);
    // A stereo reconstruction knows its scale: compare it with the alignment's.
    const double stereo_scale = recon::ReadKeyframeCamera(case_dir, K).stereo_scale;
    const double aligned_scale = std::cbrt(scene_from_sfm.topLeftCorner<3, 3>().determinant());
    metrics["sfm_aligned_scale_mm_per_unit"] = aligned_scale;
    if (stereo_scale > 0) metrics["stereo_scale_error"] = std::abs(stereo_scale / aligned_scale - 1.0);
    metrics["cloud_alignment_rms_mm"] = std::sqrt((aligned - true_c.leftCols(n)).colwise().squaredNorm().mean());
    const io::PointCloud cloud = io::ReadPointCloud(cloud_path);
    r.inputs.push_back("cloud/dense.ply");
    // The phantom's tray is the plane z = −0.05 mm of the scene; tray points beside the organ's
    // base are within 5 mm of it too, so the error is also given without them.
    std::vector<double> errors, above_tray;
    for (Eigen::Index i = 0; i < cloud.points.rows(); ++i) {
      const Eigen::Vector3d q = (scene_from_sfm * cloud.points.row(i).transpose().homogeneous()).head<3>();
      const double d = organ_query.Distance(q);
      if (d > 5.0) continue;
      errors.push_back(d);
      if (q.z() > 1.5) above_tray.push_back(d);
    }
    metrics["cloud_error_mm"] = base::Distribution(errors);
    metrics["cloud_error_above_tray_mm"] = base::Distribution(above_tray);
    metrics["cloud_organ_points"] = static_cast<int>(errors.size());
    metrics["cloud_off_organ_fraction"] = cloud.size() ? 1.0 - static_cast<double>(errors.size()) / cloud.size() : 0.0;
  }
}

}  // namespace

namespace {

// roi-track's point of interest (issue 19 item 3) against the truth: the organ's surface point
// under the clicked pixel in the reference frame (the ray through the undistorted pixel, first
// hit on the true intra-operative organ), carried into every later frame by the true live
// camera poses (the tissue of a phantom's live video is still; the camera moves).
void EvaluateRoiTrack(const fs::path& case_dir, const io::Calibration& calibration, const geometry::TriMesh& rest_organ,
                      const io::TissueMotion& motion, const std::vector<Eigen::Isometry3d>& live, EvaluateResult* r) {
  const fs::path meta_path = case_dir / "roi" / "roi.json";
  const fs::path csv = case_dir / "roi" / "track.csv";
  if (!fs::exists(meta_path) || !fs::exists(csv)) return;
  const json meta = ReadTruthJson(meta_path);
  int frame = 0;
  Eigen::Vector2d px;
  try {
    frame = meta.at("frame").get<int>();
    px = Eigen::Vector2d(meta.at("point_px").at(0).get<double>(), meta.at("point_px").at(1).get<double>());
  } catch (const json::exception& e) {
    throw base::FormatError(meta_path.string(), std::string("field frame or point_px: ") + e.what());
  }
  r->inputs.push_back("roi/roi.json");
  r->inputs.push_back("roi/track.csv");
  if (frame < 0 || frame >= static_cast<int>(live.size())) {
    r->problems.push_back("roi/roi.json: frame " + std::to_string(frame) + " has no true live pose");
    return;
  }
  std::vector<cv::Point2d> in{{px.x(), px.y()}}, out;
  cv::undistortPoints(in, out, io::CameraMatrix(calibration.left), io::DistortionRow(calibration.left));
  const Eigen::Isometry3d scene_from_camera = live[frame].inverse();
  // The organ as it is in the click's frame (a moving phantom's tissue moves under the camera).
  geometry::TriMesh organ = rest_organ;
  organ.V = motion.Moved(rest_organ.V, frame);
  Eigen::Vector3d hit;
  if (!geometry::FirstHit(organ, scene_from_camera.translation(), scene_from_camera * Eigen::Vector3d(out[0].x, out[0].y, 1.0),
                          &hit)) {
    r->problems.push_back("roi/roi.json: the point of interest is not on the organ (no truth to compare with)");
    return;
  }
  const Eigen::Vector3d material = motion.Rest(hit, frame);
  std::vector<double> errors, depth;
  int rows = 0;
  for (const track::RoiTrackRow& row : track::ReadRoiTrack(csv)) {
    ++rows;
    if (!row.poi_valid || row.frame < 0 || row.frame >= static_cast<int>(live.size())) continue;
    const Eigen::Vector3d truth = live[row.frame] * motion.Moved(material, row.frame);
    errors.push_back((row.poi_mm - truth).norm());
    depth.push_back(std::abs(row.poi_mm.z() - truth.z()));
  }
  r->metrics["roi_poi_error_mm"] = base::Distribution(errors);
  r->metrics["roi_poi_depth_error_mm"] = base::Distribution(depth);
  r->metrics["roi_poi_frames"] = static_cast<int>(errors.size());
  r->metrics["roi_frames"] = rows;
}

// The safety volume (issue 19 item 2) against the truth of its area (safety_truth.h), as seed 000
// §3 measures it: per frame the overlap φ = |SV ∩ GT| / |SV ∪ GT| of the volume's projection with
// the area's true visible pixels, normalised by the area frame's φ (the volume covers more than the
// area by design); TP: the area is visible and φ reaches the threshold; FN: visible otherwise;
// FP: the area is not visible (out of view, blacked out, under 25 % of its drawn size) but a
// volume is shown. Precision and recall are averaged over thresholds 0, 0.01, …, 1 (the AUC of the
// seed's curves). The carried surface's distance to the true organ and the gauge's distance
// against the true tip-to-area distance (when ground_truth/tool_tips.csv exists) complete it.
void EvaluateSafety(const fs::path& case_dir, const fs::path& gt, const io::Calibration& calibration,
                    const geometry::TriMesh& organ, const geometry::SurfaceQuery& rest_organ_query,
                    const io::TissueMotion& motion, const std::vector<Eigen::Isometry3d>& live, EvaluateResult* r) {
  const fs::path csv = case_dir / "safety" / "track.csv";
  const fs::path area_path = case_dir / "safety" / "area.json";
  const fs::path meta_path = case_dir / "safety" / "safety.json";
  if (!fs::exists(csv) || !fs::exists(area_path) || !fs::exists(meta_path)) return;
  const track::SafetyArea area = track::ReadSafetyArea(area_path);
  const json meta = ReadTruthJson(meta_path);
  const std::string shape = meta.value("shape", std::string("ellipsoid"));
  r->inputs.push_back("safety/track.csv");
  if (area.frame >= static_cast<int>(live.size())) {
    r->problems.push_back("safety/area.json: frame " + std::to_string(area.frame) + " has no true live pose");
    return;
  }
  const std::map<int, double> visible = fs::exists(gt / "visible_fraction.csv")
                                            ? ReadVisibility(gt / "visible_fraction.csv", "live")
                                            : std::map<int, double>{};
  SafetyTruth truth(organ, calibration);
  // A moving phantom: the organ as it is in each frame asked for (the area's faces are the
  // material patch the operator drew on).
  auto move_to = [&](int frame) {
    if (motion.moving()) truth.SetShape(motion.Moved(organ.V, frame));
  };
  move_to(area.frame);
  truth.SetArea(area.polygon, live[area.frame]);
  if (truth.faces().empty()) {
    r->problems.push_back("safety/area.json: the safety area is not on the organ (no truth to compare with)");
    return;
  }
  const geometry::TriMesh patch = truth.Patch();
  const geometry::SurfaceQuery rest_patch_query(patch);
  const cv::Size size(calibration.left.width, calibration.left.height);
  const cv::Mat K = io::CameraMatrix(calibration.left), D = io::DistortionRow(calibration.left);
  const int reference_pixels = cv::countNonZero(truth.Mask(live[area.frame]));
  track::ToolTips tips;
  if (fs::exists(gt / "tool_tips.csv")) tips = track::ReadToolTips(gt / "tool_tips.csv");
  std::map<int, std::vector<Eigen::Vector3d>> clouds;  // reconstruction frame → points
  auto cloud = [&](int frame) -> const std::vector<Eigen::Vector3d>& {
    auto it = clouds.find(frame);
    if (it != clouds.end()) return it->second;
    return clouds.emplace(frame, track::ReadSafetyCloud(case_dir, frame)).first->second;
  };
  struct FrameScore {
    bool visible = false, shown = false;
    double phi = 0.0;
  };
  std::vector<FrameScore> scores;
  double phi_reference = 0.0;
  std::vector<double> surface_error, gauge_error;
  int rows = 0;
  for (const track::SafetyTrackRow& row : track::ReadSafetyTrack(csv)) {
    ++rows;
    if (row.frame < 0 || row.frame >= static_cast<int>(live.size())) continue;
    const Eigen::Isometry3d& T = live[row.frame];
    FrameScore s;
    auto vis = visible.find(row.frame);
    const bool blackout = vis != visible.end() && vis->second <= 0.0;
    move_to(row.frame);
    const cv::Mat gt_mask = blackout ? cv::Mat::zeros(size, CV_8U) : truth.Mask(T);
    // The true surfaces of this frame.
    std::unique_ptr<geometry::SurfaceQuery> moved_organ, moved_patch;
    auto organ_query = [&]() -> const geometry::SurfaceQuery& {
      if (!motion.moving()) return rest_organ_query;
      if (!moved_organ) {
        geometry::TriMesh m = organ;
        m.V = motion.Moved(organ.V, row.frame);
        moved_organ = std::make_unique<geometry::SurfaceQuery>(m);
      }
      return *moved_organ;
    };
    auto patch_query = [&]() -> const geometry::SurfaceQuery& {
      if (!motion.moving()) return rest_patch_query;
      if (!moved_patch) moved_patch = std::make_unique<geometry::SurfaceQuery>(truth.Patch());
      return *moved_patch;
    };
    const int gt_pixels = cv::countNonZero(gt_mask);
    s.visible = gt_pixels >= 0.25 * reference_pixels && gt_pixels > 0;
    s.shown = row.volume_frame >= 0;
    Eigen::Isometry3d current_from_volume(row.current_from_volume);
    if (s.shown) {
      cv::Mat sv;
      if (shape == "offset") {
        std::vector<cv::Point3f> p3;
        for (const auto& p : cloud(row.volume_frame)) {
          const Eigen::Vector3d q = current_from_volume * p;
          if (q.z() > 1.0) p3.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
        }
        sv = cv::Mat::zeros(size, CV_8U);
        if (!p3.empty()) {
          std::vector<cv::Point2f> px;
          cv::projectPoints(p3, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, D, px);
          for (const auto& p : px)
            if (p.x >= 0 && p.y >= 0 && p.x < size.width && p.y < size.height) cv::circle(sv, p, 3, cv::Scalar(255), cv::FILLED);
          cv::morphologyEx(sv, sv, cv::MORPH_CLOSE, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(9, 9)));
        }
      } else {
        sv = track::ProjectEllipsoid(row.centre, row.axes, row.radii, K, D, size);
      }
      if (gt_pixels > 0) {
        cv::Mat inter, uni;
        cv::bitwise_and(sv, gt_mask, inter);
        cv::bitwise_or(sv, gt_mask, uni);
        const int u = cv::countNonZero(uni);
        s.phi = u > 0 ? static_cast<double>(cv::countNonZero(inter)) / u : 0.0;
      }
      // The carried surface against the true organ (every 5th frame, ≤ 300 points).
      if (s.visible && (row.frame - area.frame) % 5 == 0) {
        const std::vector<Eigen::Vector3d>& pts = cloud(row.volume_frame);
        const std::size_t stride = std::max<std::size_t>(1, pts.size() / 300);
        const Eigen::Isometry3d scene_from_volume = T.inverse() * current_from_volume;
        for (std::size_t i = 0; i < pts.size(); i += stride) surface_error.push_back(organ_query().Distance(scene_from_volume * pts[i]));
      }
      // The gauge against the true distance from each tip to the area's true surface.
      auto it = tips.find(row.frame);
      if (it != tips.end()) {
        for (const auto& [tool, tip] : it->second) {
          auto measured = row.tools.find(tool);
          if (measured == row.tools.end()) continue;
          const double true_distance = patch_query().Distance(T.inverse() * tip);
          if (true_distance <= 40.0) gauge_error.push_back(std::abs(measured->second.second - true_distance));
        }
      }
    }
    if (row.frame == area.frame) phi_reference = s.phi;
    scores.push_back(s);
  }
  if (phi_reference <= 0.0) {
    r->problems.push_back("safety/track.csv: the volume does not overlap the safety area in its own frame");
    return;
  }
  double precision_sum = 0.0, recall_sum = 0.0;
  constexpr int kSteps = 100;
  for (int k = 0; k <= kSteps; ++k) {
    const double threshold = static_cast<double>(k) / kSteps;
    int tp = 0, fp = 0, fn = 0;
    for (const FrameScore& s : scores) {
      if (s.visible) {
        (s.shown && std::min(1.0, s.phi / phi_reference) >= threshold ? tp : fn) += 1;
      } else if (s.shown) {
        ++fp;
      }
    }
    const double w = (k == 0 || k == kSteps) ? 0.5 : 1.0;  // the trapezoid rule
    precision_sum += w * (tp + fp > 0 ? static_cast<double>(tp) / (tp + fp) : 1.0);
    recall_sum += w * (tp + fn > 0 ? static_cast<double>(tp) / (tp + fn) : 1.0);
  }
  int visible_frames = 0, shown_frames = 0, false_shown = 0;
  for (const FrameScore& s : scores) {
    visible_frames += s.visible;
    shown_frames += s.shown;
    false_shown += !s.visible && s.shown;
  }
  r->metrics["safety_precision"] = precision_sum / kSteps;
  r->metrics["safety_recall"] = recall_sum / kSteps;
  r->metrics["safety_reference_overlap"] = phi_reference;
  r->metrics["safety_frames"] = rows;
  r->metrics["safety_frames_visible"] = visible_frames;
  r->metrics["safety_frames_shown"] = shown_frames;
  r->metrics["safety_frames_shown_not_visible"] = false_shown;
  r->metrics["safety_volume_error_mm"] = base::Distribution(surface_error);
  if (!gauge_error.empty()) r->metrics["safety_gauge_error_mm"] = base::Distribution(gauge_error);
}

// A CalculiX truth (issue 11) is plausible: |J − 1| p95 ≤ 0.05 (nearly incompressible tissue),
// the solver's relative residual ≤ 1 %, the largest surface displacement within [3, 25] mm
// (a push too small to matter, or more than tissue takes). Its figures become truth_* metrics.
void CheckFemTruth(const json& truth, const fs::path& truth_path, EvaluateResult* r) {
  if (!truth.is_object() || !truth.contains("deformation") || truth["deformation"].value("model", std::string()) != "fem") return;
  InTruthFile(truth_path, [&] {
    const json& checks = truth["deformation"].at("checks");
    for (const char* key : {"truth_volume_change", "truth_equilibrium_residual", "truth_surface_displacement_mm",
                            "truth_tumour_displacement_mm"})
      r->metrics[key] = checks.at(key);
    const double dj = checks.at("truth_volume_change").at("p95").get<double>();
    const double residual = checks.at("truth_equilibrium_residual").get<double>();
    const double moved = checks.at("truth_surface_displacement_mm").at("max").get<double>();
    if (dj > 0.05) r->problems.push_back("the FEM truth changes volume: |J - 1| p95 " + std::to_string(dj) + " > 0.05");
    if (residual > 0.01) r->problems.push_back("the FEM truth is not in equilibrium: relative residual " + std::to_string(residual));
    if (moved < 3.0 || moved > 25.0)
      r->problems.push_back("the FEM truth's largest surface displacement " + std::to_string(moved) + " mm is outside [3, 25] mm");
  });
}

}  // namespace

EvaluateResult RunEvaluate(const fs::path& case_dir, const EvaluateOptions& options,
                           const base::Progress& progress) {
  base::CheckOptions(options, "evaluate");
  const io::CaseManifest m = io::LoadCase(case_dir);
  if (m.ground_truth.empty()) {
    throw base::InputError((case_dir / "case.json").string() + ": the case has no ground_truth (only phantoms do)");
  }
  const fs::path gt = case_dir / m.ground_truth;
  EvaluateResult r;
  auto& metrics = r.metrics;
  // Truth surfaces: closed, tumours inside the organ.
  const io::MeshFile organ_file = io::ReadMesh(gt / "organ.vtp");
  const geometry::TriMesh& organ = organ_file.mesh;
  r.inputs.push_back(m.ground_truth + "/organ.vtp");
  const geometry::SurfaceQuery organ_query(organ);
  int surfaces = 1, closed = geometry::AnalyzeMesh(organ).closed ? 1 : 0, inside = 0, tumours = 0;
  for (std::size_t i = 0; i < m.tumours.size(); ++i) {
    const std::string name = io::StructureFileName("tumour", i);
    if (!fs::exists(gt / name)) continue;
    const auto t = io::ReadMesh(gt / name).mesh;
    ++tumours;
    ++surfaces;
    closed += geometry::AnalyzeMesh(t).closed;
    bool all = true;
    for (Eigen::Index v = 0; v < t.V.rows() && all; ++v) all = organ_query.Inside(t.V.row(v).transpose());
    inside += all;
    if (!all) r.problems.push_back(std::string(name) + " is not inside the truth organ");
  }
  metrics["truth_surfaces"] = surfaces;
  metrics["truth_surfaces_closed"] = closed;
  metrics["truth_tumours_inside_organ"] = inside;
  metrics["truth_tumours"] = tumours;
  if (closed != surfaces) r.problems.push_back("a truth surface is not closed");

  // How much the deformation matters: the best rigid fit of the pre-operative organ to the true
  // intra-operative one (least squares over the known vertex correspondence, Kabsch — what no
  // rigid registration can beat), and the tumour centroid errors it leaves.
  const auto preop_it = organ_file.point_data.find("preop_position");
  const fs::path truth_path = gt / "truth.json";
  const json truth_json = fs::exists(truth_path) ? ReadTruthJson(truth_path) : json();
  if (preop_it != organ_file.point_data.end() && preop_it->second.cols() == 3 && fs::exists(truth_path)) {
    const Eigen::Isometry3d fit = reg::RigidFit(preop_it->second, organ.V);  // scene_from_preop
    std::vector<double> errors;
    if (truth_json.is_object()) InTruthFile(truth_path, [&] {
      for (const json& tj : truth_json.value("tumours", json::array())) {
        if (!tj.contains("centroid_preop_mm") || !tj.contains("centroid_scene_mm")) continue;
        const Eigen::Vector3d a(tj["centroid_preop_mm"][0].get<double>(), tj["centroid_preop_mm"][1].get<double>(), tj["centroid_preop_mm"][2].get<double>());
        const Eigen::Vector3d b(tj["centroid_scene_mm"][0].get<double>(), tj["centroid_scene_mm"][1].get<double>(), tj["centroid_scene_mm"][2].get<double>());
        errors.push_back((fit * a - b).norm());
      }
    });
    r.inputs.push_back(m.ground_truth + "/truth.json");
    metrics["truth_rigid_fit_tumour_error_mm"] = base::Distribution(errors);
  }
  CheckFemTruth(truth_json, truth_path, &r);

  const io::Calibration calibration = io::ReadCalibration(case_dir / m.calibration);
  // Truth trajectories, each read once (the keyframe checks below reuse the exploration one).
  std::map<std::string, std::vector<Eigen::Isometry3d>> truth_poses;
  auto truth = [&](const std::string& video) -> const std::vector<Eigen::Isometry3d>& {
    auto it = truth_poses.find(video);
    if (it == truth_poses.end()) it = truth_poses.emplace(video, ReadPoses(gt / (video + "_camera_from_scene.csv"))).first;
    return it->second;
  };
  CheckTruthAgainstVideos(case_dir, m, calibration, organ, truth, options, progress, &r);
  CheckTruthRings(gt, m.ground_truth, organ_query, &r);
  // ---- Reconstruction (when the case has one).
  const bool have_keyframes = fs::exists(case_dir / "keyframes" / "keyframes.json");
  const std::vector<recon::KeyframeRecord> keyframes =
      have_keyframes ? recon::ReadKeyframes(case_dir) : std::vector<recon::KeyframeRecord>{};
  if (have_keyframes) {
    std::vector<double> times;
    for (const io::PoseRow& row : io::ReadPoseCsv(gt / "exploration_camera_from_scene.csv")) {
      if (row.frame >= static_cast<int>(times.size())) times.resize(row.frame + 1, 0.0);
      times[row.frame] = row.time_s;
    }
    EvaluateReconstruction(case_dir, calibration.left.K, keyframes, truth("exploration"), times, organ_query, &r);
  }

  // A moving phantom's periodic tissue motion (issue 19 item 4): the stereo seeds' truth moves with it.
  const io::TissueMotion motion = io::ReadCaseTissueMotion(gt);
  if (motion.moving()) {
    r.inputs.push_back(m.ground_truth + "/tissue_motion.json");
    metrics["tissue_motion"] = io::ToString(motion.kind);
  }
  if (calibration.is_stereo() && fs::exists(case_dir / "roi" / "track.csv")) {
    EvaluateRoiTrack(case_dir, calibration, organ, motion, truth("live"), &r);
  }
  if (calibration.is_stereo() && fs::exists(case_dir / "safety" / "track.csv")) {
    EvaluateSafety(case_dir, gt, calibration, organ, organ_query, motion, truth("live"), &r);
  }

  // ---- Registration (when the case has one), and its rigid baseline: the tumours and the organ
  // under each posed keyframe's estimated pose (R_i, s·t_i) against the truth under that frame's
  // true camera_from_scene (DESIGN.md §6), so errors of s and of the poses count.
  std::vector<Eigen::Vector3d> truth_centroids;
  std::vector<std::string> names;
  InTruthFile(truth_path, [&] {
    for (const json& tj : truth_json.is_object() ? truth_json.value("tumours", json::array()) : json::array()) {
      const json& c = tj.at("centroid_scene_mm");
      truth_centroids.emplace_back(c.at(0).get<double>(), c.at(1).get<double>(), c.at(2).get<double>());
      names.push_back(tj.value("name", "T" + std::to_string(names.size() + 1)));
    }
  });
  std::optional<RegisteredScene> registered_scene;  // the deformable result, for tracking below
  if (fs::exists(case_dir / "registration" / "result.json") && have_keyframes) {
    const std::vector<Eigen::Isometry3d>& exploration = truth("exploration");
    for (const bool rigid : {false, true}) {
      if (rigid && !fs::exists(case_dir / "registration" / "rigid" / "result.json")) continue;
      const reg::RegistrationRecord rec = reg::ReadRegistration(case_dir, rigid);
      const std::string prefix = rigid ? "rigid_" : "";
      r.inputs.push_back(rec.dir + "/result.json");
      std::vector<double> all;
      std::vector<std::vector<double>> per(truth_centroids.size());
      std::vector<Eigen::Vector3d> centroids;
      for (std::size_t i = 0; i < truth_centroids.size(); ++i) {
        const fs::path p = case_dir / rec.dir / io::StructureFileName("tumour", i);
        if (!fs::exists(p)) {
          r.problems.push_back(p.string() + " is missing: the registration has fewer tumours than the truth");
          break;
        }
        centroids.push_back(io::ReadMesh(p).mesh.V.colwise().mean().transpose());
      }
      const geometry::TriMesh registered = io::ReadMesh(case_dir / (rec.dir + "/organ.vtp")).mesh;
      std::vector<double> surface;
      const int stride = std::max<int>(1, static_cast<int>(registered.V.rows() / 2000));
      for (const auto& k : keyframes) {
        if (k.frame < 0 || k.frame >= static_cast<int>(exploration.size())) continue;
        Eigen::Isometry3d camera_from_reference = k.camera_from_world;
        camera_from_reference.translation() *= rec.scale;
        const Eigen::Isometry3d& camera_from_scene = exploration[k.frame];
        for (std::size_t i = 0; i < centroids.size(); ++i) {
          const double e = (camera_from_reference * centroids[i] - camera_from_scene * truth_centroids[i]).norm();
          all.push_back(e);
          per[i].push_back(e);
        }
        const Eigen::Isometry3d scene_from_reference = camera_from_scene.inverse() * camera_from_reference;
        for (Eigen::Index v = 0; v < registered.V.rows(); v += stride) {
          surface.push_back(organ_query.Distance(scene_from_reference * Eigen::Vector3d(registered.V.row(v).transpose())));
        }
      }
      metrics[prefix + "tumour_tre_mm"] = base::Distribution(all);
      for (std::size_t i = 0; i < per.size() && i < centroids.size(); ++i) {
        metrics[prefix + "tumour_tre_" + names[i] + "_mm"] = base::Distribution(per[i]);
      }
      metrics[prefix + "surface_error_mm"] = base::Distribution(surface);
      if (metrics.contains("sfm_aligned_scale_mm_per_unit")) {
        metrics[prefix + "registration_scale_error"] = std::abs(rec.scale / metrics["sfm_aligned_scale_mm_per_unit"].get<double>() - 1.0);
      }
      if (!rigid) registered_scene = RegisteredScene{rec, registered, centroids};
    }
  }

  // ---- Tracking and the overlay (when the case's live video was tracked): per live frame, the
  // tracked pose against the truth pose, and the rings and tumours as the surgeon sees them —
  // the registered ones under the tracked pose against the true ones under the true pose, in
  // camera frames (DESIGN.md §6), so registration and tracking errors both count.
  const fs::path poses_path = case_dir / "tracking" / "poses.csv";
  if (fs::exists(poses_path) && registered_scene && fs::exists(gt / "visible_fraction.csv")) {
    const track::TrackSource source = track::ReadTrackSource(case_dir);
    if (source.video != m.live_video) {
      base::LogWarning() << "tracking/poses.csv is of " << source.video
                         << ", not the case's live video (the truth is for that one): tracking not evaluated";
    } else {
      EvaluateTracking(case_dir, m, calibration.left, keyframes, truth("exploration"), truth("live"), *registered_scene,
                       truth_centroids, options, &r);
    }
  }

  r.ok = r.problems.empty();
  r.message = r.ok ? "the case's ground truth is consistent" : r.problems.front();
  progress.Report(1.0, "done");
  return r;
}

}  // namespace resectar::eval
