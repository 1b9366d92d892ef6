// Periodic tissue motion; see tissue_motion.h.
#include "core/io/tissue_motion.h"

#include <algorithm>
#include <cmath>
#include <fstream>

#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::io {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {
constexpr double kPi = 3.14159265358979323846;

// The heart's displacement (seed 001 §3.3.2): per axis a beat and its first harmonic, scaled to
// peak-to-peak amplitudes in the seed's proportions (10.4 : 7.8 : 8.0).
Eigen::Vector3d Heart(double amplitude_mm, double rate_hz, double t) {
  const double w = 2 * kPi * rate_hz;
  const Eigen::Vector3d amp = amplitude_mm / 10.4 * Eigen::Vector3d(10.4, 7.8, 8.0), phase(0.0, 1.1, 2.3);
  Eigen::Vector3d p;
  for (int i = 0; i < 3; ++i) {
    // sin + 0.35·sin(2·) has a peak to peak of ≈ 2 × 1.12.
    p(i) = 0.5 * amp(i) * (std::sin(w * t + phase(i)) + 0.35 * std::sin(2 * w * t + 2 * phase(i) + 0.7)) / 1.12;
  }
  return p;
}
}  // namespace

double TissueMotion::DefaultRate(Kind kind) { return kind == Kind::kHeartbeat ? 1.2 : kind == Kind::kBreathing ? 0.25 : 0.0; }
double TissueMotion::DefaultAmplitude(Kind kind) {
  return kind == Kind::kHeartbeat ? 10.4 : kind == Kind::kBreathing ? 8.0 : 0.0;
}

Eigen::Vector3d TissueMotion::Path(Kind kind, double amplitude_mm, double rate_hz, double t) {
  switch (kind) {
    case Kind::kHeartbeat:
      return Heart(amplitude_mm, rate_hz, t) - Heart(amplitude_mm, rate_hz, 0.0);
    case Kind::kBreathing: {
      // A raised cosine sharpened towards inhalation (longer rest at exhalation), 0 … 1.
      const double c = 0.5 * (1.0 - std::cos(2 * kPi * rate_hz * t));
      return amplitude_mm * std::pow(c, 1.5) * Eigen::Vector3d(0.9, 0.0, 0.44).normalized();
    }
    case Kind::kNone:
      break;
  }
  return Eigen::Vector3d::Zero();
}

double TissueMotion::Profile(const Eigen::Vector3d& p) const {
  switch (kind) {
    case Kind::kHeartbeat:
      return std::exp(-(p - centre).squaredNorm() / (2 * sigma_mm * sigma_mm));
    case Kind::kBreathing:
      return 0.6 + 0.4 * std::clamp((p.z() - z_low) / std::max(1e-9, z_high - z_low), 0.0, 1.0);
    case Kind::kNone:
      break;
  }
  return 0.0;
}

Eigen::Vector3d TissueMotion::Moved(const Eigen::Vector3d& rest, int frame) const {
  if (!moving()) return rest;
  const Eigen::Vector3d& u = path[static_cast<std::size_t>(std::clamp<int>(frame, 0, static_cast<int>(path.size()) - 1))];
  return rest + Profile(rest) * u;
}

Eigen::MatrixX3d TissueMotion::Moved(const Eigen::MatrixX3d& rest, int frame) const {
  Eigen::MatrixX3d out = rest;
  if (!moving()) return out;
  for (Eigen::Index i = 0; i < rest.rows(); ++i) out.row(i) = Moved(Eigen::Vector3d(rest.row(i).transpose()), frame).transpose();
  return out;
}

Eigen::Vector3d TissueMotion::Rest(const Eigen::Vector3d& moved, int frame) const {
  if (!moving()) return moved;
  Eigen::Vector3d rest = moved;
  for (int k = 0; k < 20; ++k) {
    const Eigen::Vector3d next = rest - (Moved(rest, frame) - moved);
    if ((next - rest).norm() < 1e-9) return next;
    rest = next;
  }
  return rest;
}

const char* ToString(TissueMotion::Kind kind) {
  switch (kind) {
    case TissueMotion::Kind::kHeartbeat:
      return "heartbeat";
    case TissueMotion::Kind::kBreathing:
      return "breathing";
    case TissueMotion::Kind::kNone:
      break;
  }
  return "none";
}

TissueMotion::Kind ParseTissueMotionKind(const std::string& word) {
  if (word == "none") return TissueMotion::Kind::kNone;
  if (word == "heartbeat") return TissueMotion::Kind::kHeartbeat;
  if (word == "breathing") return TissueMotion::Kind::kBreathing;
  throw base::InputError("--motion: \"" + word + "\" is not one of none, heartbeat, breathing");
}

void WriteTissueMotion(const fs::path& path, const TissueMotion& m) {
  json frames = json::array();
  for (const Eigen::Vector3d& u : m.path) frames.push_back({std::round(u.x() * 1e4) / 1e4, std::round(u.y() * 1e4) / 1e4, std::round(u.z() * 1e4) / 1e4});
  const json j = {{"kind", ToString(m.kind)},
                  {"amplitude_mm", m.amplitude_mm},
                  {"rate_hz", m.rate_hz},
                  {"fps", m.fps},
                  {"profile",
                   {{"centre_mm", {m.centre.x(), m.centre.y(), m.centre.z()}},
                    {"sigma_mm", m.sigma_mm},
                    {"z_range_mm", {m.z_low, m.z_high}}}},
                  {"convention",
                   "a material point at p in live frame 0 (scene frame, mm) is at p + g(p)·u[frame]; heartbeat "
                   "g = exp(-|p - centre|²/(2 sigma²)), breathing g = 0.6 + 0.4·clamp((z - z0)/(z1 - z0), 0, 1)"},
                  {"u_mm", frames}};
  base::WriteFileAtomic(path, j.dump(1) + "\n");
}

TissueMotion ReadTissueMotion(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw base::IoError(path.string(), "cannot be read");
  TissueMotion m;
  try {
    const json j = json::parse(in);
    m.kind = ParseTissueMotionKind(j.at("kind").get<std::string>());
    m.amplitude_mm = j.at("amplitude_mm").get<double>();
    m.rate_hz = j.at("rate_hz").get<double>();
    m.fps = j.at("fps").get<double>();
    const json& p = j.at("profile");
    for (int i = 0; i < 3; ++i) m.centre(i) = p.at("centre_mm").at(i).get<double>();
    m.sigma_mm = p.at("sigma_mm").get<double>();
    m.z_low = p.at("z_range_mm").at(0).get<double>();
    m.z_high = p.at("z_range_mm").at(1).get<double>();
    for (const json& u : j.at("u_mm")) m.path.emplace_back(u.at(0).get<double>(), u.at(1).get<double>(), u.at(2).get<double>());
  } catch (const json::exception& e) {
    throw base::FormatError(path.string(), std::string("not a tissue-motion truth: ") + e.what());
  } catch (const base::InputError& e) {
    throw base::FormatError(path.string(), e.what());
  }
  return m;
}

TissueMotion ReadCaseTissueMotion(const fs::path& gt) {
  std::error_code ec;
  if (gt.empty() || !fs::exists(gt / "tissue_motion.json", ec)) return {};
  return ReadTissueMotion(gt / "tissue_motion.json");
}

}  // namespace resectar::io
