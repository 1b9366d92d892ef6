#include "core/phantom/phantom.h"
#include "core/phantom/calibration_captures.h"

#include "core/base/staged_dir.h"
#include "core/base/option_set.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/options.h"
#include "core/geometry/rasterizer.h"
#include "core/geometry/shading.h"
#include "core/geometry/shapes.h"
#include "core/geometry/surface_ops.h"
#include "core/geometry/surface_repair.h"
#include "core/guide/rings.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/label_volume.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/base/log.h"
#include "core/phantom/fem_truth.h"
#include "core/phantom/noise.h"

namespace resectar::phantom {

namespace fs = std::filesystem;
using geometry::TriMesh;
using nlohmann::json;

void PhantomOptions::Declare(base::OptionSet& set) {
  set.Seed("seed", seed, "random seed (same seed and options, same bytes)");
  set.String("organ", organ, "kidney, uterus, or a closed surface file [mm]");
  set.Int("tumours", num_tumours, "", "number of tumours", {1, 4});
  set.Flag("lobulated", lobulated, "bumpy tumours");
  set.Double("deformation", deformation, "",
             "intra-operative deformation magnitude (0 = rigid, 1 = default, 1.25 = strongest)", {0, 1.25});
  set.Enum("deformation-model", deformation_model,
           {{DeformationModel::kAnalytic, "analytic"}, {DeformationModel::kFem, "fem"}},
           "the intra-operative state: an analytic field, or a neo-Hookean simulation by CalculiX (gravity, a clamped "
           "base, tool pushes)");
  set.Int("tools", tools, "", "fem: tool pushes on the upper surface", {0, 2});
  set.Double("fem-element", fem_element_mm, "mm", "fem: element size of the simulation's C3D10 mesh", {2, 20});
  set.Double("young-min", young_min_kpa, "kPa", "fem: the organ's Young's modulus is drawn from [young-min, young-max]",
             {0.5, 1000});
  set.Double("young-max", young_max_kpa, "kPa", "fem: see young-min", {0.5, 1000});
  set.Double("exploration-s", exploration_s, "s", "exploration video length", {2, 120});
  set.Double("live-s", live_s, "s", "live video length", {2, 120});
  set.Double("fps", fps, "1/s", "frame rate", {5, 60});
  set.Int("width", width, "px", "image width", {160, 4096});
  set.Int("height", height, "px", "image height", {120, 4096});
  set.Double("noise", noise_sigma, "grey levels", "sensor noise", {0, 30});
  set.Double("occlusion", occlusion, "", "tool occlusion amount in the live video", {0, 1});
  set.Flag("label-volume", label_volume, "also write preop/labels.nii.gz");
  set.Flag("stereo", stereo, "add a right camera and right-eye videos");
  set.Double("baseline", stereo_baseline_mm, "mm", "stereo baseline", {1, 20});
  set.Enum("motion", motion,
           {{io::TissueMotion::Kind::kNone, "none"}, {io::TissueMotion::Kind::kHeartbeat, "heartbeat"},
            {io::TissueMotion::Kind::kBreathing, "breathing"}},
           "periodic tissue motion in the live video: a local heartbeat (seed 001's calf-heart trajectory) or "
           "breathing (the organ sliding and lifting); truth in ground_truth/tissue_motion.json");
  set.Double("motion-amplitude", motion_amplitude_mm, "mm",
             "peak to peak of the motion (0: 10.4 mm heartbeat, 8 mm breathing)", {0, 40});
  set.Double("motion-rate", motion_rate_hz, "1/s", "beats or breaths per second (0: 1.2 heartbeat, 0.25 breathing)",
             {0, 5});
  set.Flag("depth-maps", depth_maps,
           "also write the left eye's true depth per live frame (ground_truth/depth/live_NNNNNN.png, 16-bit, 0.01 mm)");
  set.Flag("area-masks", area_masks,
           "also write a safety area's true mask per live frame (ground_truth/safety_area/live_NNNNNN.png): the 8 mm "
           "tissue patch where live frame 0's optical axis meets the organ, as the scope sees it (instruments over it "
           "left out)");
  set.Double("lesion", lesion_radius_mm, "mm",
             "also paint a blue dye mark of this radius on the organ where the middle exploration frame looks "
             "(a coloured lesion for `localize`; its true centre in ground_truth/truth.json); 0: none",
             {0, 15});
  set.Double("background-detail", background_detail, "",
             "texture contrast of the surroundings (0 = featureless, 1 = full): the share of reconstructed points "
             "off the organ",
             {0, 1});
  set.Int("calibration-captures", calibration_captures, "",
          "also render N calibration captures into calibration_captures/: chessboard and dot-grid views through the "
          "phantom's laparoscope, noisy tracker poses (0.25 mm / 0.1°) and the true hand-eye",
          {0, 60});
  set.Flag("preop-only", preop_only,
           "write only case.json, preop/, calibration/, ports.json, phantom.json and, with the fem model, "
           "phantom_fem.json (the solved truth; no videos or ground truth), as the bundled sample case is committed");
}

bool PhantomOptions::Check() const {
  RESECTAR_CHECK_OPTION(!organ.empty());
  RESECTAR_CHECK_OPTION(num_tumours >= 1 && num_tumours <= 4);
  RESECTAR_CHECK_OPTION(tumour_min_diameter_mm >= 2 && tumour_min_diameter_mm <= tumour_max_diameter_mm);
  RESECTAR_CHECK_OPTION(tumour_max_diameter_mm <= 30);
  RESECTAR_CHECK_OPTION(tumour_min_depth_mm >= 0 && tumour_min_depth_mm <= tumour_max_depth_mm);
  RESECTAR_CHECK_OPTION(deformation >= 0 && deformation <= 1.25);  // 1.25: ≈ 16 % surface strain
  RESECTAR_CHECK_OPTION(exploration_s >= 2 && exploration_s <= 120 && live_s >= 2 && live_s <= 120);
  RESECTAR_CHECK_OPTION(fps >= 5 && fps <= 60);
  RESECTAR_CHECK_OPTION(width >= 160 && height >= 120 && width <= 4096 && height <= 4096);
  RESECTAR_CHECK_OPTION(fov_deg > 20 && fov_deg < 120);
  RESECTAR_CHECK_OPTION(noise_sigma >= 0 && noise_sigma <= 30 && occlusion >= 0 && occlusion <= 1);
  RESECTAR_CHECK_OPTION(stereo_baseline_mm >= 1 && stereo_baseline_mm <= 20);
  RESECTAR_CHECK_OPTION(lesion_radius_mm >= 0 && lesion_radius_mm <= 15);
  RESECTAR_CHECK_OPTION(background_detail >= 0 && background_detail <= 1);
  RESECTAR_CHECK_OPTION(tools >= 0 && tools <= 2);
  RESECTAR_CHECK_OPTION(motion_amplitude_mm >= 0 && motion_amplitude_mm <= 40 && motion_rate_hz >= 0 && motion_rate_hz <= 5);
  RESECTAR_CHECK_OPTION(fem_element_mm >= 2 && fem_element_mm <= 20);
  RESECTAR_CHECK_OPTION_MSG(young_min_kpa > 0 && young_min_kpa <= young_max_kpa, "--young-min must not exceed --young-max");
  return true;
}

json PhantomOptions::ToJson() const {
  const bool builtin = organ == "kidney" || organ == "uterus";
  json j = {{"seed", seed}, {"organ", builtin ? organ : fs::path(organ).filename().string()},
            {"num_tumours", num_tumours},
            {"tumour_diameter_mm", {tumour_min_diameter_mm, tumour_max_diameter_mm}},
            {"tumour_depth_mm", {tumour_min_depth_mm, tumour_max_depth_mm}}, {"lobulated", lobulated},
            {"deformation", deformation}, {"exploration_s", exploration_s}, {"live_s", live_s},
            {"fps", fps}, {"width", width}, {"height", height}, {"fov_deg", fov_deg},
            {"noise_sigma", noise_sigma}, {"occlusion", occlusion}, {"label_volume", label_volume},
            {"stereo", stereo}, {"stereo_baseline_mm", stereo_baseline_mm},
            {"background_detail", background_detail},
            {"deformation_model", deformation_model == DeformationModel::kFem ? "fem" : "analytic"}};
  if (deformation_model == DeformationModel::kFem) {
    j["fem"] = {{"tools", tools}, {"element_mm", fem_element_mm}, {"young_kpa", {young_min_kpa, young_max_kpa}}};
  }
  if (calibration_captures > 0) j["calibration_captures"] = calibration_captures;
  // Only when asked for: the phantoms written before these options keep their bytes.
  if (motion != io::TissueMotion::Kind::kNone)
    j["motion"] = {{"kind", io::ToString(motion)}, {"amplitude_mm", motion_amplitude_mm}, {"rate_hz", motion_rate_hz}};
  if (depth_maps) j["depth_maps"] = true;
  if (area_masks) j["area_masks"] = true;
  if (lesion_radius_mm > 0) j["lesion_radius_mm"] = lesion_radius_mm;
  if (!builtin) j["organ_is_file"] = true;  // the file itself is not part of the case's options
  return j;
}

PhantomOptions PhantomOptions::FromJson(const json& j, const std::string& source) {
  if (!j.is_object()) throw base::FormatError(source, "must be a JSON object of phantom options");
  PhantomOptions o;
  auto get = [&](const char* key, auto& value) {
    if (!j.contains(key)) return;
    try {
      j.at(key).get_to(value);
    } catch (const json::exception&) {
      throw base::FormatError(source, "has the wrong type", std::string("field '") + key + "'");
    }
  };
  auto get_range = [&](const char* key, double& lo, double& hi) {
    if (!j.contains(key)) return;
    const json& r = j.at(key);
    if (!r.is_array() || r.size() != 2 || !r[0].is_number() || !r[1].is_number()) {
      throw base::FormatError(source, "must be [min, max]", std::string("field '") + key + "'");
    }
    lo = r[0].get<double>();
    hi = r[1].get<double>();
  };
  get("seed", o.seed);
  get("organ", o.organ);
  if (j.value("organ_is_file", false)) {
    throw base::FormatError(source, "names a custom organ surface (" + o.organ +
                                        "); regenerate with resectar phantom --organ FILE",
                            "field 'organ'");
  }
  get("num_tumours", o.num_tumours);
  get_range("tumour_diameter_mm", o.tumour_min_diameter_mm, o.tumour_max_diameter_mm);
  get_range("tumour_depth_mm", o.tumour_min_depth_mm, o.tumour_max_depth_mm);
  get("lobulated", o.lobulated);
  get("deformation", o.deformation);
  o.deformation_model = DeformationModel::kAnalytic;  // absent in phantoms written before issue 11
  if (j.contains("deformation_model")) {
    const json& m = j.at("deformation_model");
    if (m == "fem") o.deformation_model = DeformationModel::kFem;
    else if (m == "analytic") o.deformation_model = DeformationModel::kAnalytic;
    else throw base::FormatError(source, "must be \"fem\" or \"analytic\"", "field 'deformation_model'");
  }
  if (j.contains("fem")) {
    const json& f = j.at("fem");
    try {
      o.tools = f.value("tools", o.tools);
      o.fem_element_mm = f.value("element_mm", o.fem_element_mm);
      if (f.contains("young_kpa")) {
        o.young_min_kpa = f.at("young_kpa").at(0).get<double>();
        o.young_max_kpa = f.at("young_kpa").at(1).get<double>();
      }
    } catch (const json::exception&) {
      throw base::FormatError(source, "has the wrong type", "field 'fem'");
    }
  }
  get("exploration_s", o.exploration_s);
  get("live_s", o.live_s);
  get("fps", o.fps);
  get("width", o.width);
  get("height", o.height);
  get("fov_deg", o.fov_deg);
  get("noise_sigma", o.noise_sigma);
  get("occlusion", o.occlusion);
  get("label_volume", o.label_volume);
  get("stereo", o.stereo);
  get("stereo_baseline_mm", o.stereo_baseline_mm);
  get("background_detail", o.background_detail);
  get("calibration_captures", o.calibration_captures);
  if (j.contains("motion")) {
    try {
      const json& m = j.at("motion");
      o.motion = io::ParseTissueMotionKind(m.at("kind").get<std::string>());
      o.motion_amplitude_mm = m.value("amplitude_mm", 0.0);
      o.motion_rate_hz = m.value("rate_hz", 0.0);
    } catch (const std::exception& e) {
      throw base::FormatError(source, std::string("is not a motion: ") + e.what(), "field 'motion'");
    }
  }
  get("depth_maps", o.depth_maps);
  get("area_masks", o.area_masks);
  get("lesion_radius_mm", o.lesion_radius_mm);
  if (!o.Check()) {
    throw base::FormatError(source, "holds invalid phantom options: " + base::LastOptionFailure());
  }
  return o;
}

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// ---------------------------------------------------------------- shapes

// The organ in its canonical frame: centred, long axis x, the side the camera sees is +z.
TriMesh MakeOrgan(const PhantomOptions& o, std::uint32_t seed) {
  TriMesh m;
  if (o.organ == "kidney") {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> s(0.95, 1.05);
    // The bean of geometry::MakeKidneyBean has its hilum on −y; here the camera looks from +z.
    m = geometry::MakeKidneyBean({55.0 * s(rng), 30.0 * s(rng), 22.5 * s(rng)}, 5);
  } else if (o.organ == "uterus") {
    // A pear: wider fundus (+x), narrower towards the cervix.
    m = geometry::MakeIcosphere(5, 1.0);
    for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
      Eigen::Vector3d p = m.V.row(i).transpose();
      const double taper = 0.75 + 0.25 * p.x();
      m.V.row(i) << 40.0 * p.x(), 30.0 * taper * p.y(), 25.0 * taper * p.z();
    }
  } else {
    m = io::ReadMesh(o.organ).mesh;
    m = geometry::RepairSurface(m, o.organ, {}, nullptr);
    // Principal axes: long axis to x.
    const Eigen::RowVector3d c = m.V.colwise().mean();
    Eigen::MatrixX3d q = m.V.rowwise() - c;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(q.transpose() * q);
    Eigen::Matrix3d axes = eig.eigenvectors().rowwise().reverse();  // largest first
    if (axes.determinant() < 0) axes.col(2) *= -1;
    m.V = q * axes;
  }
  // Seeded low-frequency bumps: every seed gives its own organ, still smooth.
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::Vector3d p = m.V.row(i).transpose();
    const double bump = 1.0 + 0.04 * ValueNoise(p / 25.0, seed + 7);
    m.V.row(i) = (p * bump).transpose();
  }
  m.V = m.V.rowwise() - m.V.colwise().mean();
  return m;
}

