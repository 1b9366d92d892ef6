#include "core/io/annotations.h"

#include <cmath>

#include <Eigen/Dense>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/video.h"

namespace resectar::io {

namespace fs = std::filesystem;
using nlohmann::json;
using base::FormatError;

namespace {

const json& Member(const json& j, const char* key, const std::string& source, const std::string& where) {
  if (!j.is_object() || !j.contains(key)) {
    throw FormatError(source, "is missing", "field '" + where + key + "'");
  }
  return j.at(key);
}

double Number(const json& v, const std::string& source, const std::string& field) {
  if (!v.is_number()) throw FormatError(source, "must be a number", "field '" + field + "'");
  const double d = v.get<double>();
  if (!std::isfinite(d)) throw FormatError(source, "must be finite", "field '" + field + "'");
  return d;
}

void CheckVersion(const json& j, const std::string& source) {
  if (!j.is_object()) throw FormatError(source, "must be a JSON object");
  const json& v = Member(j, "schema_version", source, "");
  if (!v.is_number_integer() || v.get<int>() != kAnnotationSchemaVersion) {
    throw FormatError(source, "must be " + std::to_string(kAnnotationSchemaVersion) +
                                  " (this version of ResectAR reads annotation schema 1)",
                      "field 'schema_version'");
  }
}

int Frame(const json& j, const std::string& source, const std::string& where, const AnnotationContext& c) {
  const json& v = Member(j, "frame", source, where);
  const std::string field = "field '" + where + "frame'";
  if (!v.is_number_integer() || v.get<long long>() < 0) {
    throw FormatError(source, "must be a non-negative integer frame index", field);
  }
  const int f = v.get<int>();
  if (!c.keyframes.empty() && !c.keyframes.count(f)) {
    std::string list;
    for (int k : c.keyframes) list += (list.empty() ? "" : ", ") + std::to_string(k);
    throw FormatError(source, std::to_string(f) + " is not a keyframe (keyframes: " + list + ")", field);
  }
  if (c.keyframes.empty() && c.frame_count > 0 && f >= c.frame_count) {
    throw FormatError(source, std::to_string(f) + " is past the exploration video's " +
                                  std::to_string(c.frame_count) + " frames", field);
  }
  return f;
}

Eigen::Vector2d Pixel(const json& v, const std::string& source, const std::string& field, const AnnotationContext& c) {
  if (!v.is_array() || v.size() != 2) throw FormatError(source, "must be [x, y] in pixels", "field '" + field + "'");
  const Eigen::Vector2d p(Number(v[0], source, field + "[0]"), Number(v[1], source, field + "[1]"));
  // Pixel centres run from 0 to size − 1; half a pixel beyond is still on the image.
  if (c.width > 0 && (p.x() < -0.5 || p.y() < -0.5 || p.x() > c.width - 0.5 || p.y() > c.height - 0.5)) {
    char buf[160];
    std::snprintf(buf, sizeof(buf), "(%.1f, %.1f) is outside the %d×%d image", p.x(), p.y(), c.width, c.height);
    throw FormatError(source, buf, "field '" + field + "'");
  }
  return p;
}

Polyline2d Polyline(const json& v, const std::string& source, const std::string& field, const AnnotationContext& c) {
  if (!v.is_array()) throw FormatError(source, "must be an array of [x, y] points", "field '" + field + "'");
  Polyline2d out;
  for (std::size_t i = 0; i < v.size(); ++i) out.push_back(Pixel(v[i], source, field + "[" + std::to_string(i) + "]", c));
  return out;
}

json PolylineJson(const Polyline2d& p) {
  json a = json::array();
  // 0.01 px is far below any annotation's accuracy and keeps the files readable.
  for (const auto& q : p) a.push_back({std::round(q.x() * 100) / 100, std::round(q.y() * 100) / 100});
  return a;
}

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }

bool SegmentsCross(const Eigen::Vector2d& p1, const Eigen::Vector2d& p2, const Eigen::Vector2d& q1,
                   const Eigen::Vector2d& q2) {
  const double d1 = Cross(p2 - p1, q1 - p1), d2 = Cross(p2 - p1, q2 - p1);
  const double d3 = Cross(q2 - q1, p1 - q1), d4 = Cross(q2 - q1, p2 - q1);
  return ((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0));
}

json ReadJson(const fs::path& path) {
  const std::string text = base::ReadFileBytes(path, 64u << 20);
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) throw FormatError(path.string(), "is not valid JSON");
  return j;
}

}  // namespace

bool PolygonSelfIntersects(const Polyline2d& p) {
  const std::size_t n = p.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t k = i + 2; k < n; ++k) {
      if (i == 0 && k == n - 1) continue;  // adjacent through the closing edge
      if (SegmentsCross(p[i], p[(i + 1) % n], p[k], p[(k + 1) % n])) return true;
    }
  return false;
}

