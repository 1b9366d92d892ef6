#include "core/reg/register_case.h"

#include "core/base/staged_dir.h"
#include "core/base/option_set.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

#include <Eigen/Eigenvalues>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/options.h"
#include "core/base/thread_pool.h"
#include "core/geometry/rasterizer.h"
#include "core/geometry/surface_repair.h"
#include "core/guide/overlay.h"
#include "core/io/image_io.h"
#include "core/io/annotations.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/io/tet_mesh_io.h"
#include "core/recon/crop.h"
#include "core/recon/reconstruct.h"

namespace resectar::reg {

void CaseRegisterOptions::Declare(base::OptionSet& set) {
  RegisterOptions& o = solver;
  set.Enum("terms", o.terms, {{Terms::kBoth, "both"}, {Terms::kPoints, "points"}, {Terms::kContours, "contours"}},
           "data terms: both, points (cloud only), contours (contours only)");
  set.Enum("scale", o.scale, {{ScaleMode::kAuto, "auto"}, {ScaleMode::kFree, "free"}, {ScaleMode::kFixed, "fixed"}},
           "auto (fixed for a stereo reconstruction), free, fixed");
  set.Double("fixed-scale", o.fixed_scale, "mm/unit", "s with --scale fixed (0: the stereo reconstruction's)",
             base::AtLeast(0));
  set.String("preset", o.preset, "organ preset in resources/registration.json (empty: the model's organ type)");
  set.Double("lambda-contour", o.lambda_contour, "", "contour weight (0: the preset's)", base::AtLeast(0));
  set.Double("lambda-internal", o.lambda_internal, "", "final internal-energy weight (0: the preset's)",
             base::AtLeast(0));
  set.Int("levels", o.levels, "", "stiff-to-flexible levels", {1, 12});
  set.Int("iterations", o.iterations_per_level, "", "Gauss-Newton iterations per level", base::AtLeast(1));
  set.Int("max-points", o.max_points, "", "cloud points used (even subsample; 0 = all)", base::AtLeast(0));
  set.Int("finish-points", o.finish_points, "", "cloud points of the final residual statistics and residual map (even subsample; 0 = all)",
          base::AtLeast(0));
  set.InverseFlag("rigid", o.deformable, "only the rigid + scale baseline");
  set.InverseFlag("no-support", o.support,
                  "no support plane (the contact term that holds the organ's lowest surface on the plane fitted to the cloud around it)");
  set.Double("poisson", o.poisson_override, "", "the registration model's Poisson ratio for every tet (0: the model's)", {0, 0.499});
  set.InverseFlag("free-scale-deformable", o.hold_scale_after_rigid,
                  "with a support: let the deformable levels move s too (by default it stays at the rigid stage's)");
  set.InverseFlag("no-multi-start", o.multi_start,
                  "start from the PnP pose only (default: also its flips about the organ's principal axes, the scale ±15 % and PnP "
                  "without the worst-fitting pairs)");
  set.Int("start-iterations", o.start_iterations, "", "rigid iterations per start of the multi-start", {1, 50});
  set.Int("start-keep", o.start_keep, "", "starts that go on after their first iteration (the best scores; 0: all)", {0, 100});
  set.Int("rigid-contour-stride", o.rigid_contour_stride, "", "every k-th contour pixel in the start and rigid stages", {1, 20});
  set.Double("lambda-landmark", o.lambda_landmark, "", "weight of the initialisation pairs' reprojection term (0: off)", {0, 1000});
  set.Double("lambda-support", o.lambda_support, "", "weight of the support contact term (mean contact distance, as the cloud term)",
             {0, 1000});
  set.Flag("ceres-lm", o.ceres_lm, "Ceres' Levenberg-Marquardt instead of Gauss-Newton (comparison)");
  set.InverseFlag("generic-assembly", o.direct_assembly,
                  "the deformable stage through a ceres::Problem per iteration (the older, slower path; comparison)");
  set.InverseFlag("refactor-every-iteration", o.reuse_factor,
                  "factorise the Gauss-Newton system at every iteration (default: once, then conjugate gradients "
                  "preconditioned by that factor, factorising again only when they do not converge)");
  set.Flag("refactor-each-level", o.refactor_each_level,
           "a new factorisation at each level's first iteration too (the older schedule; comparison)");
  set.Int("correspondence-interval", o.correspondence_interval, "",
          "deformable iterations per correspondence search (1: every iteration)", {1, 50});
  set.Double("max-median-mm", o.max_median_point_mm, "mm", "fail when the median cloud distance exceeds this",
             {0.01, 1000});
  set.Double("band", snap.band_px, "px", "how far from a stroke its edge may be (intelligent scissors)", {1, 50});
  set.Int("threads", o.threads, "", "worker threads (0 = all cores)", {0, 256});
}

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

bool NewerThan(const fs::path& a, const fs::path& b) {
  std::error_code ec1, ec2;
  const auto ta = fs::last_write_time(a, ec1), tb = fs::last_write_time(b, ec2);
  return !ec1 && !ec2 && ta >= tb;
}

// The check image of one keyframe: the keyframe, the registered organ's silhouette (green
// tint and outline), the rigid baseline's outline (blue), the tumours (magenta), the operator's
// strokes (thin red) and their snapped fragments (yellow).
// The rigid baseline is seen through its own scale: each result's reference frame is the SfM
// world scaled by that result's s.
// The support plane in the reference frame [mm]: n·y = offset_mm on it.
struct SupportInReference {
  bool found = false;
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  double offset_mm = 0.0;
};

// The contact line: where the organ's surface is kContactLineMm above the support plane (the
// level curve of the height on each face); the parts the camera sees thick, those behind the
// organ (usually all of it: the organ hides where it rests) thin, seen through as the tumours.
constexpr double kContactLineMm = 1.0;
void DrawContactLine(cv::Mat* out, const geometry::TriMesh& organ, const SupportInReference& support,
                     const Eigen::Isometry3d& camera_from_reference, const geometry::PinholeCamera& cam,
                     const geometry::RenderBuffers& depth) {
  const Eigen::VectorXd h = (organ.V * support.normal).array() - support.offset_mm - kContactLineMm;
  // 0: not drawable (behind the camera or out of the image), 1: hidden, 2: seen.
  auto project = [&](const Eigen::Vector3d& y, cv::Point2d* px) {
    const Eigen::Vector3d c = camera_from_reference * y;
    if (c.z() <= 1e-6) return 0;
    const Eigen::Vector2d u = cam.Project(c);
    *px = cv::Point2d(u.x(), u.y());
    const int x = static_cast<int>(std::lround(px->x)), yy = static_cast<int>(std::lround(px->y));
    if (x < 0 || yy < 0 || x >= cam.width || yy >= cam.height) return 0;
    const float d = depth.depth[static_cast<std::size_t>(yy) * cam.width + x];
    return !std::isfinite(d) || c.z() <= d + 1.0 ? 2 : 1;  // 1 mm of slack for the line on the surface
  };
  for (Eigen::Index f = 0; f < organ.F.rows(); ++f) {
    std::vector<Eigen::Vector3d> cross;
    for (int k = 0; k < 3; ++k) {
      const int a = organ.F(f, k), b = organ.F(f, (k + 1) % 3);
      if ((h[a] < 0) == (h[b] < 0)) continue;
      const double t = h[a] / (h[a] - h[b]);
      cross.push_back((1 - t) * organ.V.row(a).transpose() + t * organ.V.row(b).transpose());
    }
    if (cross.size() != 2) continue;
    cv::Point2d p, q;
    const int a = project(cross[0], &p), b = project(cross[1], &q);
    if (a && b) cv::line(*out, p, q, cv::Scalar(255, 255, 0), a == 2 && b == 2 ? 2 : 1, cv::LINE_AA);
  }
}

cv::Mat CheckImage(const cv::Mat& keyframe, const geometry::TriMesh& organ, const std::vector<geometry::TriMesh>& tumours,
                   const Eigen::Isometry3d& camera_from_reference, const geometry::TriMesh& rigid_organ,
                   const Eigen::Isometry3d& camera_from_rigid_reference, const geometry::PinholeCamera& cam,
                   const io::ContourKeyframe* contours, const CheckLayers& layers, const SupportInReference& support) {
  cv::Mat out = keyframe.clone();
  geometry::RasterOptions ro;
  ro.cull_back_faces = true;
  auto mask_of = [&](const geometry::TriMesh& m, const Eigen::Isometry3d& pose) {
    geometry::RenderBuffers b;
    geometry::Rasterize(m, pose, cam, &b, ro);
    cv::Mat mask(cam.height, cam.width, CV_8U, cv::Scalar(0));
    for (int y = 0; y < cam.height; ++y)
      for (int x = 0; x < cam.width; ++x)
        if (b.covered(x, y)) mask.at<unsigned char>(y, x) = 255;
    return mask;
  };
  auto outline = [&](const cv::Mat& mask, const cv::Scalar& colour, int thickness) {
    std::vector<std::vector<cv::Point>> c;
    cv::findContours(mask, c, cv::RETR_LIST, cv::CHAIN_APPROX_NONE);
    cv::drawContours(out, c, -1, colour, thickness, cv::LINE_AA);
  };
  if (layers.organ) {
    const cv::Mat organ_mask = mask_of(organ, camera_from_reference);
    cv::Mat tint = out.clone();
    tint.setTo(cv::Scalar(60, 200, 60), organ_mask);
    cv::addWeighted(out, 0.7, tint, 0.3, 0.0, out);
    outline(organ_mask, cv::Scalar(60, 230, 60), 2);
  }
  if (layers.rigid) outline(mask_of(rigid_organ, camera_from_rigid_reference), cv::Scalar(255, 140, 0), 1);
  for (std::size_t i = 0; layers.tumours && i < tumours.size(); ++i) {
    const geometry::TriMesh& t = tumours[i];
    // Tumours are inside the organ: rendered on their own, i.e. seen through it.
    const cv::Mat mask = mask_of(t, camera_from_reference);
    cv::Mat t2 = out.clone();
    t2.setTo(cv::Scalar(200, 40, 220), mask);
    cv::addWeighted(out, 0.5, t2, 0.5, 0.0, out);
    outline(mask, cv::Scalar(200, 40, 220), 1);
  }
  if (contours) {
    auto draw = [&](const io::Polyline2d& line, const cv::Scalar& colour, int thickness) {
      std::vector<cv::Point> pts;
      for (const auto& p : line) pts.emplace_back(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
      cv::polylines(out, pts, false, colour, thickness, cv::LINE_AA);
    };
    if (layers.strokes)
      for (const auto& s : contours->strokes) draw(s, cv::Scalar(40, 40, 230), 1);
    if (layers.fragments)
      for (const auto& f : contours->fragments) draw(f, cv::Scalar(0, 230, 255), 2);
  }
  if (layers.support && support.found) {
    geometry::RenderBuffers b;
    geometry::Rasterize(organ, camera_from_reference, cam, &b, ro);
    DrawContactLine(&out, organ, support, camera_from_reference, cam, b);
  }
  if (!layers.legend) return out;
  std::vector<std::pair<std::string, cv::Scalar>> legend = {
      {"registered organ", cv::Scalar(60, 230, 60)}, {"rigid baseline", cv::Scalar(255, 140, 0)},
      {"tumours", cv::Scalar(200, 40, 220)},         {"contour fragments", cv::Scalar(0, 230, 255)},
      {"strokes", cv::Scalar(40, 40, 230)}};
  if (layers.support && support.found) legend.push_back({"support contact line (1 mm up)", cv::Scalar(255, 255, 0)});
  int y = 24;
  for (const auto& [text, colour] : legend) {
    cv::putText(out, text, cv::Point(12, y), cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(out, text, cv::Point(12, y), cv::FONT_HERSHEY_SIMPLEX, 0.55, colour, 1, cv::LINE_AA);
    y += 22;
  }
  return out;
}

// The multi-start's alternatives to the PnP pose M (issue 17, step 4): M flipped by 180° about
// each principal axis of the organ (through its centroid; a near-symmetric organ fits the cloud
// and the contours almost as well turned over), the scale ±15 %, and PnP on subsets of the
// pairs leaving out the worst-fitting ones, skipping those within 2° and 2 mm of M.
std::vector<RegistrationInput::Start> AlternativeStarts(const RegistrationModel& model, const io::InitAnnotations& init,
                                                        const InitResult& ir, const Eigen::Isometry3d& camera1_from_world,
                                                        const Eigen::Matrix3d& K, const InitOptions& init_options) {
  std::vector<RegistrationInput::Start> starts;
  const Eigen::MatrixX3d& V = model.organ.rest.V;
  const Eigen::Vector3d c = V.colwise().mean().transpose();
  const Eigen::MatrixX3d D = V.rowwise() - c.transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(D.transpose() * D);
  const char* axis_name[3] = {"minor", "middle", "major"};
  for (int a = 0; a < 3; ++a) {
    Eigen::Isometry3d flip = Eigen::Isometry3d::Identity();
    flip.linear() = Eigen::AngleAxisd(M_PI, es.eigenvectors().col(a).normalized()).toRotationMatrix();
    flip.translation() = c - flip.linear() * c;
    starts.push_back({std::string("flip-") + axis_name[a], ir.scaledworld_from_model * flip, 1.0});
  }
  // The scale from the keyframe's depth inherits PnP's depth error (16 % on a uterus phantom):
  // the same pose with the world scaled about the keyframe's camera by ±15 %, so that the
  // organ keeps its image position. In the scaled world a camera centre C is s·C; scaling s by
  // f with the model fixed in the camera moves the model by (f − 1)·s·C₁ in the reference.
  {
    const Eigen::Vector3d C1 = -(camera1_from_world.linear().transpose() * camera1_from_world.translation());
    for (double f : {0.85, 1.15}) {
      Eigen::Isometry3d M = ir.scaledworld_from_model;
      M.pretranslate((f - 1.0) * ir.scale * C1);
      starts.push_back({f < 1 ? "scale-0.85" : "scale-1.15", M, f});
    }
  }
  const int n = static_cast<int>(init.pairs.size());
  auto near_m = [&](const Eigen::Isometry3d& T) {
    const Eigen::Isometry3d d = ir.scaledworld_from_model.inverse() * T;
    return Eigen::AngleAxisd(d.linear()).angle() < 2.0 * M_PI / 180.0 && d.translation().norm() < 2.0;
  };
  if (n >= 5) {
    // Without the pairs PnP fits worst (an operator's wrong click is among them): the worst
    // alone, the second worst alone, and both — the subsets a RANSAC over the pairs would keep.
    std::vector<std::pair<double, int>> err;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d q = K * (ir.camera_from_model * init.pairs[i].model_mm);
      err.emplace_back(q.z() > 0 ? (q.head<2>() / q.z() - init.pairs[i].pixel).norm() : 1e9, i);
    }
    std::sort(err.rbegin(), err.rend());
    std::vector<std::vector<int>> drop = {{err[0].second}, {err[1].second}};
    if (n >= 6) drop.push_back({err[0].second, err[1].second});
    for (const auto& d : drop) {
      io::InitAnnotations sub;
      sub.frame = init.frame;
      for (int i = 0; i < n; ++i)
        if (std::find(d.begin(), d.end(), i) == d.end()) sub.pairs.push_back(init.pairs[i]);
      try {
        const InitResult r = SolveInitialPose(sub, K, init_options);
        if (!r.ok) continue;
        const Eigen::Isometry3d M = ScaledWorldFromModel(r.camera_from_model, camera1_from_world, ir.scale);
        if (near_m(M)) continue;
        std::string name = "pnp-without";
        for (int i : d) name += "-" + std::to_string(i + 1);
        starts.push_back({name, M, 1.0});
      } catch (const base::Error&) {
        // A degenerate subset: no start from it.
      }
    }
  }
  return starts;
}

// A scale confidence below this (the energy rise of a 1 % scale change, relative) is reported
// as weak. Set between the measured cases (issue 17's note): --terms points on the default
// phantom (s 10.6 % off) against both terms.
constexpr double kWeakScaleRise = 1e-3;

json StateJson(const RegistrationState& st) {
  return {{"scale_mm_per_sfm_unit", st.scale},
          {"reference_from_model", io::TransformJson(st.reference_from_model)},
          {"energies", {{"point", st.e_point}, {"contour", st.e_contour}, {"internal", st.e_internal}}},
          {"residuals", st.residuals.ToJson()},
          {"inverted_tets", st.inverted_tets}};
}

}  // namespace

namespace {

// The registered organ, tumours and margins for FEM nodes X (reference frame) into `dir`; the
// organ with point data residual_mm when given.
void WriteSurfaces(const RegistrationModel& model, const fs::path& dir, const Eigen::MatrixX3d& X,
                   const Eigen::VectorXd* residual_mm) {
  geometry::TriMesh organ = model.organ.rest;
  organ.V = model.organ.Deformed(X);
  std::map<std::string, Eigen::MatrixXd> data;
  if (residual_mm) data["residual_mm"] = *residual_mm;
  io::WriteVtpWithData(dir / "organ.vtp", organ, io::Space::kUnknown, data);
  for (std::size_t i = 0; i < model.tumours.size(); ++i) {
    geometry::TriMesh t = model.tumours[i].rest;
    t.V = model.tumours[i].Deformed(X);
    io::WriteMesh(dir / io::StructureFileName("tumour", i), t);
  }
  for (std::size_t i = 0; i < model.margins.size(); ++i) {
    geometry::TriMesh t = model.margins[i].rest;
    t.V = model.margins[i].Deformed(X);
    io::WriteMesh(dir / io::StructureFileName("margin", i), t);
  }
}

// Guidance rings (core paper §2.5): computed once per registration in the reference frame,
// only re-projected per live frame; rings.json into `stage`.
void WriteRings(const fs::path& case_dir, const io::CaseManifest& manifest, const RegistrationModel& model,
                const RegistrationState& final_state, const fs::path& stage, const base::Progress& progress,
                std::vector<std::string>* warnings, json* mt) {
  std::string why;
  const std::vector<io::Port> ports = PortsInReferenceFrame(case_dir, final_state.scale, &why);
  if (ports.empty()) {
    warnings->push_back("no guidance rings: " + why);
  } else {
    progress.Report(0.93, "guidance rings");
    std::vector<guide::OverlayTumour> tumours;
    geometry::TriMesh organ = model.organ.rest;
    organ.V = model.organ.Deformed(final_state.nodes);
    for (std::size_t i = 0; i < model.tumours.size() && i < model.margins.size(); ++i) {
      guide::OverlayTumour t;
      t.name = i < manifest.tumours.size() ? manifest.tumours[i].name : "T" + std::to_string(i + 1);
      t.margin_mm = i < manifest.tumours.size() ? manifest.tumours[i].margin_mm : 5.0;
      t.tumour = model.tumours[i].rest;
      t.tumour.V = model.tumours[i].Deformed(final_state.nodes);
      t.margin = model.margins[i].rest;
      t.margin.V = model.margins[i].Deformed(final_state.nodes);
      tumours.push_back(std::move(t));
    }
    const std::vector<guide::OverlayRing> rings = guide::ComputeRings(organ, tumours, ports);
    int drawn = 0;
    for (const auto& ring : rings) {
      const bool ok = ring.ring.status == guide::RingStatus::kOk || ring.ring.status == guide::RingStatus::kBlocked;
      drawn += ok;
      if (!ok) warnings->push_back(tumours[ring.tumour].name + " from port " + ring.port + ": " + ring.ring.message);
    }
    (*mt)["rings"] = static_cast<int>(rings.size());
    (*mt)["rings_drawable"] = drawn;
    base::WriteFileAtomic(stage / "rings.json",
                          guide::RingsToJson(rings, tumours, "reference (scaled SfM world)").dump(1) + "\n");
  }
}

// fem.vtu (the deformed nodes) and fem_rest.vtu (the rest mesh with point data displacement,
// pre-operative frame, rigid part removed) into `stage`; returns the largest displacement [mm].
double WriteDeformedFem(const fs::path& case_dir, const RegistrationState& final_state, const fs::path& stage) {
  io::TetMesh fem = io::ReadTetMesh(case_dir / "model" / "fem.vtu").mesh;
  const Eigen::MatrixX3d rest = fem.V;
  fem.V = final_state.nodes;
  fem.point_data.clear();
  io::WriteTetMesh(stage / "fem.vtu", fem);
  // The deformation on the rest FEM, pre-operative frame, rigid part removed.
  const Eigen::Isometry3d inv = final_state.reference_from_model.inverse();
  Eigen::MatrixXd displacement(rest.rows(), 3);
  for (Eigen::Index k = 0; k < rest.rows(); ++k) {
    displacement.row(k) = (inv * Eigen::Vector3d(final_state.nodes.row(k).transpose())).transpose() - rest.row(k);
  }
  fem.V = rest;
  fem.point_data["displacement"] = displacement;
  io::WriteTetMesh(stage / "fem_rest.vtu", fem);
  return displacement.rowwise().norm().maxCoeff();
}

// The per-iteration log (iterations.csv).
void WriteIterationLog(const std::vector<IterationRecord>& log, const fs::path& path) {
  std::ostringstream csv;
  csv << "stage,level,iteration,lambda_internal,e_point,e_contour,e_internal,total,step,scale,points,contour_pixels,"
         "seconds_correspondences,seconds_assembly,seconds_solve\n";
  csv.precision(10);
  for (const auto& it : log) {
    csv << it.stage << ',' << it.level << ',' << it.iteration << ',' << it.lambda_internal << ',' << it.e_point << ','
        << it.e_contour << ',' << it.e_internal << ',' << it.total << ',' << it.step << ',' << it.scale << ',' << it.points
        << ',' << it.contour_pixels << ',' << it.seconds_correspondences << ',' << it.seconds_assembly << ','
        << it.seconds_solve << '\n';
  }
  base::WriteFileAtomic(path, csv.str());
}

// Check images (registration/check_NNNNNN.png): every contour keyframe and the initialisation
// keyframe with the registered silhouette, the rigid baseline, tumours, strokes and fragments.
void WriteCheckImages(const fs::path& case_dir, const RegistrationModel& model, const RegistrationState& final_state,
                      const RegistrationState& rigid, const io::ContourAnnotations& contours,
                      const io::InitAnnotations& init, const Eigen::Matrix3d& K, int width, int height,
                      const std::function<const recon::KeyframeRecord&(int, const std::string&)>& pose_of,
                      const fs::path& stage, const SupportInReference& support) {
  geometry::TriMesh organ = model.organ.rest, rigid_organ = model.organ.rest;
  organ.V = model.organ.Deformed(final_state.nodes);
  rigid_organ.V = model.organ.Deformed(rigid.nodes);
  std::vector<geometry::TriMesh> tumours;
  for (const auto& t : model.tumours) {
    tumours.push_back(t.rest);
    tumours.back().V = t.Deformed(final_state.nodes);
  }
  std::map<int, const io::ContourKeyframe*> frames;
  for (const auto& c : contours.keyframes) frames[c.frame] = &c;
  if (!frames.count(init.frame)) frames[init.frame] = nullptr;
  const geometry::PinholeCamera cam = geometry::PinholeCamera::FromK(K, width, height);
  // One image per keyframe, in parallel (read, render, encode).
  std::vector<std::pair<int, const io::ContourKeyframe*>> items(frames.begin(), frames.end());
  std::vector<const recon::KeyframeRecord*> records;
  for (const auto& [frame, c] : items) records.push_back(&pose_of(frame, "a check image"));
  base::SharedThreadPool().ParallelFor(0, static_cast<std::ptrdiff_t>(items.size()), [&](std::ptrdiff_t i) {
    const int frame = items[i].first;
    const io::ContourKeyframe* c = items[i].second;
    const recon::KeyframeRecord& k = *records[i];
    const cv::Mat bgr = cv::imread((case_dir / k.image).string(), cv::IMREAD_COLOR);
    if (bgr.empty()) return;
    Eigen::Isometry3d pose = k.camera_from_world, rigid_pose = k.camera_from_world;
    pose.translation() *= final_state.scale;
    rigid_pose.translation() *= rigid.scale;
    char name[48];
    std::snprintf(name, sizeof(name), "check_%06d.png", frame);
    const cv::Mat img = CheckImage(bgr, organ, tumours, pose, rigid_organ, rigid_pose, cam, c, CheckLayers(), support);
    io::WriteImageAtomic(stage / name, img);
  });
}

json StartJson(const RegisterResult& r) {
  json scores = json::array();
  for (const auto& [name, score] : r.start_scores) scores.push_back({{"name", name}, {"score", std::isfinite(score) ? json(score) : json(nullptr)}});
  return {{"chosen", r.chosen_start}, {"scores", scores},
          {"message", r.start_scores.empty() ? "the PnP pose only (no multi-start)"
                                             : "the start with the lowest robust score after a short rigid run"}};
}

json SupportJson(const CaseRegisterOptions& options, const SupportPlane& support, const RegisterResult& r,
                 const RegistrationState& st) {
  json j = support.ToJson();
  j["used"] = r.support_used;
  if (!options.solver.support) j["message"] = "not used (--no-support)";
  if (support.found && options.solver.support) j["chosen_start_gap_mm"] = r.support_initial_gap_mm;
  if (support.found && options.solver.support && !r.support_used) {
    j["message"] = "not used: at the chosen start the organ's lowest point is " + std::to_string(r.support_initial_gap_mm) +
                   " mm from the plane (at most " + std::to_string(options.solver.max_support_gap_mm) + " for an organ resting on it)";
  }
  if (r.support_used) {
    j["final_gap_mm"] = st.support_gap_mm;
    j["contact_vertices"] = st.contact_vertices;
  }
  return j;
}

json ScaleConfidenceJson(const RegistrationState& st, bool fixed) {
  if (fixed) return {{"status", "fixed"}, {"message", "the scale was fixed (stereo or given)"}};
  if (!(st.scale_curvature > 0)) return {{"status", "unknown"}, {"message", "not estimated (rigid only, or the generic assembly path)"}};
  const bool weak = st.scale_energy_rise_1pct < kWeakScaleRise;
  return {{"status", weak ? "weak" : "ok"},
          {"curvature", st.scale_curvature},
          {"energy_rise_1pct", st.scale_energy_rise_1pct},
          {"weak_below", kWeakScaleRise},
          {"message", "a 1 % change of s (the rest re-optimised) raises the energy by " +
                          std::to_string(100 * st.scale_energy_rise_1pct) + " %" +
                          (weak ? ": the scale is weakly determined by the data" : "")}};
}

// registration/result.json and rigid/result.json.
std::pair<json, json> ResultJson(const CaseRegisterOptions& options, const RegistrationPreset& preset,
                                 const io::InitAnnotations& init, const InitResult& ir, bool fixed, const RegisterResult& r,
                                 const json& levels, const SupportPlane& support) {
  const double lc = options.solver.lambda_contour > 0 ? options.solver.lambda_contour : preset.lambda_contour;
  const double li = options.solver.lambda_internal > 0 ? options.solver.lambda_internal : preset.lambda_internal;
  const bool deformable = r.deformable.nodes.rows() > 0;
  const RegistrationState& final_state = deformable ? r.deformable : r.rigid;
  json res = {{"schema_version", 1},
              {"frame", "reference: the SfM world scaled by s [mm]; keyframe i sees it through (R_i, s·t_i)"},
              {"status", "ok"},
              {"mode", deformable ? "deformable" : "rigid"},
              {"terms", ToString(options.solver.terms)},
              {"preset", preset.name},
              {"lambda_contour", lc},
              {"lambda_internal", li},
              {"levels", options.solver.levels},
              {"initialisation",
               {{"frame", init.frame},
                {"pairs", static_cast<int>(init.pairs.size())},
                {"reprojection_rms_px", ir.reprojection_rms_px},
                {"reprojection_max_px", ir.reprojection_max_px},
                {"scale_mm_per_sfm_unit", ir.scale},
                {"scale_points", ir.scale_points},
                {"scale_fixed", fixed},
                {"reference_from_model", io::TransformJson(ir.scaledworld_from_model)}}},
              {"result", StateJson(final_state)},
              {"rigid", StateJson(r.rigid)},
              {"scale_mm_per_sfm_unit", final_state.scale},
              {"reference_from_model", io::TransformJson(final_state.reference_from_model)},
              {"surfaces", {{"organ", "organ.vtp"}, {"fem", "fem.vtu"}, {"fem_rest", "fem_rest.vtu"}}},
              {"support", SupportJson(options, support, r, final_state)},
              {"start", StartJson(r)},
              {"scale_confidence", ScaleConfidenceJson(final_state, fixed)},
              {"seconds", {{"correspondences", r.seconds_correspondences}, {"assembly", r.seconds_assembly},
                           {"solve", r.seconds_solve}, {"total", r.seconds_total}, {"per_level", levels}}}};
  json rigid_res = {{"schema_version", 1}, {"status", r.rigid_ok ? "ok" : "failed"}, {"mode", "rigid"},
                    {"scale_mm_per_sfm_unit", r.rigid.scale},
                    {"reference_from_model", io::TransformJson(r.rigid.reference_from_model)},
                    {"result", StateJson(r.rigid)}};
  return {res, rigid_res};
}

// The organ's points: cloud/dense.ply cropped with the lasso into cloud/organ.ply, or an
// organ.ply newer than its inputs as it is (the operator may have cropped it by hand), or the
// whole cloud when there is no lasso. Throws InputError when there is no cloud or the crop keeps
// nothing.
io::PointCloud LoadOrganCloud(const fs::path& case_dir, const io::AnnotationContext& ctx, const Eigen::Matrix3d& K,
                              int width, int height, const CaseRegisterOptions& options,
                              const std::function<const recon::KeyframeRecord&(int, const std::string&)>& pose_of,
                              const std::function<void(const std::string&)>& log, CaseRegisterResult* out,
                              io::PointCloud* dense_cloud) {  // out: the points the support plane is fitted to
  CaseRegisterResult& result = *out;
  const fs::path ann = case_dir / "annotations";
  const fs::path dense = case_dir / "cloud" / "dense.ply", organ_ply = case_dir / "cloud" / "organ.ply";
  if (!fs::exists(dense)) {
    throw base::InputError(dense.string() + " is missing: run resectar reconstruct --case " + case_dir.string() + " first");
  }
  io::PointCloud cloud;
  const bool have_crop = fs::exists(ann / "crop.json");
  if (fs::exists(organ_ply) && NewerThan(organ_ply, dense) && (!have_crop || NewerThan(organ_ply, ann / "crop.json"))) {
    cloud = io::ReadPointCloud(organ_ply);
    *dense_cloud = io::ReadPointCloud(dense);  // all of it: the support's candidates by distance alone
    log("using " + organ_ply.string() + " (newer than the dense cloud and the lasso)");
  } else if (have_crop) {
    const io::CropAnnotations crop = io::ReadCrop(ann / "crop.json", ctx);
    std::vector<recon::CropView> views;
    for (const auto& l : crop.lassos) {
      const auto& k = pose_of(l.frame, (ann / "crop.json").string() + ": a lasso");
      views.push_back({k.frame, K, width, height, k.camera_from_world});
    }
    io::PointCloud all = io::ReadPointCloud(dense);
    cloud = recon::CropCloud(all, crop, views);
    // The support's candidates: the whole dense cloud, as when organ.ply is reused (the plane
    // fit leaves out the points near the posed organ). Issue 17's table: taking only the
    // points the lasso leaves out gave 1.80 against 0.51 mm on the sample (scale 1.6 % against
    // 0.3 % off), worse on 5 of 9 phantoms, about equal on 3, better on 1 (OpenHELP, 1.37
    // against 2.37 mm) — the tray right under the organ, inside the lasso, is what it rests
    // on — and made a rerun with the saved organ.ply give another registration than the first.
    result.metrics["cloud_points_dense"] = all.size();
    *dense_cloud = std::move(all);
    if (cloud.size() > 0) {
      io::WritePointCloud(organ_ply, cloud);
      result.outputs.push_back("cloud/organ.ply");
    }
    result.inputs.push_back("annotations/crop.json");
  } else {
    cloud = io::ReadPointCloud(dense);
    *dense_cloud = cloud;
    result.warnings.push_back("no annotations/crop.json: the whole dense cloud is used (the robust point term must handle "
                              "every non-organ point)");
  }
  result.inputs.push_back("cloud/dense.ply");
  result.metrics["cloud_points"] = cloud.size();
  if (cloud.size() == 0 && options.solver.terms != Terms::kContours) {
    throw base::InputError("the cropped cloud is empty: the lasso in " + (ann / "crop.json").string() +
                           " keeps no point of " + dense.string());
  }

  return cloud;
}

// The contour fragments (core paper §2.3): each stroke snapped to the keyframe's edges with
// intelligent scissors, saved beside the strokes in annotations/contours.json; the views with
// fragments for the registration.
std::vector<ContourView> SnapContours(const fs::path& case_dir, const SnapOptions& snap,
                                      const std::function<const recon::KeyframeRecord&(int, const std::string&)>& pose_of,
                                      io::ContourAnnotations* contours, int* fragment_pixels, CaseRegisterResult* out) {
  const fs::path ann = case_dir / "annotations";
  std::vector<ContourView> views;
  // The keyframes' images are read and their strokes snapped in parallel (each keyframe is
  // independent; reading and edge filtering a full-resolution image is most of the time).
  std::vector<const recon::KeyframeRecord*> records;
  for (const auto& c : contours->keyframes) records.push_back(&pose_of(c.frame, (ann / "contours.json").string() + ": a stroke"));
  base::SharedThreadPool().ParallelFor(0, static_cast<std::ptrdiff_t>(records.size()), [&](std::ptrdiff_t i) {
    const fs::path image = case_dir / records[i]->image;
    const cv::Mat bgr = cv::imread(image.string(), cv::IMREAD_COLOR);
    if (bgr.empty()) throw base::IoError(image.string(), "cannot read the keyframe image");
    contours->keyframes[i].fragments = SnapStrokes(bgr, contours->keyframes[i].strokes, snap);
  });
  for (std::size_t i = 0; i < records.size(); ++i) {
    const io::ContourKeyframe& c = contours->keyframes[i];
    const recon::KeyframeRecord& k = *records[i];
    ContourView v;
    v.frame = c.frame;
    v.camera_from_world = k.camera_from_world;
    for (const auto& f : c.fragments) {
      if (f.size() >= 2) {
        v.fragments.push_back(f);
        *fragment_pixels += static_cast<int>(f.size());
      }
    }
    if (!v.fragments.empty()) views.push_back(v);
  }
  if (!contours->keyframes.empty()) {
    io::WriteAnnotation(ann / "contours.json", io::ToJson(*contours));
    out->outputs.push_back("annotations/contours.json");
  }
  return views;
}

// The registration's figures for the report: iterations, timings, and per state (the rigid
// baseline as rigid_*, the result) the scale, residuals, energies and inverted tets. Returns the
// seconds per level.
json AddRegistrationMetrics(const RegisterResult& r, json* metrics) {
  json& mt = *metrics;
  mt["rigid_ok"] = r.rigid_ok;
  mt["iterations"] = static_cast<int>(r.log.size());
  mt["seconds_correspondences"] = r.seconds_correspondences;
  mt["seconds_assembly"] = r.seconds_assembly;
  mt["seconds_solve"] = r.seconds_solve;
  mt["seconds_optimisation"] = r.seconds_total;
  json levels = json::array();
  for (double s : r.seconds_per_level) levels.push_back(s);
  mt["seconds_per_level"] = levels;
  auto add_state = [&](const std::string& prefix, const RegistrationState& st) {
    if (st.nodes.rows() == 0) return;
    mt[prefix + "scale"] = st.scale;
    mt[prefix + "point_median_mm"] = st.residuals.point_median_mm;
    mt[prefix + "point_p95_mm"] = st.residuals.point_p95_mm;
    mt[prefix + "point_inlier_fraction"] = st.residuals.point_inlier_fraction;
    mt[prefix + "contour_median_px"] = st.residuals.contour_median_px;
    mt[prefix + "contour_p95_px"] = st.residuals.contour_p95_px;
    mt[prefix + "e_point"] = st.e_point;
    mt[prefix + "e_contour"] = st.e_contour;
    mt[prefix + "e_internal"] = st.e_internal;
    mt[prefix + "inverted_tets"] = st.inverted_tets;
  };
  add_state("rigid_", r.rigid);
  add_state("", r.deformable);
  return levels;
}

}  // namespace

CaseRegisterResult RunRegister(const fs::path& case_dir, const CaseRegisterOptions& options, const base::Progress& progress,
                               const std::function<void(const std::string&)>& log_line) {
  base::CheckOptions(options, "register");
  const auto t_start = std::chrono::steady_clock::now();
  auto log = [&](const std::string& s) {
    if (log_line) log_line(s);
  };
  CaseRegisterResult result;
  // Wall time per phase (reports/register.json seconds_phases, the benchmark's split).
  auto t_phase = t_start;
  auto phase = [&](const char* name) {
    const auto now = std::chrono::steady_clock::now();
    result.metrics["seconds_phases"][name] = std::chrono::duration<double>(now - t_phase).count();
    t_phase = now;
  };
  const io::CaseManifest manifest = io::LoadCase(case_dir);
  progress.Report(0.0, "reading the model");
  RegistrationModel model = LoadRegistrationModel(case_dir);
  if (options.solver.poisson_override > 0) {
    model.poisson.setConstant(options.solver.poisson_override);
    model.stvk = std::make_unique<fem::StvkModel>(model.rest_nodes, model.tets, model.young, model.poisson);
  }
  phase("model");
  const RegistrationPreset preset = LoadRegistrationPreset(options.solver.preset.empty() ? model.organ_type : options.solver.preset);
  result.inputs = {"model/model.json", "model/fem.vtu", "model/organ.vtp"};

  // ---- Keyframes (posed), their camera and the stereo scale.
  const fs::path kf_path = case_dir / "keyframes" / "keyframes.json";
  if (!fs::exists(kf_path)) {
    throw base::InputError(kf_path.string() + " is missing: run resectar reconstruct --case " + case_dir.string() + " first");
  }
  const std::vector<recon::KeyframeRecord> keyframes = recon::ReadKeyframes(case_dir);
  const io::Calibration calibration = io::ReadCalibration(case_dir / manifest.calibration);
  const recon::KeyframeCamera keyframe_camera = recon::ReadKeyframeCamera(case_dir, calibration.left.K);
  const Eigen::Matrix3d& K = keyframe_camera.K;
  const int width = calibration.left.width, height = calibration.left.height;
  const double stereo_scale = keyframe_camera.stereo_scale;
  std::map<int, const recon::KeyframeRecord*> by_frame;
  for (const auto& k : keyframes) by_frame[k.frame] = &k;
  result.inputs.push_back("keyframes/keyframes.json");

  // ---- Annotations.
  const io::AnnotationContext ctx = io::CaseAnnotationContext(case_dir);
  const fs::path ann = case_dir / "annotations";
  if (!fs::exists(ann / "init.json")) {
    throw base::InputError((ann / "init.json").string() + " is missing: the registration needs ≥ 4 model ↔ keyframe pairs "
                           "(resectar annotate --case " + case_dir.string() + " --init FILE, or --simulate on a phantom)");
  }
  const io::InitAnnotations init = io::ReadInit(ann / "init.json", ctx);
  result.inputs.push_back("annotations/init.json");
  const bool want_contours = options.solver.terms != Terms::kPoints;
  io::ContourAnnotations contours;
  if (fs::exists(ann / "contours.json")) {
    contours = io::ReadContours(ann / "contours.json", ctx);
    result.inputs.push_back("annotations/contours.json");
  } else if (options.solver.terms == Terms::kContours) {
    throw base::InputError((ann / "contours.json").string() + " is missing: --terms contours needs contour strokes");
  } else if (want_contours) {
    result.warnings.push_back("no annotations/contours.json: registering with the point cloud only");
  }
  const auto pose_of = [&](int frame, const std::string& what) -> const recon::KeyframeRecord& {
    const auto it = by_frame.find(frame);
    if (it == by_frame.end()) {
      throw base::InputError(what + " is in frame " + std::to_string(frame) + ", which is not a posed keyframe of " + kf_path.string());
    }
    return *it->second;
  };

  // ---- The cloud, cropped with the lasso (cloud/organ.ply; an organ.ply newer than its inputs
  // is taken as it is, as the operator may have cropped it by hand).
  io::PointCloud dense_cloud;
  const io::PointCloud cloud = LoadOrganCloud(case_dir, ctx, K, width, height, options, pose_of, log, &result, &dense_cloud);

  // ---- Contour fragments: the strokes snapped to edges, saved beside them.
  phase("keyframes_and_cloud");
  progress.Report(0.05, "snapping contour strokes");
  RegistrationInput input;
  input.K = K;
  input.width = width;
  input.height = height;
  int fragment_pixels = 0;
  if (want_contours) input.views = SnapContours(case_dir, options.snap, pose_of, &contours, &fragment_pixels, &result);
  result.metrics["contour_keyframes"] = static_cast<int>(input.views.size());
  result.metrics["contour_fragment_pixels"] = fragment_pixels;

  // ---- Initialisation.
  phase("contours");
  progress.Report(0.1, "initialising (PnP + scale)");
  const auto& k1 = pose_of(init.frame, (ann / "init.json").string());
  const bool fixed = options.solver.scale == ScaleMode::kFixed || (options.solver.scale == ScaleMode::kAuto && stereo_scale > 0);
  InitResult ir;
  if (fixed) {
    // The scale is known (stereo, or given): PnP only.
    const double s = options.solver.fixed_scale > 0 ? options.solver.fixed_scale : stereo_scale;
    if (!(s > 0)) {
      throw base::InputError("--scale fixed needs --fixed-scale (mm per SfM unit): the reconstruction is not stereo");
    }
    ir = SolveInitialPose(init, K, options.init);
    ir.scale = s;
    ir.scaledworld_from_model = ScaledWorldFromModel(ir.camera_from_model, k1.camera_from_world, s);
  } else {
    ir = Initialise(init, model.organ.rest, cloud, k1.camera_from_world, K, width, height, options.init);
  }
  if (options.solver.terms == Terms::kPoints && !fixed) {
    result.warnings.push_back("--terms points with a free scale: the cloud alone determines s poorly (a uniformly "
                              "smaller organ fits a cloud of one side as well); on the default phantom s ended 10 % off "
                              "and the tumours 12 mm off with a 0.12 mm cloud fit. Use contours or a fixed (stereo) scale.");
  }
  auto& mt = result.metrics;
  mt["init_frame"] = init.frame;
  mt["init_pairs"] = static_cast<int>(init.pairs.size());
  mt["init_reprojection_rms_px"] = ir.reprojection_rms_px;
  mt["init_reprojection_max_px"] = ir.reprojection_max_px;
  mt["init_scale"] = ir.scale;
  mt["init_scale_points"] = ir.scale_points;
  mt["scale_fixed"] = fixed;
  mt["preset"] = preset.name;
  if (!ir.ok) {
    result.message = "initialisation failed: " + ir.message;
    return result;
  }
  log("initialisation: " + ir.message);
  input.cloud = std::move(cloud);
  input.initial_scale = ir.scale;
  input.reference_from_model = ir.scaledworld_from_model;
  input.scale_fixed = fixed;

  phase("initialisation");
  // ---- The support under the organ (support.h), from the cloud points off it.
  if (options.solver.support) {
    progress.Report(0.11, "fitting the support plane");
    geometry::TriMesh posed = model.organ.rest;
    posed.V = (ir.scaledworld_from_model * model.organ.rest.V.transpose()).transpose();
    const Eigen::Vector3d camera = -(k1.camera_from_world.linear().transpose() * k1.camera_from_world.translation());
    input.support = FitSupportPlane(dense_cloud, posed, ir.scale, camera);
    log(input.support.message);
    if (!input.support.found) {
      result.warnings.push_back(input.support.message + "; registering without the contact term (the scale rests on the "
                                "contours and the cloud alone)");
    }
  }
  mt["support_found"] = input.support.found;
  mt["support_used"] = false;

  // ---- The pairs as landmarks, and the multi-start's alternatives to the PnP pose.
  {
    const geometry::SurfaceQuery rest(model.organ.rest);
    for (const auto& pr : init.pairs) {
      const auto hit = rest.Closest(pr.model_mm);
      RegistrationInput::Landmark l;
      l.face = hit.face;
      l.bary = hit.bary;
      l.camera_from_world = k1.camera_from_world;
      l.c_normalised = Eigen::Vector2d((pr.pixel.x() - K(0, 2)) / K(0, 0), (pr.pixel.y() - K(1, 2)) / K(1, 1));
      input.landmarks.push_back(l);
    }
    if (options.solver.multi_start) input.starts = AlternativeStarts(model, init, ir, k1.camera_from_world, K, options.init);
  }
  phase("support");

  // ---- The registration.
  const RegisterResult r = Register(model, input, preset, options.solver, progress.Sub(0.12, 0.9));
  for (const auto& it : r.log) {
    std::ostringstream line;
    line << it.stage << " level " << it.level << " iteration " << it.iteration << ": E " << it.total << " (point "
         << it.e_point << ", contour " << it.e_contour << ", internal " << it.e_internal << "), α " << it.step << ", s " << it.scale;
    log(line.str());
  }
  phase("solver");
  const json levels = AddRegistrationMetrics(r, &mt);
  mt["support_used"] = r.support_used;
  mt["chosen_start"] = r.chosen_start;
  if (r.ok && r.deformable.nodes.rows() > 0) {
    mt["scale_energy_rise_1pct"] = r.deformable.scale_energy_rise_1pct;
    if (r.support_used) mt["support_gap_mm"] = r.deformable.support_gap_mm;
    if (input.support.found && options.solver.support && !r.support_used) {
      result.warnings.push_back("the support plane was not used: at the chosen start the organ's lowest point is " +
                                std::to_string(r.support_initial_gap_mm) + " mm from it");
    }
    if (r.deformable.scale_curvature > 0 && r.deformable.scale_energy_rise_1pct < kWeakScaleRise) {
      result.warnings.push_back("the scale is weakly determined: a 1 % change of s raises the energy by only " +
                                std::to_string(100 * r.deformable.scale_energy_rise_1pct) +
                                " % (registration/result.json scale_confidence); add contours, a support in view or a stereo scale");
    }
  }
  if (!r.ok) {
    result.message = r.message;
    return result;
  }

  // ---- Outputs, staged.
  progress.Report(0.92, "writing the registration");
  base::ResultTransaction tx("register");
  const fs::path stage = tx.Stage(case_dir / "registration");
  std::error_code ec;
  fs::create_directories(stage / "rigid");
  const bool deformable = r.deformable.nodes.rows() > 0;
  const RegistrationState& final_state = deformable ? r.deformable : r.rigid;
  WriteSurfaces(model, stage, final_state.nodes, &r.organ_residual_mm);
  WriteSurfaces(model, stage / "rigid", r.rigid.nodes, nullptr);
  phase("outputs_surfaces");
  WriteRings(case_dir, manifest, model, final_state, stage, progress, &result.warnings, &mt);
  phase("outputs_rings");
  mt["displacement_max_mm"] = WriteDeformedFem(case_dir, final_state, stage);
  phase("outputs_fem");
  SupportInReference support_ref;
  if (r.support_used) {
    support_ref = {true, input.support.normal, input.support.offset * final_state.scale};
  }
  WriteCheckImages(case_dir, model, final_state, r.rigid, contours, init, K, width, height, pose_of, stage, support_ref);
  phase("outputs_check_images");
  WriteIterationLog(r.log, stage / "iterations.csv");
  const auto [res, rigid_res] = ResultJson(options, preset, init, ir, fixed, r, levels, input.support);
  base::WriteFileAtomic(stage / "result.json", res.dump(1) + "\n");
  base::WriteFileAtomic(stage / "rigid" / "result.json", rigid_res.dump(1) + "\n");
  progress.ThrowIfCancelled();
  tx.Commit();
  for (const auto& e : fs::recursive_directory_iterator(case_dir / "registration")) {
    if (e.is_regular_file() && e.path().filename().string()[0] != '.') result.outputs.push_back(fs::relative(e.path(), case_dir).generic_string());
  }
  std::sort(result.outputs.begin(), result.outputs.end());
  phase("outputs");
  mt["seconds_total"] = Seconds(t_start);
  result.ok = true;
  result.message = r.message;
  progress.Report(1.0, "registered");
  return result;
}

std::vector<int> CheckFrames(const fs::path& case_dir) {
  std::vector<int> frames;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(case_dir / "registration", ec)) {
    const std::string name = e.path().filename().string();
    int frame = -1;
    if (std::sscanf(name.c_str(), "check_%d.png", &frame) == 1 && frame >= 0) frames.push_back(frame);
  }
  std::sort(frames.begin(), frames.end());
  return frames;
}