TriMesh MakeTumour(double radius, const Eigen::Vector3d& centre, bool lobulated, std::uint32_t seed) {
  TriMesh t = geometry::MakeIcosphere(3, 1.0);
  for (Eigen::Index i = 0; i < t.V.rows(); ++i) {
    const Eigen::Vector3d u = t.V.row(i).transpose();
    const double r = radius * (lobulated ? 1.0 + 0.28 * ValueNoise(u * 1.6, seed) : 1.0);
    t.V.row(i) = (centre + r * u).transpose();
  }
  return t;
}

// ---------------------------------------------------------------- deformation

// Smooth intra-operative deformation of the canonical frame (not StVK): bending of the long
// axis in the x-z plane, compression along z (volume kept), and local indentations (a
// retractor or the tray pressing), one over each tumour's region. An indentation is Gaussian
// across the surface and decays slowly into the depth, as under a load on an elastic body, so
// that it moves sub-surface tumours by millimetres that no rigid motion explains (the issue:
// a rigid registration of the default case must leave ≥ 4 mm tumour errors) while stretching
// the surface by a few per cent.
struct Dent {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  // on the surface (canonical frame)
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // outward; the dent pushes against it
};

struct Deformation {
  double magnitude = 1.0;
  double bend_radius = 600.0;    // [mm] at magnitude 1
  double compression = 0.02;     // along z at magnitude 1
  double dent_depth = 7.0;       // [mm] at magnitude 1
  double dent_sigma = 20.0;      // across the surface [mm]
  double dent_decay = 100.0;     // into the depth [mm]
  std::vector<Dent> dents;

  Eigen::Vector3d Apply(const Eigen::Vector3d& p) const {
    if (magnitude <= 0) return p;
    Eigen::Vector3d q = Apply0(p);
    Eigen::Vector3d push = Eigen::Vector3d::Zero();
    for (const Dent& d : dents) {
      // Measured in the rest frame, so that each dent sits where it was chosen.
      const Eigen::Vector3d r = p - d.centre;
      const double depth = std::max(0.0, -r.dot(d.normal));
      const Eigen::Vector3d across = r - r.dot(d.normal) * d.normal;
      const double g = std::exp(-across.squaredNorm() / (2 * dent_sigma * dent_sigma)) * std::exp(-depth / dent_decay);
      // The dent's direction moved with the bending (its normal rotated by the bend angle).
      const double theta = d.centre.x() / (bend_radius / magnitude);
      const Eigen::Vector3d n = Eigen::AngleAxisd(-theta, Eigen::Vector3d::UnitY()) * d.normal;
      push += dent_depth * magnitude * g * n;
    }
    return q - push;
  }
  // Bending and compression only.
  Eigen::Vector3d Apply0(const Eigen::Vector3d& p) const {
    const double R = bend_radius / magnitude;
    const double theta = p.x() / R;
    Eigen::Vector3d q((R - p.z()) * std::sin(theta), p.y(), R - (R - p.z()) * std::cos(theta));
    const double cz = 1.0 - compression * magnitude;
    return Eigen::Vector3d(q.x() / std::sqrt(cz), q.y() / std::sqrt(cz), q.z() * cz);
  }
  TriMesh Apply(const TriMesh& m) const {
    TriMesh out = m;
    for (Eigen::Index i = 0; i < m.V.rows(); ++i) out.V.row(i) = Apply(Eigen::Vector3d(m.V.row(i).transpose())).transpose();
    return out;
  }
};

// ---------------------------------------------------------------- textures

// A square texture image (RGB floats in [0,1]) sampled with mirrored repeat, bilinear.
struct Texture {
  int size = 0;
  double mm_per_texel = 0.25;
  std::vector<Eigen::Vector3f> texels;
  Eigen::Vector3f Sample(double u_mm, double v_mm) const {
    const double inv = 1.0 / mm_per_texel;
    double u = std::abs(u_mm * inv), v = std::abs(v_mm * inv);
    const double period = 2.0 * (size - 1);
    auto mirror = [&](double t) {
      t -= period * std::floor(t / period);
      return t > size - 1 ? period - t : t;
    };
    u = mirror(u);
    v = mirror(v);
    const int x0 = std::min(size - 2, static_cast<int>(u)), y0 = std::min(size - 2, static_cast<int>(v));
    const float fx = static_cast<float>(u - x0), fy = static_cast<float>(v - y0);
    const auto& a = texels[y0 * size + x0];
    const auto& b = texels[y0 * size + x0 + 1];
    const auto& c = texels[(y0 + 1) * size + x0];
    const auto& d = texels[(y0 + 1) * size + x0 + 1];
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy;
  }
};

// The coloured lesion's dye (linear RGB albedo): a methylene-blue mark, far from the tissue's reds.
const Eigen::Vector3f kLesionColour(0.10f, 0.24f, 0.62f);

// Capsule of the organ: colour variation, a vessel network (ridged noise), fine speckle.
Texture OrganTexture(std::uint32_t seed) {
  Texture t;
  t.size = 768;
  t.mm_per_texel = 0.16;
  t.texels.resize(static_cast<std::size_t>(t.size) * t.size);
  for (int y = 0; y < t.size; ++y)
    for (int x = 0; x < t.size; ++x) {
      const Eigen::Vector3d p(x * t.mm_per_texel, y * t.mm_per_texel, 0.0);
      const double variation = FractalNoise(p / 9.0, seed + 1, 3);
      const double speckle = FractalNoise(p / 0.6, seed + 2, 2);
      const double ridge1 = std::abs(FractalNoise(p / 7.0, seed + 3, 3));
      const double ridge2 = std::abs(FractalNoise(p / 3.0, seed + 4, 2));
      const double r1 = ridge1 / 0.035, r2 = ridge2 / 0.03;
      const double vessel = std::max(std::exp(-r1 * r1), 0.6 * std::exp(-r2 * r2));
      Eigen::Vector3f c(0.62f, 0.17f, 0.15f);
      c *= static_cast<float>(0.82 + 0.30 * variation + 0.12 * speckle);
      // Capsule micro-texture: small pale and dark spots (~1 mm), the blob-like detail that SIFT
      // and SfM lock on to (a smooth capsule alone gives a few dozen features per frame).
      const Cell spots = CellNoise(p.x() / 1.3, p.y() / 1.3, seed + 5);
      const double spot = std::exp(-std::pow(spots.f1 / 0.28, 2)) * spots.value;
      c *= static_cast<float>(1.0 + 0.32 * spot);
      const Eigen::Vector3f vessel_colour(0.28f, 0.04f, 0.16f);
      c = c * static_cast<float>(1 - 0.85 * vessel) + vessel_colour * static_cast<float>(0.85 * vessel);
      t.texels[y * t.size + x] = c.cwiseMax(0.0f).cwiseMin(1.0f);
    }
  return t;
}

// The tray and surroundings: fat lobules (yellow), red vessels, darker neighbouring tissue.
Texture BackgroundTexture(std::uint32_t seed) {
  Texture t;
  t.size = 1024;
  t.mm_per_texel = 0.45;
  t.texels.resize(static_cast<std::size_t>(t.size) * t.size);
  for (int y = 0; y < t.size; ++y)
    for (int x = 0; x < t.size; ++x) {
      const Eigen::Vector3d p(x * t.mm_per_texel, y * t.mm_per_texel, 0.0);
      const double lobules = FractalNoise(p / 5.0, seed + 11, 3);
      const double tissue = FractalNoise(p / 40.0, seed + 12, 2);
      const double rv = FractalNoise(p / 12.0, seed + 13, 3) / 0.03;
      const double vessel = std::exp(-rv * rv);
      Eigen::Vector3f fat(0.86f, 0.62f, 0.26f);
      fat *= static_cast<float>(0.8 + 0.25 * lobules);
      const Eigen::Vector3f dark(0.45f, 0.22f, 0.25f);
      const float mix = static_cast<float>(std::clamp(0.5 + 1.5 * tissue, 0.0, 1.0));
      Eigen::Vector3f c = fat * mix + dark * (1 - mix);
      // Fat lobules: cells of ~4 mm with their own brightness and darker, reddish septa.
      const Cell lobule = CellNoise(p.x() / 4.0, p.y() / 4.0, seed + 14);
      const double septum = std::exp(-std::pow((lobule.f2 - lobule.f1) / 0.09, 2));
      c *= static_cast<float>(1.0 + 0.12 * lobule.value);
      c = c * static_cast<float>(1 - 0.45 * septum) + Eigen::Vector3f(0.55f, 0.18f, 0.14f) * static_cast<float>(0.45 * septum);
      c = c * static_cast<float>(1 - 0.6 * vessel) + Eigen::Vector3f(0.6f, 0.08f, 0.08f) * static_cast<float>(0.6 * vessel);
      t.texels[y * t.size + x] = c.cwiseMax(0.0f).cwiseMin(1.0f);
    }
  return t;
}