ContourAnnotations ParseContours(const json& j, const std::string& source, const AnnotationContext& c) {
  CheckVersion(j, source);
  const json& kf = Member(j, "keyframes", source, "");
  if (!kf.is_array() || kf.empty()) throw FormatError(source, "must be a non-empty array", "field 'keyframes'");
  ContourAnnotations out;
  std::set<int> seen;
  for (std::size_t i = 0; i < kf.size(); ++i) {
    const std::string where = "keyframes[" + std::to_string(i) + "].";
    ContourKeyframe k;
    k.frame = Frame(kf[i], source, where, c);
    if (!seen.insert(k.frame).second) {
      throw FormatError(source, "frame " + std::to_string(k.frame) + " appears twice", "field '" + where + "frame'");
    }
    const json& strokes = Member(kf[i], "strokes", source, where);
    if (!strokes.is_array() || strokes.empty()) {
      throw FormatError(source, "must be a non-empty array of strokes", "field '" + where + "strokes'");
    }
    for (std::size_t s = 0; s < strokes.size(); ++s) {
      const std::string field = where + "strokes[" + std::to_string(s) + "]";
      Polyline2d stroke = Polyline(strokes[s], source, field, c);
      if (stroke.size() < 2) throw FormatError(source, "needs at least 2 points", "field '" + field + "'");
      k.strokes.push_back(std::move(stroke));
    }
    if (kf[i].contains("fragments")) {
      const json& fr = kf[i]["fragments"];
      if (!fr.is_array()) throw FormatError(source, "must be an array", "field '" + where + "fragments'");
      for (std::size_t s = 0; s < fr.size(); ++s) {
        k.fragments.push_back(Polyline(fr[s], source, where + "fragments[" + std::to_string(s) + "]", c));
      }
    }
    out.keyframes.push_back(std::move(k));
  }
  return out;
}

InitAnnotations ParseInit(const json& j, const std::string& source, const AnnotationContext& c) {
  CheckVersion(j, source);
  InitAnnotations out;
  out.frame = Frame(j, source, "", c);
  if (j.contains("units") && j["units"] != "mm") {
    throw FormatError(source, "must be \"mm\" (model points are in millimetres)", "field 'units'");
  }
  const json& pairs = Member(j, "pairs", source, "");
  if (!pairs.is_array()) throw FormatError(source, "must be an array", "field 'pairs'");
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const std::string where = "pairs[" + std::to_string(i) + "].";
    InitPair p;
    const json& m = Member(pairs[i], "model_mm", source, where);
    if (!m.is_array() || m.size() != 3) throw FormatError(source, "must be [x, y, z] in mm", "field '" + where + "model_mm'");
    for (int a = 0; a < 3; ++a) p.model_mm[a] = Number(m[a], source, where + "model_mm[" + std::to_string(a) + "]");
    p.pixel = Pixel(Member(pairs[i], "pixel", source, where), source, where + "pixel", c);
    if (pairs[i].contains("label") && pairs[i]["label"].is_string()) p.label = pairs[i]["label"];
    out.pairs.push_back(p);
  }
  if (out.pairs.size() < 4) {
    throw FormatError(source, "has " + std::to_string(out.pairs.size()) +
                                  " pair(s); PnP initialisation needs at least 4 model ↔ image correspondences",
                      "field 'pairs'");
  }
  for (std::size_t a = 0; a < out.pairs.size(); ++a)
    for (std::size_t b = a + 1; b < out.pairs.size(); ++b) {
      if ((out.pairs[a].pixel - out.pairs[b].pixel).norm() < 1.0 ||
          (out.pairs[a].model_mm - out.pairs[b].model_mm).norm() < 0.5) {
        throw FormatError(source, "pairs " + std::to_string(a) + " and " + std::to_string(b) +
                                      " are the same point (less than 1 px / 0.5 mm apart)",
                          "field 'pairs'");
      }
    }
  // Degenerate configurations: all image points (or all model points) on one line.
  Eigen::MatrixXd px(out.pairs.size(), 2), mm(out.pairs.size(), 3);
  for (std::size_t i = 0; i < out.pairs.size(); ++i) {
    px.row(i) = out.pairs[i].pixel.transpose();
    mm.row(i) = out.pairs[i].model_mm.transpose();
  }
  const Eigen::MatrixXd pc = px.rowwise() - px.colwise().mean();
  const Eigen::MatrixXd mc = mm.rowwise() - mm.colwise().mean();
  const Eigen::VectorXd sp = Eigen::JacobiSVD<Eigen::MatrixXd>(pc).singularValues();
  const Eigen::VectorXd sm = Eigen::JacobiSVD<Eigen::MatrixXd>(mc).singularValues();
  const double n = std::sqrt(static_cast<double>(out.pairs.size()));
  if (sp(1) / n < 3.0) {
    throw FormatError(source, "image points lie on one line (spread across it " +
                                  std::to_string(sp(1) / n) + " px); PnP needs them spread out",
                      "field 'pairs'");
  }
  if (sm(1) / n < 1.0) {
    throw FormatError(source, "model points lie on one line; PnP needs them spread out", "field 'pairs'");
  }
  return out;
}