cv::Mat DrawCheckImage(const fs::path& case_dir, int frame, const CheckLayers& layers) {
  const RegistrationRecord final_reg = ReadRegistration(case_dir), rigid_reg = ReadRegistration(case_dir, true);
  auto read = [&](const std::string& rel) { return io::ReadMesh(case_dir / rel).mesh; };
  const geometry::TriMesh organ = read(final_reg.dir + "/organ.vtp"), rigid_organ = read(rigid_reg.dir + "/organ.vtp");
  std::vector<geometry::TriMesh> tumours;
  for (std::size_t i = 0;; ++i) {
    const std::string rel = final_reg.dir + "/" + io::StructureFileName("tumour", i);
    if (!fs::exists(case_dir / rel)) break;
    tumours.push_back(read(rel));
  }
  const std::vector<recon::KeyframeRecord> keyframes = recon::ReadKeyframes(case_dir);
  const auto k = std::find_if(keyframes.begin(), keyframes.end(), [&](const auto& r) { return r.frame == frame; });
  if (k == keyframes.end())
    throw base::InputError((case_dir / "keyframes/keyframes.json").string() + ": frame " + std::to_string(frame) +
                           " is not a posed keyframe");
  const cv::Mat bgr = cv::imread((case_dir / k->image).string(), cv::IMREAD_COLOR);
  if (bgr.empty()) throw base::IoError((case_dir / k->image).string(), "cannot read the keyframe image");
  const io::CaseManifest manifest = io::LoadCase(case_dir);
  const io::Calibration calibration = io::ReadCalibration(case_dir / manifest.calibration);
  const recon::KeyframeCamera kc = recon::ReadKeyframeCamera(case_dir, calibration.left.K);
  const geometry::PinholeCamera cam = geometry::PinholeCamera::FromK(kc.K, bgr.cols, bgr.rows);
  io::ContourAnnotations contours;
  const fs::path contours_file = case_dir / "annotations" / "contours.json";
  if (fs::exists(contours_file)) contours = io::ReadContours(contours_file, io::CaseAnnotationContext(case_dir));
  const io::ContourKeyframe* c = nullptr;
  for (const auto& ck : contours.keyframes) {
    if (ck.frame == frame) c = &ck;
  }
  Eigen::Isometry3d pose = k->camera_from_world, rigid_pose = k->camera_from_world;
  pose.translation() *= final_reg.scale;
  rigid_pose.translation() *= rigid_reg.scale;
  // The support plane as registered (result.json's support, in SfM units, scaled by s).
  SupportInReference support;
  const json res = json::parse(base::ReadFileBytes(case_dir / "registration" / "result.json"), nullptr, false);
  if (res.is_object() && res.contains("support") && res["support"].value("used", false) && res["support"].contains("normal")) {
    const json& sj = res["support"];
    const json& n = sj["normal"];
    if (n.is_array() && n.size() == 3 && sj.contains("offset_sfm") && sj["offset_sfm"].is_number()) {
      support = {true, Eigen::Vector3d(n[0].get<double>(), n[1].get<double>(), n[2].get<double>()).normalized(),
                 sj["offset_sfm"].get<double>() * final_reg.scale};
    }
  }
  return CheckImage(bgr, organ, tumours, pose, rigid_organ, rigid_pose, cam, c, layers, support);
}