// ---------------------------------------------------------------- cameras

Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, double roll) {
  // Near-vertical views fall back to +y as "up", as they always have (keeps phantom bytes).
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d up = std::abs(z.z()) > 0.99 ? Eigen::Vector3d(0, 1, 0) : Eigen::Vector3d(0, 0, 1);
  return geometry::CameraLookingAt(eye, target, roll, up);
}

// The exploration survey at time tau: azimuth, elevation and distance wander smoothly.
Eigen::Isometry3d ExplorationPose(double tau, double length, double phase, const Eigen::Vector3d& centre) {
  const double s = tau / length;
  const double azimuth = phase + 100.0 * kDeg * std::sin(2 * kPi * 0.8 * s) + 25.0 * kDeg * std::sin(2 * kPi * 2.3 * s);
  const double elevation = 50.0 * kDeg + 20.0 * kDeg * std::sin(2 * kPi * 1.3 * s + 0.7);
  const double distance = 105.0 + 42.0 * std::sin(2 * kPi * 1.1 * s + 0.4);
  const Eigen::Vector3d dir(std::cos(elevation) * std::cos(azimuth), std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
  const Eigen::Vector3d target = centre + Eigen::Vector3d(12.0 * std::sin(2 * kPi * 1.7 * s), 8.0 * std::sin(2 * kPi * 1.9 * s + 1), 0);
  return LookAt(target + distance * dir, target, 8.0 * kDeg * std::sin(2 * kPi * 0.9 * s));
}

// The exploration's time warp: two fast sweeps (3× speed) where motion blur appears.
double ExplorationTau(double t, double length) {
  const double a0 = 0.30 * length, a1 = 0.36 * length, b0 = 0.68 * length, b1 = 0.73 * length;
  auto fast = [&](double x, double lo, double hi) { return std::clamp(x, lo, hi) - lo; };
  const double tau = t + 2.0 * (fast(t, a0, a1) + fast(t, b0, b1));
  return tau * length / (length + 2.0 * ((a1 - a0) + (b1 - b0)));
}

struct LiveEvents {
  double out_of_view_start, out_of_view_end, blackout_start, blackout_end;
};

Eigen::Isometry3d LivePose(double t, double length, const LiveEvents& e, const Eigen::Vector3d& centre) {
  const double s = t / length;
  const double azimuth = -40.0 * kDeg + 18.0 * kDeg * std::sin(2 * kPi * 0.9 * s);
  const double elevation = 58.0 * kDeg + 8.0 * kDeg * std::sin(2 * kPi * 1.4 * s);
  const double distance = 95.0 + 15.0 * std::sin(2 * kPi * 1.2 * s);
  Eigen::Vector3d target = centre;
  // Out of view: the scope pans ~130 mm away and comes back (smooth in and out).
  if (t > e.out_of_view_start - 1.0 && t < e.out_of_view_end + 1.0) {
    const double u = std::clamp(std::min(t - (e.out_of_view_start - 1.0), (e.out_of_view_end + 1.0) - t), 0.0, 1.0);
    target += u * u * (3 - 2 * u) * Eigen::Vector3d(0, 130, 0);
  }
  const Eigen::Vector3d dir(std::cos(elevation) * std::cos(azimuth), std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
  return LookAt(target + distance * dir, target, 0.0);
}

// ---------------------------------------------------------------- output helpers

std::string PoseRow(int frame, double time, const Eigen::Isometry3d& T) {
  std::ostringstream o;
  o.precision(10);
  o << frame << ',' << time;
  const Eigen::Matrix3d R = T.linear();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) o << ',' << R(r, c);
  for (int k = 0; k < 3; ++k) o << ',' << T.translation()[k];
  return o.str();
}

}  // namespace

namespace {
PhantomResult GeneratePhantomInto(const fs::path& out, const PhantomOptions& o, const base::Progress& progress);
}  // namespace

PhantomResult GeneratePhantom(const fs::path& out, const PhantomOptions& o, const base::Progress& progress) {
  base::CheckOptions(o, "phantom");
  std::error_code ec;
  if (fs::exists(out, ec) && (!fs::is_directory(out, ec) || !fs::is_empty(out, ec))) {
    throw base::InputError(out.string() + ": exists and is not an empty folder; the phantom is written only into a new or empty one");
  }
  const fs::path parent = fs::absolute(out).parent_path();
  fs::create_directories(parent, ec);
  if (ec) throw base::IoError(parent.string(), "cannot create: " + ec.message());
  // Written beside `out` and moved in complete: a failed or killed run leaves no half case.
  base::ResultTransaction tx("phantom");
  const PhantomResult result = GeneratePhantomInto(tx.Stage(out), o, progress);
  progress.ThrowIfCancelled();
  tx.Commit();
  return result;
}

namespace {
// The pre-operative organ and its tumours in the canonical frame: each tumour on the side the
// camera sees, inside with its depth, apart from the others.
struct PreopModel {
  TriMesh organ;
  std::unique_ptr<geometry::SurfaceQuery> query;
  Eigen::MatrixX3d normals;  // per organ vertex
  std::vector<TriMesh> tumours;
  std::vector<double> radii;  // [mm]
};

PreopModel MakePreopModel(const PhantomOptions& o, std::mt19937& rng) {
  PreopModel m;
  m.organ = MakeOrgan(o, o.seed);
  m.query = std::make_unique<geometry::SurfaceQuery>(m.organ);
  m.normals = geometry::VertexNormals(m.organ);
  const TriMesh& organ = m.organ;
  const geometry::SurfaceQuery& organ_query = *m.query;
  const Eigen::MatrixX3d& normals = m.normals;
  std::vector<TriMesh>& tumours = m.tumours;
  std::vector<double>& radii = m.radii;
  std::uniform_real_distribution<double> diameter(o.tumour_min_diameter_mm, o.tumour_max_diameter_mm);
  std::uniform_real_distribution<double> depth(o.tumour_min_depth_mm, o.tumour_max_depth_mm);
  std::uniform_int_distribution<int> vertex(0, static_cast<int>(organ.V.rows()) - 1);
  for (int i = 0; i < o.num_tumours; ++i) {
    bool placed = false;
    for (int attempt = 0; attempt < 500 && !placed; ++attempt) {
      const int v = vertex(rng);
      const double r = 0.5 * diameter(rng), d = depth(rng);
      if (normals(v, 2) < 0.3) continue;  // on the side the camera sees
      const Eigen::Vector3d centre = organ.V.row(v).transpose() - (d + r) * normals.row(v).transpose();
      // Inside with its depth, and apart from the other tumours.
      if (organ_query.SignedDistance(centre) > -(r + 0.8 * d)) continue;
      bool clear = true;
      for (std::size_t k = 0; k < tumours.size(); ++k) {
        if ((Eigen::Vector3d(tumours[k].V.colwise().mean()) - centre).norm() < r + radii[k] + 6.0) clear = false;
      }
      if (!clear) continue;
      TriMesh t = MakeTumour(r, centre, o.lobulated, o.seed + 31 * i);
      bool inside = true;
      for (Eigen::Index k = 0; k < t.V.rows() && inside; ++k) inside = organ_query.Inside(t.V.row(k).transpose());
      if (!inside) continue;
      tumours.push_back(t);
      radii.push_back(r);
      placed = true;
    }
    if (!placed) {
      throw base::InputError("phantom: cannot place tumour " + std::to_string(i + 1) +
                             " with these sizes and depths inside the organ");
    }
  }
  return m;
}

// The scanner frame of the pre-operative files: a rotation and an offset, as a CT would give.
Eigen::Isometry3d PreopFromCanonical() {
  Eigen::Isometry3d preop_from_canonical = Eigen::Isometry3d::Identity();
  preop_from_canonical.linear() = (Eigen::AngleAxisd(0.35, Eigen::Vector3d::UnitZ()) *
                                   Eigen::AngleAxisd(-0.2, Eigen::Vector3d::UnitX())).toRotationMatrix();
  preop_from_canonical.translation() = Eigen::Vector3d(-68.0, -171.0, -242.0);
  return preop_from_canonical;
}

TriMesh ToPreop(TriMesh m, const Eigen::Isometry3d& preop_from_canonical) {
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) m.V.row(i) = (preop_from_canonical * Eigen::Vector3d(m.V.row(i).transpose())).transpose();
  return m;
}

// preop/organ.stl and preop/tumour_NN.stl (RAS) and the case manifest that names them.
io::CaseManifest WritePreopFiles(const fs::path& out, const PhantomOptions& o, const PreopModel& model) {
  const Eigen::Isometry3d preop_from_canonical = PreopFromCanonical();
  auto to_preop = [&](const TriMesh& m) { return ToPreop(m, preop_from_canonical); };
  const TriMesh& organ = model.organ;
  const std::vector<TriMesh>& tumours = model.tumours;
  io::WriteMesh(out / "preop" / "organ.stl", to_preop(organ), io::Space::kRAS);
  io::CaseManifest manifest;
  manifest.name = "phantom-" + (o.organ == "kidney" || o.organ == "uterus" ? o.organ : std::string("custom")) +
                  "-seed" + std::to_string(o.seed);
  manifest.organ_type = o.organ == "uterus" ? "uterus" : "kidney";
  manifest.preop_space = "RAS";
  manifest.organ = "preop/organ.stl";
  for (std::size_t i = 0; i < tumours.size(); ++i) {
    char name[48];
    std::snprintf(name, sizeof(name), "preop/tumour_%02zu.stl", i + 1);
    io::WriteMesh(out / name, to_preop(tumours[i]), io::Space::kRAS);
    manifest.tumours.push_back({"T" + std::to_string(i + 1), name, 5.0});
  }

  return manifest;
}

// The intra-operative truth: the organ and tumours deformed (an indentation over each tumour,
// bending, compression), resting on the tray (z = 0) in the scene frame.
// A solved FEM truth as phantom_fem.json keeps it: the displacements at the pre-operative
// surfaces' own vertices (rounded to 0.1 µm by SimulateFemTruth, so stored exactly), what was
// drawn and the checks.
struct FemSolution {
  Eigen::MatrixX3d organ;
  std::vector<Eigen::MatrixX3d> tumours;
  json drawn, checks;
};

constexpr const char* kFemSolutionFile = "phantom_fem.json";

json FlatRows(const Eigen::MatrixX3d& u) {
  json a = json::array();
  for (Eigen::Index i = 0; i < u.rows(); ++i)
    for (int d = 0; d < 3; ++d) a.push_back(u(i, d));
  return a;
}

void WriteFemSolution(const fs::path& path, const PhantomOptions& o, const FemSolution& s) {
  json tumours = json::array();
  for (const auto& t : s.tumours) tumours.push_back(FlatRows(t));
  json phantom = o.ToJson();
  const json j = {{"schema_version", 1},
                  {"what", "the phantom's CalculiX truth: displacements [mm] of the pre-operative organ's and tumours' "
                           "vertices (x, y, z per vertex, in their files' order), solved for these phantom options"},
                  {"phantom", phantom}, {"drawn", s.drawn}, {"checks", s.checks},
                  {"organ_displacement_mm", FlatRows(s.organ)}, {"tumour_displacement_mm", tumours}};
  base::WriteFileAtomic(path, j.dump() + "\n");
}

Eigen::MatrixX3d ReadRows(const json& a, Eigen::Index rows, const std::string& source, const std::string& field) {
  if (!a.is_array() || a.size() != static_cast<std::size_t>(3 * rows)) {
    throw base::FormatError(source, "must hold 3 numbers for each of the surface's " + std::to_string(rows) +
                                        " vertices (the file was solved for another model)", "field '" + field + "'");
  }
  Eigen::MatrixX3d u(rows, 3);
  for (Eigen::Index i = 0; i < rows; ++i)
    for (int d = 0; d < 3; ++d) {
      const json& v = a[static_cast<std::size_t>(3 * i + d)];
      if (!v.is_number() || !std::isfinite(v.get<double>())) {
        throw base::FormatError(source, "holds a value that is not a finite number at vertex " + std::to_string(i),
                                "field '" + field + "'");
      }
      u(i, d) = v.get<double>();
    }
  return u;
}