CropAnnotations ParseCrop(const json& j, const std::string& source, const AnnotationContext& c) {
  CheckVersion(j, source);
  const json& lassos = Member(j, "lassos", source, "");
  if (!lassos.is_array() || lassos.empty()) throw FormatError(source, "must be a non-empty array", "field 'lassos'");
  CropAnnotations out;
  for (std::size_t i = 0; i < lassos.size(); ++i) {
    const std::string where = "lassos[" + std::to_string(i) + "].";
    CropLasso l;
    l.frame = Frame(lassos[i], source, where, c);
    l.polygon = Polyline(Member(lassos[i], "polygon", source, where), source, where + "polygon", c);
    if (l.polygon.size() < 3) throw FormatError(source, "needs at least 3 vertices", "field '" + where + "polygon'");
    if (PolygonSelfIntersects(l.polygon)) {
      throw FormatError(source, "crosses itself; draw the lasso as one simple loop", "field '" + where + "polygon'");
    }
    double area = 0;
    for (std::size_t k = 0; k < l.polygon.size(); ++k) area += Cross(l.polygon[k], l.polygon[(k + 1) % l.polygon.size()]);
    if (std::abs(0.5 * area) < 100.0) {
      throw FormatError(source, "encloses less than 100 px²", "field '" + where + "polygon'");
    }
    out.lassos.push_back(std::move(l));
  }
  return out;
}

json ToJson(const ContourAnnotations& a) {
  json kf = json::array();
  for (const auto& k : a.keyframes) {
    json strokes = json::array(), fragments = json::array();
    for (const auto& s : k.strokes) strokes.push_back(PolylineJson(s));
    for (const auto& s : k.fragments) fragments.push_back(PolylineJson(s));
    kf.push_back({{"frame", k.frame}, {"strokes", strokes}, {"fragments", fragments}});
  }
  return {{"schema_version", kAnnotationSchemaVersion},
          {"pixels", "undistorted keyframe image, (0, 0) = centre of the top-left pixel"},
          {"keyframes", kf}};
}

json ToJson(const InitAnnotations& a) {
  json pairs = json::array();
  for (const auto& p : a.pairs) {
    json e = {{"model_mm", {std::round(p.model_mm.x() * 1000) / 1000, std::round(p.model_mm.y() * 1000) / 1000,
                            std::round(p.model_mm.z() * 1000) / 1000}},
              {"pixel", PolylineJson({p.pixel})[0]}};
    if (!p.label.empty()) e["label"] = p.label;
    pairs.push_back(e);
  }
  return {{"schema_version", kAnnotationSchemaVersion}, {"frame", a.frame}, {"units", "mm"},
          {"model_frame", "pre-operative (the case's preop/ surfaces)"},
          {"pixels", "undistorted keyframe image, (0, 0) = centre of the top-left pixel"},
          {"pairs", pairs}};
}

json ToJson(const CropAnnotations& a) {
  json lassos = json::array();
  for (const auto& l : a.lassos) lassos.push_back({{"frame", l.frame}, {"polygon", PolylineJson(l.polygon)}});
  return {{"schema_version", kAnnotationSchemaVersion},
          {"pixels", "undistorted keyframe image, (0, 0) = centre of the top-left pixel"},
          {"lassos", lassos}};
}

ContourAnnotations ReadContours(const fs::path& path, const AnnotationContext& c) {
  return ParseContours(ReadJson(path), path.string(), c);
}
InitAnnotations ReadInit(const fs::path& path, const AnnotationContext& c) {
  return ParseInit(ReadJson(path), path.string(), c);
}
CropAnnotations ReadCrop(const fs::path& path, const AnnotationContext& c) {
  return ParseCrop(ReadJson(path), path.string(), c);
}

void WriteAnnotation(const fs::path& path, const json& j) { base::WriteFileAtomic(path, j.dump(1) + "\n"); }

AnnotationContext CaseAnnotationContext(const fs::path& case_dir) {
  const CaseManifest m = LoadCase(case_dir);
  AnnotationContext c;
  if (m.calibration.empty()) {
    throw base::InputError((case_dir / "case.json").string() + ": the case has no calibration, so annotation pixels cannot be checked");
  }
  const Calibration cal = ReadCalibration(case_dir / m.calibration);
  c.width = cal.left.width;
  c.height = cal.left.height;
  const fs::path keyframes = case_dir / "keyframes" / "keyframes.json";
  if (fs::exists(keyframes)) {
    const json j = ReadJson(keyframes);
    const json& list = Member(j, "keyframes", keyframes.string(), "");
    if (!list.is_array()) throw FormatError(keyframes.string(), "must be an array", "field 'keyframes'");
    for (std::size_t i = 0; i < list.size(); ++i) {
      const json& f = Member(list[i], "frame", keyframes.string(), "keyframes[" + std::to_string(i) + "].");
      if (!f.is_number_integer()) {
        throw FormatError(keyframes.string(), "must be an integer", "field 'keyframes[" + std::to_string(i) + "].frame'");
      }
      c.keyframes.insert(f.get<int>());
    }
  } else if (!m.exploration_video.empty() && fs::exists(case_dir / m.exploration_video)) {
    c.frame_count = static_cast<int>(VideoReader::OpenFile(case_dir / m.exploration_video).info().frame_count);
  }
  return c;
}

}  // namespace resectar::io