RegistrationRecord ReadRegistration(const fs::path& case_dir, bool rigid) {
  const fs::path path = case_dir / "registration" / (rigid ? "rigid/result.json" : "result.json");
  if (!fs::exists(path)) {
    throw base::InputError(path.string() + " is missing: run resectar register --case " + case_dir.string() + " first");
  }
  const json j = json::parse(base::ReadFileBytes(path), nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("scale_mm_per_sfm_unit") || !j["scale_mm_per_sfm_unit"].is_number() ||
      !j.contains("reference_from_model")) {
    throw base::FormatError(path.string(), "is not a registration result (scale_mm_per_sfm_unit, reference_from_model)");
  }
  RegistrationRecord r;
  r.scale = j["scale_mm_per_sfm_unit"].get<double>();
  r.reference_from_model = io::TransformFromJson(j["reference_from_model"], path.string(), "reference_from_model");
  r.dir = rigid ? "registration/rigid" : "registration";
  return r;
}

std::vector<io::Port> PortsInReferenceFrame(const fs::path& case_dir, double scale, std::string* why) {
  const io::CaseManifest manifest = io::LoadCase(case_dir);
  if (manifest.ports.empty() || !fs::exists(case_dir / manifest.ports)) {
    *why = "the case has no ports.json";
    return {};
  }
  const io::PortsFile ports = io::ReadPorts(case_dir / manifest.ports);
  if (!fs::exists(case_dir / "keyframes" / "keyframes.json")) {
    *why = "the case has no keyframes";
    return {};
  }
  for (const recon::KeyframeRecord& k : recon::ReadKeyframes(case_dir)) {
    if (k.frame != ports.frame) continue;
    Eigen::Isometry3d camera_from_reference = k.camera_from_world;
    camera_from_reference.translation() *= scale;
    const Eigen::Isometry3d reference_from_camera = camera_from_reference.inverse();
    std::vector<io::Port> out = ports.ports;
    for (io::Port& p : out) p.position = reference_from_camera * p.position;
    return out;
  }
  *why = manifest.ports + " names exploration frame " + std::to_string(ports.frame) +
         ", which is not a posed keyframe (SfM did not register it)";
  return {};
}

}  // namespace resectar::reg