FemSolution ReadFemSolution(const fs::path& path, const PhantomOptions& o, const PreopModel& model) {
  const std::string source = path.string();
  const json j = json::parse(base::ReadFileBytes(path), nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw base::FormatError(source, "is not a JSON object");
  if (j.value("schema_version", 0) != 1) throw base::FormatError(source, "has an unknown schema_version (1 expected)");
  if (!j.contains("phantom") || j.at("phantom") != o.ToJson()) {
    throw base::InputError(source + " was solved for other phantom options than phantom.json's; delete it to solve "
                           "the FEM truth again");
  }
  FemSolution s;
  s.drawn = j.value("drawn", json());
  s.checks = j.value("checks", json());
  if (!s.drawn.is_object() || !s.checks.is_object()) throw base::FormatError(source, "lacks 'drawn' or 'checks'");
  s.organ = ReadRows(j.value("organ_displacement_mm", json()), model.organ.V.rows(), source, "organ_displacement_mm");
  const json t = j.value("tumour_displacement_mm", json());
  if (!t.is_array() || t.size() != model.tumours.size()) {
    throw base::FormatError(source, "must hold one array per tumour (" + std::to_string(model.tumours.size()) + ")",
                            "field 'tumour_displacement_mm'");
  }
  for (std::size_t i = 0; i < model.tumours.size(); ++i) {
    s.tumours.push_back(ReadRows(t[i], model.tumours[i].V.rows(), source, "tumour_displacement_mm[" + std::to_string(i) + "]"));
  }
  return s;
}

struct IntraopTruth {
  Deformation deformation;
  TriMesh organ;
  std::vector<TriMesh> tumours;
  double lift = 0.0;  // the shift along z that puts the organ on the tray [mm]
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double max_strain = 0.0;  // the largest stretch of organ edges
  nlohmann::json fem;       // with the fem model: what was drawn and the checks
  FemSolution solution;      // with the fem model: the displacements (phantom_fem.json)
  double fem_seconds = 0.0;  // meshing and solving (0 when cached)
};

// The CalculiX truth's files kept in ground_truth/fem/: the deck, the solver's printed results
// and convergence logs. Dropped: the binary-ish .frd (its header has the date and time, which
// would break "same options, same bytes"), SPOOLES' log and the mesh files the deck repeats.
void TidyFemFolder(const fs::path& dir) {
  std::error_code ec;
  for (const char* name : {"job.frd", "job.12d", "spooles.out"}) fs::remove(dir / name, ec);
  fs::remove_all(dir / "mesh", ec);
}

IntraopTruth DeformToScene(const PhantomOptions& o, const PreopModel& model, std::mt19937& rng, const fs::path& fem_dir,
                           const base::Progress& progress) {
  const TriMesh& organ = model.organ;
  const Eigen::MatrixX3d& normals = model.normals;
  const std::vector<TriMesh>& tumours = model.tumours;
  IntraopTruth truth;
  if (o.deformation_model == PhantomOptions::DeformationModel::kFem) {
    // The FEM's draws come from a stream of their own: what is drawn after them is the same
    // whether the solve runs or comes from a cached solution.
    std::mt19937 fem_rng(rng());
    FemSolution solution;
    if (!o.fem_solution.empty()) {
      solution = ReadFemSolution(o.fem_solution, o, model);
      base::LogInfo() << "FEM truth: the solved displacements of " << o.fem_solution.string()
                      << " (not solved again; delete that file to re-solve)";
    } else {
      FemTruthOptions fo;
      fo.tools = o.tools;
      fo.element_size_mm = o.fem_element_mm;
      fo.young_min_kpa = o.young_min_kpa;
      fo.young_max_kpa = o.young_max_kpa;
      fo.solver.threads = 1;  // single-threaded: the same bytes on every machine (issue 11)
      const FemTruth fem = SimulateFemTruth(organ, normals, tumours, fo, fem_rng, fem_dir, progress);
      TidyFemFolder(fem_dir);
      solution = {fem.organ_displacement_mm, fem.tumour_displacements_mm, fem.drawn, fem.checks};
      truth.fem_seconds = fem.seconds_mesh + fem.seconds_solve;
    }
    truth.organ = organ;
    truth.organ.V += solution.organ;
    for (std::size_t i = 0; i < tumours.size(); ++i) {
      truth.tumours.push_back(tumours[i]);
      truth.tumours.back().V += solution.tumours[i];
    }
    truth.fem = {{"model", "fem"}, {"drawn", solution.drawn}, {"checks", solution.checks}};  // no times: same bytes
    truth.solution = std::move(solution);
  } else {
    truth.deformation.magnitude = o.deformation;
  }
  Deformation& deformation = truth.deformation;
  // One indentation over each tumour: centred on the organ surface near the point above it
  // (a few mm off), pushing along the surface normal there.
  for (std::size_t i = 0; o.deformation_model == PhantomOptions::DeformationModel::kAnalytic && i < tumours.size(); ++i) {
    const Eigen::Vector3d c = tumours[i].V.colwise().mean().transpose();
    std::vector<std::pair<double, int>> nearest;
    for (Eigen::Index v = 0; v < organ.V.rows(); ++v) {
      if (normals(v, 2) < 0.3) continue;
      nearest.emplace_back((Eigen::Vector3d(organ.V.row(v).transpose()) - c).squaredNorm(), static_cast<int>(v));
    }
    const std::size_t keep = std::min<std::size_t>(40, nearest.size());
    std::partial_sort(nearest.begin(), nearest.begin() + keep, nearest.end());
    const int v = nearest[std::uniform_int_distribution<std::size_t>(0, keep - 1)(rng)].second;
    deformation.dents.push_back({organ.V.row(v).transpose(), normals.row(v).transpose()});
  }
  TriMesh& organ_scene = truth.organ;
  std::vector<TriMesh>& tumours_scene = truth.tumours;
  if (truth.fem.is_null()) {
    organ_scene = deformation.Apply(organ);
    for (const auto& t : tumours) tumours_scene.push_back(deformation.Apply(t));
  }
  // On the tray: the rigid placement after the deformation (the fem's clamped base stays at rest).
  const double lift = truth.lift = -organ_scene.V.col(2).minCoeff();
  organ_scene.V.col(2).array() += lift;
  for (auto& s : tumours_scene) s.V.col(2).array() += lift;
  truth.centre = organ_scene.V.colwise().mean();
  // Strain of the field: the largest stretch of organ edges.
  double& max_strain = truth.max_strain;
  for (Eigen::Index f = 0; f < organ.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int a = organ.F(f, k), b = organ.F(f, (k + 1) % 3);
      const double l0 = (organ.V.row(a) - organ.V.row(b)).norm();
      const double l1 = (organ_scene.V.row(a) - organ_scene.V.row(b)).norm();
      if (l0 > 0) max_strain = std::max(max_strain, std::abs(l1 / l0 - 1.0));
    }

  return truth;
}

// The two incision ports of the phantom, above the organ, in the scene frame [mm].
constexpr const char* kPortNames[2] = {"left", "right"};
std::array<Eigen::Vector3d, 2> PortsInScene(const Eigen::Vector3d& centre) {
  return {centre + Eigen::Vector3d(-70, 60, 150), centre + Eigen::Vector3d(70, 60, 150)};
}

// ports.json: the ports in the laparoscope frame of exploration frame 0 (camera_from_scene T0).
void WritePorts(const fs::path& path, const Eigen::Isometry3d& T0, const std::array<Eigen::Vector3d, 2>& port_scene) {
  json ports = {{"frame", 0}, {"units", "mm"}, {"frame_of_reference", "laparoscope at exploration frame 0"}};
  json port_list = json::array();
  for (int k = 0; k < 2; ++k) {
    const Eigen::Vector3d p = T0 * port_scene[k];
    port_list.push_back({{"name", kPortNames[k]}, {"position_mm", {p.x(), p.y(), p.z()}}});
  }
  ports["ports"] = port_list;
  base::WriteFileAtomic(path, ports.dump(2) + "\n");
}

// What the videos recorded, for the ground truth.
struct Recording {
  std::string exploration_poses, live_poses, visibility;  // the CSV files' text
  std::string tool_tips;  // stereo: the instruments' tips per live frame (left camera), else empty
  int exploration_frames = 0, live_frames = 0;
  LiveEvents events;
  nlohmann::json lesion;  // the coloured lesion's truth (null: none)
};

// ground_truth/: the camera trajectories, the visible fractions, the intra-operative organ (with
// each vertex's pre-operative position), tumours and margins, truth.json and the true guidance
// rings of each tumour's margin from each port.
void WriteGroundTruth(const fs::path& gt, const PhantomOptions& o, const PreopModel& model, const IntraopTruth& intraop,
                      const Recording& rec, const std::array<Eigen::Vector3d, 2>& port_scene,
                      const base::Progress& progress) {
  const TriMesh& organ = model.organ;
  const geometry::SurfaceQuery& organ_query = *model.query;
  const std::vector<TriMesh>& tumours = model.tumours;
  const std::vector<double>& radii = model.radii;
  const Eigen::Isometry3d preop_from_canonical = PreopFromCanonical();
  const TriMesh& organ_scene = intraop.organ;
  const std::vector<TriMesh>& tumours_scene = intraop.tumours;
  const Deformation& deformation = intraop.deformation;
  const double lift = intraop.lift;
  const double max_strain = intraop.max_strain;
  base::WriteFileAtomic(gt / "exploration_camera_from_scene.csv", rec.exploration_poses);
  base::WriteFileAtomic(gt / "live_camera_from_scene.csv", rec.live_poses);
  base::WriteFileAtomic(gt / "visible_fraction.csv", rec.visibility);
  if (!rec.tool_tips.empty()) base::WriteFileAtomic(gt / "tool_tips.csv", rec.tool_tips);
  // The organ with each vertex's pre-operative position: the correspondence a simulated
  // operator uses to pick model points (annotate --simulate), and that evaluate can use.
  {
    Eigen::MatrixXd preop_position(organ.V.rows(), 3);
    for (Eigen::Index v = 0; v < organ.V.rows(); ++v) {
      preop_position.row(v) = (preop_from_canonical * Eigen::Vector3d(organ.V.row(v).transpose())).transpose();
    }
    io::WriteVtpWithData(gt / "organ.vtp", organ_scene, io::Space::kUnknown, {{"preop_position", preop_position}});
  }
  json tumours_json = json::array();
  for (std::size_t i = 0; i < tumours_scene.size(); ++i) {
    io::WriteMesh(gt / io::StructureFileName("tumour", i), tumours_scene[i]);
    io::WriteMesh(gt / io::StructureFileName("margin", i), geometry::OffsetSurface(tumours_scene[i], 5.0));
    const Eigen::Vector3d c = tumours_scene[i].V.colwise().mean();
    const Eigen::Vector3d c_pre = preop_from_canonical * Eigen::Vector3d(tumours[i].V.colwise().mean().transpose());
    const double top_depth = organ_query.Distance(Eigen::Vector3d(tumours[i].V.colwise().mean().transpose())) - radii[i];
    tumours_json.push_back({{"name", "T" + std::to_string(i + 1)}, {"centroid_scene_mm", {c.x(), c.y(), c.z()}},
                            {"centroid_preop_mm", {c_pre.x(), c_pre.y(), c_pre.z()}},
                            {"diameter_mm", 2 * radii[i]}, {"depth_mm", top_depth}});
  }
  const Eigen::Isometry3d scene_from_preop_rigid = [&] {
    Eigen::Isometry3d lift_T = Eigen::Isometry3d::Identity();
    lift_T.translation() = Eigen::Vector3d(0, 0, lift);
    return lift_T * preop_from_canonical.inverse();
  }();
  json deformation_json = !intraop.fem.is_null()
                              ? json(intraop.fem)
                              : json{{"model", "analytic"}, {"magnitude", o.deformation},
                                     {"bend_radius_mm", deformation.bend_radius / std::max(1e-9, o.deformation)},
                                     {"compression", deformation.compression * o.deformation},
                                     {"indentation_mm", deformation.dent_depth * o.deformation},
                                     {"indentations", static_cast<int>(deformation.dents.size())},
                                     {"indentation_sigma_mm", deformation.dent_sigma},
                                     {"indentation_decay_mm", deformation.dent_decay}};
  deformation_json["max_edge_strain"] = max_strain;
  json truth = {{"units", "mm"},
                {"frame", "scene: tray plane z = -0.05, organ resting on it"},
                {"tumours", tumours_json},
                {"scene_from_preop_without_deformation", io::TransformJson(scene_from_preop_rigid)},
                {"deformation", deformation_json},
                {"live_events_s", {{"out_of_view", {rec.events.out_of_view_start, rec.events.out_of_view_end}},
                                   {"blackout", {rec.events.blackout_start, rec.events.blackout_end}}}},
                {"videos", {{"exploration", {{"frames", rec.exploration_frames}, {"fps", o.fps}}}, {"live", {{"frames", rec.live_frames}, {"fps", o.fps}}}}}};
  if (!rec.lesion.is_null()) truth["lesion"] = rec.lesion;
  base::WriteFileAtomic(gt / "truth.json", truth.dump(2) + "\n");
  // The true guidance rings (DESIGN.md §4) of each tumour's margin from each port, on the true
  // intra-operative shapes; the other tumours are the structures a tool must not cross.
  progress.Report(0.98, "guidance rings");
  json rings = json::array();
  for (std::size_t i = 0; i < tumours_scene.size(); ++i) {
    const TriMesh margin = geometry::OffsetSurface(tumours_scene[i], 5.0);
    std::vector<const TriMesh*> others;
    for (std::size_t k = 0; k < tumours_scene.size(); ++k) if (k != i) others.push_back(&tumours_scene[k]);
    for (int k = 0; k < 2; ++k) {
      const guide::RingResult ring = guide::ComputeGuidanceRing(organ_scene, margin, port_scene[k], others);
      json loops = json::array();
      for (const auto& loop : ring.loops) {
        json l = json::array();
        for (const Eigen::Vector3d& q : loop) l.push_back({q.x(), q.y(), q.z()});
        loops.push_back(l);
      }
      rings.push_back({{"tumour", "T" + std::to_string(i + 1)}, {"port", kPortNames[k]},
                       {"status", guide::RingStatusName(ring.status)}, {"message", ring.message},
                       {"perimeter_mm", ring.perimeter_mm}, {"loops", loops}});
    }
  }
  base::WriteFileAtomic(gt / "rings.json", json({{"units", "mm"}, {"frame", "scene"}, {"margin_mm", 5.0},
                                                  {"rings", rings}}).dump(1) + "\n");
}

// A label map of the pre-operative organ (1) and tumours (2, 3, ...), 0.8 mm voxels, RAS.
void WriteLabelMap(const fs::path& path, const PreopModel& model, io::CaseManifest* manifest) {
  const Eigen::Isometry3d preop_from_canonical = PreopFromCanonical();
  auto to_preop = [&](const TriMesh& m) { return ToPreop(m, preop_from_canonical); };
  const TriMesh& organ = model.organ;
  const std::vector<TriMesh>& tumours = model.tumours;
  // A label map of the pre-operative organ (1) and tumours (2, 3, ...), 0.8 mm voxels.
  io::LabelVolume v;
  const TriMesh organ_pre = to_preop(organ);
  const Eigen::Vector3d lo = organ_pre.V.colwise().minCoeff().transpose().array() - 3.0;
  const Eigen::Vector3d hi = organ_pre.V.colwise().maxCoeff().transpose().array() + 3.0;
  v.spacing = Eigen::Vector3d::Constant(0.8);
  v.origin = lo;
  v.space = io::Space::kRAS;
  for (int a = 0; a < 3; ++a) v.size[a] = static_cast<int>(std::ceil((hi[a] - lo[a]) / 0.8));
  v.labels.assign(v.num_voxels(), 0);
  const geometry::SurfaceQuery q(organ_pre);
  std::vector<std::unique_ptr<geometry::SurfaceQuery>> tq;
  for (const auto& t : tumours) tq.push_back(std::make_unique<geometry::SurfaceQuery>(to_preop(t)));
  for (int k = 0; k < v.size.z(); ++k)
    for (int j = 0; j < v.size.y(); ++j)
      for (int i = 0; i < v.size.x(); ++i) {
        const Eigen::Vector3d p = v.WorldFromIndex(Eigen::Vector3d(i, j, k));
        auto& l = v.labels[i + static_cast<std::size_t>(v.size.x()) * (j + static_cast<std::size_t>(v.size.y()) * k)];
        if (!q.Inside(p)) continue;
        l = 1;
        for (std::size_t t = 0; t < tq.size(); ++t) {
          if (tq[t]->Inside(p)) l = static_cast<std::int32_t>(2 + t);
        }
      }
  io::WriteLabelVolume(path, v);
  manifest->label_volume = "preop/labels.nii.gz";
  manifest->labels[1] = {"organ", manifest->organ_type};
  for (std::size_t t = 0; t < tumours.size(); ++t) {
    manifest->labels[static_cast<int>(2 + t)] = {"tumour", "T" + std::to_string(t + 1)};
  }
}

// The organ and the tray with its surroundings: a large plane (z = -0.05 mm) in 50 mm cells, so
// that cells crossing the camera's near plane (skipped by the rasterizer) are small and out of
// view. The organ's faces come first. The tray sits just under the organ's lowest point (z = 0),
// which rests on it: the registration's support term (issue 17) holds the organ on the plane it
// fits to the tray's points, so a visible gap would be an error in the truth (at −0.5 mm, as
// before, it biased the scale by 0.4 % on the default phantom). 0.05 mm keeps the depth test
// between the two unambiguous in float depth.
TriMesh WithTray(const TriMesh& organ_scene, const Eigen::Vector3d& centre) {
  TriMesh scene = organ_scene;
  constexpr int kCells = 60;
  constexpr double kHalf = 1500.0;
  const Eigen::Index nv = scene.V.rows();
  scene.V.conservativeResize(nv + (kCells + 1) * (kCells + 1), 3);
  for (int j = 0; j <= kCells; ++j)
    for (int i = 0; i <= kCells; ++i) {
      scene.V.row(nv + j * (kCells + 1) + i) << centre.x() - kHalf + 2 * kHalf * i / kCells,
          centre.y() - kHalf + 2 * kHalf * j / kCells, -0.05;
    }
  const Eigen::Index nf = scene.F.rows();
  scene.F.conservativeResize(nf + 2 * kCells * kCells, 3);
  for (int j = 0; j < kCells; ++j)
    for (int i = 0; i < kCells; ++i) {
      const int a = static_cast<int>(nv) + j * (kCells + 1) + i, b = a + 1, c = a + kCells + 1, d = c + 1;
      scene.F.row(nf + 2 * (j * kCells + i)) << a, b, d;
      scene.F.row(nf + 2 * (j * kCells + i) + 1) << a, d, c;
    }
  return scene;
}

// The eyes: the left camera, and with --stereo a right one `stereo_baseline_mm` to its right,
// toed in slightly, with its own small differences of intrinsics (as a calibration finds).
struct Eye {
  Eigen::Isometry3d from_left = Eigen::Isometry3d::Identity();
  geometry::PinholeCamera pinhole;
  std::unique_ptr<geometry::LensDistortion> lens;
  double tool_shift_px = 0.0;  // disparity of the tool shafts (drawn in the image) [px]
};

// The calibration the phantom's cameras have (written as the case's camera.yml) and the eyes
// that render with it.
std::vector<Eye> MakeEyes(const PhantomOptions& o, io::Calibration* out) {
  io::Calibration& calibration = *out;
  calibration.left.width = o.width;
  calibration.left.height = o.height;
  const double f = 0.5 * o.width / std::tan(0.5 * o.fov_deg * kDeg);
  calibration.left.K << f, 0, 0.5 * (o.width - 1) + 3.2, 0, f, 0.5 * (o.height - 1) - 2.1, 0, 0, 1;
  calibration.left.distortion.resize(5);
  calibration.left.distortion << -0.12, 0.05, 0.0005, -0.0003, 0.0;
  std::vector<Eye> eyes(o.stereo ? 2 : 1);
  if (o.stereo) {
    io::CameraIntrinsics right = calibration.left;
    right.K(0, 0) *= 1.004;
    right.K(1, 1) *= 1.004;
    right.K(0, 2) -= 4.1;
    right.K(1, 2) += 1.3;
    right.distortion << -0.115, 0.048, -0.0004, 0.0002, 0.0;
    io::StereoExtrinsics x;
    x.right_from_left_R = Eigen::AngleAxisd(-0.3 * kDeg, Eigen::Vector3d::UnitY()).toRotationMatrix();
    x.right_from_left_t = -x.right_from_left_R * Eigen::Vector3d(o.stereo_baseline_mm, 0, 0);
    calibration.right = right;
    calibration.stereo = x;
    eyes[1].from_left.linear() = x.right_from_left_R;
    eyes[1].from_left.translation() = x.right_from_left_t;
    eyes[1].tool_shift_px = -right.K(0, 0) * o.stereo_baseline_mm / 70.0;  // tools ~70 mm away
  }
  eyes[0].pinhole = io::ToPinhole(calibration.left);
  eyes[0].lens = std::make_unique<geometry::LensDistortion>(calibration.left.K, calibration.left.distortion, o.width, o.height);
  if (o.stereo) {
    eyes[1].pinhole = io::ToPinhole(*calibration.right);
    eyes[1].lens = std::make_unique<geometry::LensDistortion>(calibration.right->K, calibration.right->distortion, o.width, o.height);
  }
  return eyes;
}

}  // namespace

io::Calibration PhantomCalibration(const PhantomOptions& options) {
  io::Calibration c;
  MakeEyes(options, &c);
  return c;
}

namespace {

// The phantom's laparoscope: renders the scene (shading with the albedo), then records it as
// the scope does — lens distortion, the circular field stop, sensor noise — and measures the
// organ's visible fraction in the last rendered view.
class PhantomCamera {
 public:
  PhantomCamera(const PhantomOptions& o, const TriMesh& scene, geometry::AlbedoFn albedo, const TriMesh& organ_scene,
                const geometry::PinholeCamera& pinhole)
      : o_(o), scene_(&scene), albedo_(std::move(albedo)), pinhole_(pinhole), cvrng_(o.seed) {
    // The scope's circular field stop, as in real laparoscopic images.
    cv::Mat field_stop(o.height, o.width, CV_32F);
    const double r = 0.58 * o.width, soft = 0.02 * o.width;
    for (int y = 0; y < o.height; ++y)
      for (int x = 0; x < o.width; ++x) {
        const double d = std::hypot(x - 0.5 * o.width, y - 0.5 * o.height);
        field_stop.at<float>(y, x) = static_cast<float>(std::clamp((r - d) / soft, 0.0, 1.0));
      }
    cv::merge(std::vector<cv::Mat>{field_stop, field_stop, field_stop}, field_stop3_);
    // Organ sample points for the visible fraction.
    const Eigen::MatrixX3d n = geometry::VertexNormals(organ_scene);
    // (The scene's first vertices are the organ's: WithTray appends the tray.)
    for (Eigen::Index i = 0; i < organ_scene.V.rows(); i += 5) samples_.emplace_back(i, n.row(i).transpose());
    // Sensor noise: a few pre-drawn noise fields, one per frame shifted by a random offset, so
    // that noise is cheap and still changes every frame.
    if (o.noise_sigma > 0) {
      for (int k = 0; k < 4; ++k) {
        cv::Mat f(o.height, o.width, CV_32FC3);
        cvrng_.fill(f, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(o.noise_sigma));
        noise_fields_.push_back(f);
      }
    }
    shading_.ambient = 0.12;
    shading_.reference_distance_mm = 120.0;
  }

  // The scene to render from now on (a moving phantom's organ in this frame: same faces, the
  // vertices moved); `scene` must outlive the renders.
  void SetScene(const TriMesh& scene) { scene_ = &scene; }

  // The shaded pinhole image; leaves this view's depth buffer for VisibleFraction and Depth.
  cv::Mat Render(const Eigen::Isometry3d& camera_from_scene, const geometry::PinholeCamera& camera) {
    geometry::Rasterize(*scene_, camera_from_scene, camera, &buffers_);
    depth_ = cv::Mat(buffers_.height, buffers_.width, CV_32F, buffers_.depth.data()).clone();
    return geometry::ShadeImage(*scene_, camera_from_scene, camera, buffers_, albedo_, shading_);
  }

  // The last rendered view's depth, instruments included, as the scope records it (raw pixels):
  // CV_16U in units of 0.01 mm, 0 where there is nothing or it is beyond 655 mm.
  cv::Mat Depth(const geometry::LensDistortion& lens) const {
    cv::Mat z = depth_.clone();
    z.setTo(0.0f, ~(z < 655.0f));  // +inf (empty) and far away
    cv::Mat out;
    lens.ApplyNearest(z).convertTo(out, CV_16U, 100.0);
    return out;
  }

  // What the scope records of a pinhole image (black during a lens-cleaning blackout).
  cv::Mat Finish(cv::Mat img, bool blackout, const geometry::LensDistortion& lens) {
    if (blackout) img.setTo(cv::Scalar(0, 0, 0));
    img = lens.Apply(img);
    cv::Mat f32;
    img.convertTo(f32, CV_32FC3);
    cv::multiply(f32, field_stop3_, f32);
    if (!noise_fields_.empty()) {
      const cv::Mat& n = noise_fields_[cvrng_.uniform(0, static_cast<int>(noise_fields_.size()))];
      const int shift = cvrng_.uniform(0, o_.height);
      f32.rowRange(0, o_.height - shift) += n.rowRange(shift, o_.height);
      if (shift > 0) f32.rowRange(o_.height - shift, o_.height) += n.rowRange(0, shift);
    }
    f32.convertTo(img, CV_8UC3);
    return img;
  }

  // The last rendered view's pixels of the given scene faces (`faces[f]` non-zero) not under
  // `occluder` (pinhole pixels), as the scope records them: CV_8U, 255.
  cv::Mat FaceMask(const std::vector<unsigned char>& faces, const cv::Mat& occluder, const geometry::LensDistortion& lens) const {
    cv::Mat m(buffers_.height, buffers_.width, CV_8U, cv::Scalar(0));
    for (int y = 0; y < buffers_.height; ++y)
      for (int x = 0; x < buffers_.width; ++x) {
        const int f = buffers_.face[buffers_.index(x, y)];
        if (f >= 0 && f < static_cast<int>(faces.size()) && faces[f] && !(occluder.at<unsigned char>(y, x)))
          m.at<unsigned char>(y, x) = 255;
      }
    return lens.ApplyNearest(m);
  }

  // An instrument (a closed mesh in the scene frame) drawn over the last rendered view where it
  // is nearer than the scene: brushed steel lit by the scope's light (Lambert and a Blinn
  // highlight). `mask`, when given, gets its pixels (255).
  void DrawTool(cv::Mat* img, const TriMesh& tool, const Eigen::Isometry3d& camera_from_scene,
                const geometry::PinholeCamera& camera, cv::Mat* mask) {
    geometry::Rasterize(tool, camera_from_scene, camera, &tool_buffers_);
    for (int y = 0; y < tool_buffers_.height; ++y)
      for (int x = 0; x < tool_buffers_.width; ++x) {
        const std::size_t i = tool_buffers_.index(x, y);
        const int f = tool_buffers_.face[i];
        if (f < 0 || !(tool_buffers_.depth[i] < buffers_.depth[i])) continue;
        if (!depth_.empty()) depth_.at<float>(y, x) = std::min(depth_.at<float>(y, x), tool_buffers_.depth[i]);
        const Eigen::Vector3d a = camera_from_scene * tool.V.row(tool.F(f, 0)).transpose();
        const Eigen::Vector3d b = camera_from_scene * tool.V.row(tool.F(f, 1)).transpose();
        const Eigen::Vector3d c = camera_from_scene * tool.V.row(tool.F(f, 2)).transpose();
        const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
        const Eigen::Vector3d v = -((a + b + c) / 3.0).normalized();
        const double lambert = std::abs(n.dot(v));
        const double spec = std::pow(lambert, 30.0);
        const double g = std::clamp(60.0 + 120.0 * lambert + 70.0 * spec, 0.0, 255.0);
        img->at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<unsigned char>(g), static_cast<unsigned char>(g * 0.98),
                                             static_cast<unsigned char>(g * 0.95));
        if (mask) mask->at<unsigned char>(y, x) = 255;
      }
  }

  // The share of the camera-facing organ samples seen in the last rendered view (left eye),
  // inside the field stop and not under `occluder` (non-zero pixels).
  double VisibleFraction(const Eigen::Isometry3d& T, const cv::Mat& occluder) const {
    int facing = 0, seen = 0;
    for (const auto& [v, n] : samples_) {
      const Eigen::Vector3d pc = T * Eigen::Vector3d(scene_->V.row(v).transpose());
      if (pc.z() <= 1.0 || (T.linear() * n).dot(-pc) <= 0) continue;
      ++facing;
      const Eigen::Vector2d px = pinhole_.Project(pc);
      const int x = static_cast<int>(std::lround(px.x())), y = static_cast<int>(std::lround(px.y()));
      if (x < 0 || y < 0 || x >= o_.width || y >= o_.height) continue;
      if (std::hypot(x - 0.5 * o_.width, y - 0.5 * o_.height) > 0.58 * o_.width) continue;
      if (buffers_.depth[buffers_.index(x, y)] < pc.z() - 1.0) continue;
      if (!occluder.empty() && occluder.at<unsigned char>(y, x)) continue;
      ++seen;
    }
    return facing ? static_cast<double>(seen) / facing : 0.0;
  }

 private:
  const PhantomOptions& o_;
  const TriMesh* scene_;
  geometry::AlbedoFn albedo_;
  geometry::PinholeCamera pinhole_;
  cv::RNG cvrng_;
  cv::Mat field_stop3_;
  std::vector<std::pair<Eigen::Index, Eigen::Vector3d>> samples_;  // organ vertex, its normal (rest)
  std::vector<cv::Mat> noise_fields_;
  geometry::ShadingOptions shading_;
  geometry::RenderBuffers buffers_, tool_buffers_;
  cv::Mat depth_;  // CV_32F, the last view's z [mm] (+inf: empty), instruments drawn since included
};

// video/<name>.avi (and <name>_right.avi for stereo): Motion JPEG at the phantom's rate.
std::vector<cv::VideoWriter> OpenVideoWriters(const fs::path& out, const std::string& name, const PhantomOptions& o) {
  auto open = [&](const fs::path& path) {
    fs::create_directories(path.parent_path());
    cv::VideoWriter w(path.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), o.fps, cv::Size(o.width, o.height));
    if (!w.isOpened()) throw base::IoError(path.string(), "cannot open a video writer (OpenCV without MJPG?)");
    w.set(cv::VIDEOWRITER_PROP_QUALITY, 92);
    return w;
  };
  std::vector<cv::VideoWriter> w;
  w.push_back(open(out / "video" / (name + ".avi")));
  if (o.stereo) w.push_back(open(out / "video" / (name + "_right.avi")));
  return w;
}

// The exploration video: a sweep around the organ, motion-blurred where it is fast; its truth
// poses and visible fractions appended to `poses` and `visibility`.
void RecordExploration(const fs::path& out, const PhantomOptions& o, const std::vector<Eye>& eyes, PhantomCamera& camera,
                       double phase, const Eigen::Vector3d& centre, int frames, const base::Progress& progress,
                       std::ostringstream* poses, std::ostringstream* visibility) {
  std::vector<cv::VideoWriter> writers = OpenVideoWriters(out, "exploration", o);
  for (int i = 0; i < frames; ++i) {
    progress.Report(static_cast<double>(i) / frames, "exploration video");
    progress.ThrowIfCancelled();
    const double t = i / o.fps;
    const double tau = ExplorationTau(t, o.exploration_s);
    const double dtau = ExplorationTau(t + 1.0 / o.fps, o.exploration_s) - tau;
    const Eigen::Isometry3d T = ExplorationPose(tau, o.exploration_s, phase, centre);
    // The right eye first, so that the buffers left behind are the left eye's sharp frame.
    for (int e = static_cast<int>(eyes.size()) - 1; e >= 0; --e) {
      const Eye& eye = eyes[e];
      cv::Mat img;
      if (dtau > 1.5 / o.fps) {
        // Fast sweep: motion blur over the exposure (half a frame interval).
        cv::Mat acc = cv::Mat::zeros(o.height, o.width, CV_32FC3);
        constexpr int kSub = 4;
        for (int k = 0; k < kSub; ++k) {
          const double ts = tau + (k / static_cast<double>(kSub) - 0.5) * 0.5 * dtau;
          cv::Mat sub;
          camera.Render(eye.from_left * ExplorationPose(ts, o.exploration_s, phase, centre), eye.pinhole).convertTo(sub, CV_32FC3);
          acc += sub;
        }
        acc /= kSub;
        acc.convertTo(img, CV_8UC3);
      }
      cv::Mat sharp = camera.Render(eye.from_left * T, eye.pinhole);  // also leaves the buffers of this pose
      if (img.empty()) img = sharp;
      writers[e].write(camera.Finish(img, false, *eye.lens));
    }
    *poses << PoseRow(i, t, T) << "\n";
    *visibility << "exploration," << i << ',' << camera.VisibleFraction(T, cv::Mat()) << "\n";
  }
}

// A laparoscopic instrument as a closed mesh: a 5 mm shaft from `tip` towards `port`, `length`
// long, its conical jaw ending at the tip. Split into 10 mm rings so that the rasteriser (which
// skips triangles crossing the near plane) loses only the part next to the lens.
TriMesh ToolMesh(const Eigen::Vector3d& tip, const Eigen::Vector3d& port, double length = 140.0) {
  constexpr int kSides = 16;
  constexpr double kRadius = 2.5, kJaw = 4.0;
  const Eigen::Vector3d axis = (port - tip).normalized();
  const Eigen::Vector3d u = axis.unitOrthogonal(), v = axis.cross(u);
  std::vector<Eigen::Vector3d> V{tip};
  std::vector<Eigen::Vector3i> F;
  const int rings = 1 + static_cast<int>(std::ceil((length - kJaw) / 10.0));
  for (int r = 0; r < rings; ++r) {
    const double d = std::min(length, kJaw + 10.0 * r);
    for (int k = 0; k < kSides; ++k) {
      const double a = 2 * kPi * k / kSides;
      V.push_back(tip + d * axis + kRadius * (std::cos(a) * u + std::sin(a) * v));
    }
  }
  for (int k = 0; k < kSides; ++k) F.emplace_back(0, 1 + (k + 1) % kSides, 1 + k);
  for (int r = 0; r + 1 < rings; ++r)
    for (int k = 0; k < kSides; ++k) {
      const int a = 1 + r * kSides + k, b = 1 + r * kSides + (k + 1) % kSides;
      F.emplace_back(a, b, b + kSides);
      F.emplace_back(a, b + kSides, a + kSides);
    }
  V.push_back(tip + length * axis);
  const int end = static_cast<int>(V.size()) - 1, last = 1 + (rings - 1) * kSides;
  for (int k = 0; k < kSides; ++k) F.emplace_back(end, last + k, last + (k + 1) % kSides);
  TriMesh m;
  m.V.resize(static_cast<Eigen::Index>(V.size()), 3);
  for (std::size_t i = 0; i < V.size(); ++i) m.V.row(static_cast<Eigen::Index>(i)) = V[i].transpose();
  m.F.resize(static_cast<Eigen::Index>(F.size()), 3);
  for (std::size_t i = 0; i < F.size(); ++i) m.F.row(static_cast<Eigen::Index>(i)) = F[i].transpose();
  return m;
}

// The stereo phantom's instruments (issue 19 item 4): each enters from its port while it is
// "on" (the windows of the mono phantom's drawn shafts), its tip hovering over the organ's top
// near the centre and dipping to 1 mm of the surface and back to 35 mm, at its own rate.
struct ToolPath {
  Eigen::Vector3d target, normal, port;
  double rate = 1.5;
};

// Where the first live frame's optical axis meets the organ (the tissue the scope looks at,
// where a simulated safety area lies), or above the organ's centre.
Eigen::Vector3d LiveAim(const TriMesh& organ, const Eigen::Vector3d& centre, const Eigen::Isometry3d& T0) {
  const Eigen::Isometry3d scene_from_camera = T0.inverse();
  Eigen::Vector3d hit;
  if (geometry::FirstHit(organ, scene_from_camera.translation(), scene_from_camera * Eigen::Vector3d(0, 0, 100), &hit)) return hit;
  return centre + Eigen::Vector3d(0, 0, 200);
}

std::vector<ToolPath> MakeToolPaths(const TriMesh& organ, const Eigen::Vector3d& centre, const Eigen::Isometry3d& T0) {
  const Eigen::MatrixX3d normals = geometry::VertexNormals(organ);
  const std::array<Eigen::Vector3d, 2> ports = PortsInScene(centre);
  const Eigen::Isometry3d scene_from_camera = T0.inverse();
  const Eigen::Vector3d aim = LiveAim(organ, centre, T0);
  std::vector<ToolPath> paths;
  for (int k = 0; k < 2; ++k) {
    // The organ vertex nearest the aim point, 6 mm to either side along the camera's x axis.
    const Eigen::Vector3d p = aim + (k == 0 ? -6.0 : 6.0) * scene_from_camera.linear().col(0);
    Eigen::Index best = 0;
    (organ.V.rowwise() - p.transpose()).rowwise().squaredNorm().minCoeff(&best);
    paths.push_back({organ.V.row(best).transpose(), normals.row(best).transpose().normalized(), ports[k], 1.5 + k});
  }
  return paths;
}

bool ToolOn(int k, double s) { return k == 0 ? (s > 0.08 && s < 0.38) : (s > 0.25 && s < 0.66); }

Eigen::Vector3d ToolTip(const ToolPath& p, double s) {
  const double d = 1.0 + 17.0 * (1.0 + std::cos(2 * kPi * p.rate * s));  // 1 … 35 mm off the surface
  return p.target + d * p.normal;
}

// The live video: tool shafts moving in and out, the organ out of view for a while, a
// lens-cleaning blackout; its truth poses and visible fractions appended. With --stereo the
// shafts are 3D instruments (ToolMesh) drawn in both eyes, their tips written to `tips`
// (frame,tool,x_mm,y_mm,z_mm in the left camera of the frame).
// With a tissue motion (io/tissue_motion.h) the organ's vertices (the scene's first) move every
// frame, and the instruments' targets with the tissue under them. With --depth-maps the left
// eye's true depth goes to ground_truth/depth/.
constexpr double kAreaRadiusMm = 8.0;  // --area-masks: the true safety area's radius

void RecordLive(const fs::path& out, const PhantomOptions& o, const std::vector<Eye>& eyes, PhantomCamera& camera,
                const LiveEvents& events, const Eigen::Vector3d& centre, const TriMesh& organ, const TriMesh& scene,
                const io::TissueMotion& motion, int frames, const base::Progress& progress, std::ostringstream* poses,
                std::ostringstream* visibility, std::ostringstream* tips) {
  std::vector<cv::VideoWriter> writers = OpenVideoWriters(out, "live", o);
  const std::vector<ToolPath> paths =
      o.stereo ? MakeToolPaths(organ, centre, LivePose(0.0, o.live_s, events, centre)) : std::vector<ToolPath>{};
  TriMesh moved = scene;
  if (o.depth_maps) fs::create_directories(out / "ground_truth" / "depth");
  // --area-masks: the tissue patch of kAreaRadiusMm about where live frame 0's optical axis
  // meets the organ (material faces: it moves and deforms with the tissue).
  std::vector<unsigned char> patch;
  if (o.area_masks) {
    fs::create_directories(out / "ground_truth" / "safety_area");
    const Eigen::Vector3d aim = LiveAim(organ, centre, LivePose(0.0, o.live_s, events, centre));
    patch.assign(static_cast<std::size_t>(organ.F.rows()), 0);
    for (Eigen::Index f = 0; f < organ.F.rows(); ++f) {
      const Eigen::Vector3d c = (organ.V.row(organ.F(f, 0)) + organ.V.row(organ.F(f, 1)) + organ.V.row(organ.F(f, 2))).transpose() / 3.0;
      patch[f] = (c - aim).norm() <= kAreaRadiusMm;
    }
  }
  for (int i = 0; i < frames; ++i) {
    progress.Report(static_cast<double>(i) / frames, "live video");
    progress.ThrowIfCancelled();
    const double t = i / o.fps, s = t / o.live_s;
    const Eigen::Isometry3d T = LivePose(t, o.live_s, events, centre);
    const bool blackout = t >= events.blackout_start && t < events.blackout_end;
    if (motion.moving()) {
      moved.V.topRows(organ.V.rows()) = motion.Moved(organ.V, i);
      camera.SetScene(moved);
    }
    cv::Mat occluder = cv::Mat::zeros(o.height, o.width, CV_8U);
    for (int e = static_cast<int>(eyes.size()) - 1; e >= 0; --e) {
      const Eye& eye = eyes[e];
      cv::Mat img = camera.Render(eye.from_left * T, eye.pinhole);
      for (std::size_t k = 0; k < paths.size(); ++k) {
        if (!ToolOn(static_cast<int>(k), s) || o.occlusion <= 0) continue;
        const Eigen::Vector3d tip = ToolTip(paths[k], s) + (motion.Moved(paths[k].target, i) - paths[k].target);
        camera.DrawTool(&img, ToolMesh(tip, paths[k].port), eye.from_left * T, eye.pinhole, e == 0 ? &occluder : nullptr);
        if (e == 0) {
          const Eigen::Vector3d t = T * tip;
          char row[160];
          std::snprintf(row, sizeof(row), "%d,%d,%.4f,%.4f,%.4f\n", i, static_cast<int>(k) + 1, t.x(), t.y(), t.z());
          *tips << row;
        }
      }
      // Tool shafts from the image border, moving in and out (drawn in the pinhole image).
      for (int k = 0; k < 2 && paths.empty(); ++k) {
        const double on = ToolOn(k, s);
        if (!on || o.occlusion <= 0) continue;
        const double reach = 0.5 + 0.25 * std::sin(2 * kPi * (1.5 + k) * s);
        const cv::Point2d from(k == 0 ? -40.0 : o.width + 40.0, o.height * (k == 0 ? 0.85 : 0.2));
        const cv::Point2d dir = cv::Point2d(0.5 * o.width, 0.5 * o.height) - from;
        const cv::Point2d shift(eye.tool_shift_px, 0.0);
        const cv::Point2d to = from + dir * (o.occlusion * reach);
        const int thick = static_cast<int>(0.05 * o.width);
        if (e == 0) cv::line(occluder, from, to, cv::Scalar(255), thick);
        cv::line(img, from + shift, to + shift, cv::Scalar(95, 100, 105), thick, cv::LINE_AA);
        cv::line(img, from + shift + cv::Point2d(0, -0.2 * thick), to + shift + cv::Point2d(0, -0.2 * thick),
                 cv::Scalar(190, 195, 200), thick / 5, cv::LINE_AA);
      }
      if (e == 0 && o.depth_maps) {
        char name[48];
        std::snprintf(name, sizeof(name), "live_%06d.png", i);
        const fs::path p = out / "ground_truth" / "depth" / name;
        if (!cv::imwrite(p.string(), camera.Depth(*eye.lens))) throw base::IoError(p.string(), "cannot write the depth map");
      }
      if (e == 0 && o.area_masks) {
        char name[48];
        std::snprintf(name, sizeof(name), "live_%06d.png", i);
        const fs::path p = out / "ground_truth" / "safety_area" / name;
        const cv::Mat mask = blackout ? cv::Mat::zeros(o.height, o.width, CV_8U) : camera.FaceMask(patch, occluder, *eye.lens);
        if (!cv::imwrite(p.string(), mask)) throw base::IoError(p.string(), "cannot write the safety-area mask");
      }
      writers[e].write(camera.Finish(img, blackout, *eye.lens));
    }
    *poses << PoseRow(i, t, T) << "\n";
    *visibility << "live," << i << ',' << (blackout ? 0.0 : camera.VisibleFraction(T, occluder)) << "\n";
  }
}

PhantomResult GeneratePhantomInto(const fs::path& out, const PhantomOptions& o, const base::Progress& progress) {
  std::error_code ec;
  std::mt19937 rng(o.seed);
  PhantomResult result;
  progress.Report(0.0, "organ and tumours");

  // ---- Pre-operative model in the canonical frame, then the scanner's frame.
  const PreopModel model = MakePreopModel(o, rng);
  const TriMesh& organ = model.organ;
  const Eigen::MatrixX3d& normals = model.normals;
  io::CaseManifest manifest = WritePreopFiles(out, o, model);

  // ---- Intra-operative truth: deformed, resting on the tray (z = 0) in the scene frame.
  // The solver's files go to ground_truth/fem/; a preop-only case has no ground truth.
  const fs::path fem_dir = o.preop_only ? out / ".fem-solve" : out / "ground_truth" / "fem";
  const IntraopTruth intraop = DeformToScene(o, model, rng, fem_dir, progress.Sub(0.0, 0.3));
  if (o.preop_only) fs::remove_all(fem_dir, ec);
  if (!intraop.fem.is_null()) WriteFemSolution(out / kFemSolutionFile, o, intraop.solution);
  const TriMesh& organ_scene = intraop.organ;
  const Eigen::Vector3d centre = intraop.centre;

  // ---- Scene: organ + tray, textures.
  progress.Report(0.05, "textures");
  const Texture organ_tex = OrganTexture(o.seed);
  const Texture background_tex = BackgroundTexture(o.seed);
  Eigen::Vector3f background_mean = Eigen::Vector3f::Zero();
  for (const auto& t : background_tex.texels) background_mean += t;
  background_mean /= static_cast<float>(background_tex.texels.size());
  const TriMesh scene = WithTray(organ_scene, centre);
  const int organ_faces = organ_scene.num_faces();
  // Material coordinates of organ vertices (canonical pre-op positions) and their normals for
  // a triplanar texture that sticks to the tissue; weakly textured patches from a smooth mask.
  std::vector<float> detail(static_cast<std::size_t>(organ.V.rows()));
  for (Eigen::Index i = 0; i < organ.V.rows(); ++i) {
    const double mask = ValueNoise(organ.V.row(i).transpose() / 22.0, o.seed + 41);
    detail[i] = static_cast<float>(std::clamp(0.5 + 1.6 * mask, 0.15, 1.0));
  }
  const Eigen::Vector3f smooth_colour(0.50f, 0.15f, 0.13f);
  struct {
    double radius = 0;                                   // 0: no lesion
    Eigen::Vector3d material = Eigen::Vector3d::Zero();  // its centre, pre-operative coordinates
  } lesion;
  const geometry::AlbedoFn albedo = [&](int f, const Eigen::Vector3d& w, const Eigen::Vector3d& p) -> Eigen::Vector3f {
    if (f >= organ_faces) {
      const Eigen::Vector3f b = background_tex.Sample(p.x() + 400.0, p.y() + 400.0);
      if (o.background_detail >= 1.0) return b;
      return background_mean + static_cast<float>(o.background_detail) * (b - background_mean);
    }
    Eigen::Vector3d m = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
    float d = 0;
    for (int k = 0; k < 3; ++k) {
      const int v = organ.F(f, k);
      m += w[k] * organ.V.row(v).transpose();
      n += w[k] * normals.row(v).transpose();
      d += static_cast<float>(w[k]) * detail[v];
    }
    // Triplanar: the projections along the axes, weighted by the normal (one when it dominates).
    const Eigen::Vector3d a = n.cwiseAbs() / (n.cwiseAbs().sum() + 1e-12);
    Eigen::Vector3f tex = Eigen::Vector3f::Zero();
    if (a.x() > 0.08) tex += static_cast<float>(a.x()) * organ_tex.Sample(m.y() + 200, m.z() + 200);
    if (a.y() > 0.08) tex += static_cast<float>(a.y()) * organ_tex.Sample(m.x() + 200, m.z() + 300);
    if (a.z() > 0.08) tex += static_cast<float>(a.z()) * organ_tex.Sample(m.x() + 300, m.y() + 200);
    tex /= static_cast<float>((a.x() > 0.08 ? a.x() : 0) + (a.y() > 0.08 ? a.y() : 0) + (a.z() > 0.08 ? a.z() : 0));
    const Eigen::Vector3f c = tex * d + smooth_colour * (1 - d);
    if (lesion.radius <= 0) return c;
    // The dye mark: in material coordinates, so it moves with the tissue; a 0.4 mm soft edge,
    // the capsule's texture showing through a little.
    const double cover = std::clamp((lesion.radius - (m - lesion.material).norm()) / 0.4 + 0.5, 0.0, 1.0);
    return c * static_cast<float>(1 - 0.85 * cover) + kLesionColour * static_cast<float>(0.85 * cover);
  };

  // ---- Camera.
  io::Calibration calibration;
  const std::vector<Eye> eyes = MakeEyes(o, &calibration);
  io::WriteCalibration(out / "calibration" / "camera.yml", calibration);
  manifest.calibration = "calibration/camera.yml";
  if (o.calibration_captures > 0) {
    progress.Report(0.05, "rendering " + std::to_string(o.calibration_captures) + " calibration captures");
    CaptureOptions co;
    co.views = o.calibration_captures;
    co.seed = o.seed;
    co.image_noise = o.noise_sigma;
    WriteCalibrationCaptures(out / "calibration_captures", calibration, co);
  }
  PhantomCamera camera(o, scene, albedo, organ_scene, eyes[0].pinhole);

  // ---- Exploration video.
  const int n_explore = static_cast<int>(std::lround(o.exploration_s * o.fps));
  const double phase = std::uniform_real_distribution<double>(-kPi, kPi)(rng);
  nlohmann::json lesion_truth;
  if (o.lesion_radius_mm > 0) {
    // The organ vertex where the middle exploration frame's optical axis meets the organ.
    const Eigen::Isometry3d T = ExplorationPose(ExplorationTau(0.5 * o.exploration_s, o.exploration_s), o.exploration_s, phase, centre);
    const Eigen::Vector3d aim = LiveAim(organ_scene, centre, T);
    Eigen::Index v = 0;
    (organ_scene.V.rowwise() - aim.transpose()).rowwise().squaredNorm().minCoeff(&v);
    lesion.radius = o.lesion_radius_mm;
    lesion.material = organ.V.row(v).transpose();
    const Eigen::Vector3d at = organ_scene.V.row(v).transpose();
    lesion_truth = {{"centre_mm", {at.x(), at.y(), at.z()}},
                    {"centre_preop_mm", {lesion.material.x(), lesion.material.y(), lesion.material.z()}},
                    {"radius_mm", o.lesion_radius_mm},
                    {"colour_rgb", {kLesionColour.x(), kLesionColour.y(), kLesionColour.z()}},
                    {"vertex", static_cast<int>(v)},
                    {"frame", "scene (exploration); a dye mark on the organ's surface, moving with it"}};
  }
  std::ostringstream explore_poses, visibility;
  explore_poses << "frame,time_s,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz\n";
  visibility << "video,frame,visible_fraction\n";
  if (!o.preop_only) {
    RecordExploration(out, o, eyes, camera, phase, centre, n_explore, progress.Sub(0.1, 0.6), &explore_poses, &visibility);
  }
  // ---- Live video: tools, the organ out of view, a lens-cleaning blackout.
  const int n_live = static_cast<int>(std::lround(o.live_s * o.fps));
  const LiveEvents events{0.42 * o.live_s, 0.50 * o.live_s, 0.72 * o.live_s, 0.77 * o.live_s};
  std::ostringstream live_poses, tool_tips;
  live_poses << "frame,time_s,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz\n";
  tool_tips << "frame,tool,x_mm,y_mm,z_mm\n";
  // Periodic tissue motion (issue 19 item 4): about the tissue the scope looks at in live frame 0.
  io::TissueMotion motion;
  if (o.motion != io::TissueMotion::Kind::kNone) {
    motion.kind = o.motion;
    motion.amplitude_mm = o.motion_amplitude_mm > 0 ? o.motion_amplitude_mm : io::TissueMotion::DefaultAmplitude(o.motion);
    motion.rate_hz = o.motion_rate_hz > 0 ? o.motion_rate_hz : io::TissueMotion::DefaultRate(o.motion);
    motion.fps = o.fps;
    motion.centre = LiveAim(organ_scene, centre, LivePose(0.0, o.live_s, events, centre));
    motion.sigma_mm = 25.0;
    motion.z_low = organ_scene.V.col(2).minCoeff();
    motion.z_high = organ_scene.V.col(2).maxCoeff();
    for (int i = 0; i < n_live; ++i) motion.path.push_back(io::TissueMotion::Path(motion.kind, motion.amplitude_mm, motion.rate_hz, i / o.fps));
  }
  if (!o.preop_only) {
    RecordLive(out, o, eyes, camera, events, centre, organ_scene, scene, motion, n_live, progress.Sub(0.6, 0.97), &live_poses,
               &visibility, &tool_tips);
    camera.SetScene(scene);
    if (motion.moving()) {
      fs::create_directories(out / "ground_truth");
      io::WriteTissueMotion(out / "ground_truth" / "tissue_motion.json", motion);
    }
  }
  manifest.exploration_video = "video/exploration.avi";
  manifest.live_video = "video/live.avi";
  if (o.stereo) {
    manifest.exploration_video_right = "video/exploration_right.avi";
    manifest.live_video_right = "video/live_right.avi";
  }

  // ---- Ports: two incision ports above the organ, in the camera frame of exploration frame 0.
  const std::array<Eigen::Vector3d, 2> port_scene = PortsInScene(centre);
  WritePorts(out / "ports.json", ExplorationPose(ExplorationTau(0.0, o.exploration_s), o.exploration_s, phase, centre),
             port_scene);
  manifest.ports = "ports.json";

  // ---- Ground truth.
  manifest.ground_truth = "ground_truth";
  if (!o.preop_only) {
    progress.Report(0.97, "ground truth");
    const Recording rec{explore_poses.str(), live_poses.str(), visibility.str(), o.stereo ? tool_tips.str() : std::string(),
                        n_explore, n_live, events, lesion_truth};
    WriteGroundTruth(out / "ground_truth", o, model, intraop, rec, port_scene, progress);
  }
  base::WriteFileAtomic(out / "phantom.json", o.ToJson().dump(2) + "\n");
  if (o.label_volume) WriteLabelMap(out / "preop" / "labels.nii.gz", model, &manifest);
  io::SaveCase(out, manifest);
  for (const auto& e : fs::recursive_directory_iterator(out)) {
    if (e.is_regular_file()) result.outputs.push_back(fs::relative(e.path(), out).generic_string());
  }
  std::sort(result.outputs.begin(), result.outputs.end());
  result.outputs.erase(std::unique(result.outputs.begin(), result.outputs.end()), result.outputs.end());
  result.metrics["exploration_frames"] = n_explore;
  result.metrics["live_frames"] = n_live;
  result.metrics["tumours"] = static_cast<int>(model.tumours.size());
  result.metrics["max_edge_strain"] = intraop.max_strain;
  result.metrics["deformation_model"] = intraop.fem.is_null() ? "analytic" : "fem";
  if (!intraop.fem.is_null()) {
    result.metrics["fem_seconds"] = intraop.fem_seconds;
    for (const auto& [k, v] : intraop.fem["checks"].items()) result.metrics[k] = v;
  }
  progress.Report(1.0, "done");
  return result;
}
}  // namespace

std::vector<std::string> RestorePhantomCase(const fs::path& case_dir, const base::Progress& progress) {
  std::error_code ec;
  const fs::path options_path = case_dir / "phantom.json";
  if (!fs::exists(options_path, ec)) return {};
  const io::CaseManifest m = io::LoadCase(case_dir);
  std::vector<std::string> wanted;
  for (const auto& [field, rel] : m.ReferencedPaths()) {
    if ((field.rfind("video.", 0) == 0 || field == "ground_truth") && !fs::exists(case_dir / rel, ec)) wanted.push_back(rel);
  }
  if (wanted.empty()) return {};
  json j = json::parse(base::ReadFileBytes(options_path), nullptr, false);
  if (j.is_discarded()) throw base::FormatError(options_path.string(), "is not valid JSON");
  PhantomOptions o = PhantomOptions::FromJson(j, options_path.string());
  o.preop_only = false;
  // A FEM phantom's solved truth comes with the case (the sample commits it): not solved again.
  if (o.deformation_model == PhantomOptions::DeformationModel::kFem && fs::exists(case_dir / kFemSolutionFile, ec)) {
    o.fem_solution = case_dir / kFemSolutionFile;
  }
  const fs::path tmp = case_dir / ".phantom-regenerate";
  fs::remove_all(tmp, ec);
  struct Cleanup {
    fs::path dir;
    ~Cleanup() {
      std::error_code e;
      fs::remove_all(dir, e);
    }
  } cleanup{tmp};
  const PhantomResult generated = GeneratePhantom(tmp, o, progress);
  // The case's own files must be what phantom.json makes, or the truth would not be theirs.
  for (const std::string& rel : generated.outputs) {
    if (rel.rfind("video/", 0) == 0 || rel.rfind("ground_truth/", 0) == 0) continue;
    const fs::path mine = case_dir / rel;
    if (rel == kFemSolutionFile && !fs::exists(mine, ec)) continue;  // solved just now: added below
    if (!fs::exists(mine, ec) || base::ReadFileBytes(mine) != base::ReadFileBytes(tmp / rel)) {
      throw base::InputError(mine.string() + (fs::exists(mine, ec) ? " differs from" : " is missing from the case but in") +
                             " what " + options_path.string() +
                             " generates, so its videos and ground truth cannot be regenerated; regenerate the whole case with resectar phantom");
    }
  }
  std::vector<std::string> added;
  for (const std::string& rel : generated.outputs) {
    if (rel.rfind("video/", 0) != 0 && rel.rfind("ground_truth/", 0) != 0 && rel != kFemSolutionFile) continue;
    const fs::path target = case_dir / rel;
    if (fs::exists(target, ec)) continue;  // never replace what the case has
    fs::create_directories(target.parent_path(), ec);
    fs::rename(tmp / rel, target, ec);
    if (ec) throw base::IoError(target.string(), "cannot move the regenerated file into the case: " + ec.message());
    added.push_back(rel);
  }
  return added;
}

}  // namespace resectar::phantom
