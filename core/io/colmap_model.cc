#include "core/io/colmap_model.h"

#include <cmath>
#include <limits>
#include <sstream>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/parse_util.h"

namespace resectar::io {

using base::FormatError;
using internal::ByteReader;
using internal::LineReader;

namespace {
struct ModelInfo {
  int id;
  const char* name;
  int num_params;
  bool single_focal;  // f, cx, cy ... rather than fx, fy, cx, cy ...
};
// COLMAP 3.8's camera models (src/base/camera_models.h), in id order.
constexpr ModelInfo kModels[] = {
    {0, "SIMPLE_PINHOLE", 3, true},         {1, "PINHOLE", 4, false},
    {2, "SIMPLE_RADIAL", 4, true},          {3, "RADIAL", 5, true},
    {4, "OPENCV", 8, false},                {5, "OPENCV_FISHEYE", 8, false},
    {6, "FULL_OPENCV", 12, false},          {7, "FOV", 5, false},
    {8, "SIMPLE_RADIAL_FISHEYE", 4, true},  {9, "RADIAL_FISHEYE", 5, true},
    {10, "THIN_PRISM_FISHEYE", 12, false},
};
const ModelInfo* FindModel(const std::string& name) {
  for (const auto& m : kModels) {
    if (name == m.name) return &m;
  }
  return nullptr;
}
constexpr std::uint64_t kInvalidPoint3D = std::numeric_limits<std::uint64_t>::max();
constexpr std::uint64_t kMaxTrack = 1u << 20;
}  // namespace

int ColmapModelNumParams(const std::string& model) {
  const ModelInfo* m = FindModel(model);
  return m ? m->num_params : -1;
}
std::string ColmapModelName(int id) {
  return id >= 0 && id < static_cast<int>(std::size(kModels)) ? kModels[id].name : "";
}
int ColmapModelId(const std::string& model) {
  const ModelInfo* m = FindModel(model);
  return m ? m->id : -1;
}
std::pair<int, int> ColmapPrincipalPointIndices(const std::string& model) {
  const ModelInfo* m = FindModel(model);
  if (!m) return {-1, -1};
  return m->single_focal ? std::make_pair(1, 2) : std::make_pair(2, 3);
}

namespace {

void ToOpenCvPixels(ColmapCamera* c) {
  const auto [ix, iy] = ColmapPrincipalPointIndices(c->model);
  c->params[ix] -= 0.5;
  c->params[iy] -= 0.5;
}

void CheckCamera(const ColmapCamera& c, const std::string& source, const std::string& where) {
  if (c.width == 0 || c.height == 0 || c.width > 100000 || c.height > 100000) {
    throw FormatError(source, "camera " + std::to_string(c.id) + " has an invalid image size", where);
  }
  for (double p : c.params) {
    if (!std::isfinite(p)) {
      throw FormatError(source, "camera " + std::to_string(c.id) + " has a non-finite parameter", where);
    }
  }
}

Eigen::Quaterniond CheckedQuaternion(double w, double x, double y, double z,
                                     const std::string& source, std::uint32_t id) {
  const Eigen::Quaterniond q(w, x, y, z);
  if (!std::isfinite(q.norm()) || std::abs(q.norm() - 1.0) > 1e-3) {
    throw FormatError(source, "image " + std::to_string(id) + " has a non-unit rotation quaternion");
  }
  return q.normalized();
}

}  // namespace

void ParseColmapCamerasBinary(std::string_view bytes, const std::string& source, ColmapModel* m) {
  ByteReader r(bytes, source);
  const auto n = r.Read<std::uint64_t>("camera count");
  r.RequireCount(n, 4 + 4 + 8 + 8 + 3 * 8, "cameras");
  for (std::uint64_t i = 0; i < n; ++i) {
    ColmapCamera c;
    c.id = r.Read<std::uint32_t>("camera id");
    const int model_id = r.Read<std::int32_t>("camera model");
    c.model = ColmapModelName(model_id);
    if (c.model.empty()) r.Fail("unknown camera model id " + std::to_string(model_id));
    c.width = r.Read<std::uint64_t>("camera width");
    c.height = r.Read<std::uint64_t>("camera height");
    c.params.resize(ColmapModelNumParams(c.model));
    for (double& p : c.params) p = r.Read<double>("camera parameters");
    CheckCamera(c, source, "byte " + std::to_string(r.offset()));
    ToOpenCvPixels(&c);
    if (!m->cameras.emplace(c.id, c).second) r.Fail("camera id " + std::to_string(c.id) + " twice");
  }
  if (r.remaining() != 0) r.Fail("unexpected data after the last camera");
}

void ParseColmapImagesBinary(std::string_view bytes, const std::string& source, ColmapModel* m) {
  ByteReader r(bytes, source);
  const auto n = r.Read<std::uint64_t>("image count");
  r.RequireCount(n, 4 + 7 * 8 + 4 + 1 + 8, "images");
  for (std::uint64_t i = 0; i < n; ++i) {
    ColmapImage im;
    im.id = r.Read<std::uint32_t>("image id");
    double q[4], t[3];
    for (double& v : q) v = r.Read<double>("image rotation");
    for (double& v : t) v = r.Read<double>("image translation");
    im.camera_from_world_q = CheckedQuaternion(q[0], q[1], q[2], q[3], source, im.id);
    im.camera_from_world_t = Eigen::Vector3d(t[0], t[1], t[2]);
    if (!im.camera_from_world_t.allFinite()) r.Fail("image translation is not finite");
    im.camera_id = r.Read<std::uint32_t>("image camera id");
    im.name = r.ReadCString("image name");
    const auto np = r.Read<std::uint64_t>("point2D count");
    r.RequireCount(np, 24, "2D points");
    im.points2d.reserve(np);
    im.point3d_ids.reserve(np);
    for (std::uint64_t k = 0; k < np; ++k) {
      const double x = r.Read<double>("point2D");
      const double y = r.Read<double>("point2D");
      const auto id = r.Read<std::uint64_t>("point2D point3D id");
      if (!std::isfinite(x) || !std::isfinite(y)) r.Fail("2D point is not finite");
      im.points2d.emplace_back(x - 0.5, y - 0.5);
      im.point3d_ids.push_back(id == kInvalidPoint3D ? -1 : static_cast<std::int64_t>(id));
    }
    if (!m->images.emplace(im.id, std::move(im)).second) r.Fail("image id appears twice");
  }
  if (r.remaining() != 0) r.Fail("unexpected data after the last image");
}

void ParseColmapPointsBinary(std::string_view bytes, const std::string& source, ColmapModel* m) {
  ByteReader r(bytes, source);
  const auto n = r.Read<std::uint64_t>("point count");
  r.RequireCount(n, 8 + 24 + 3 + 8 + 8, "3D points");
  for (std::uint64_t i = 0; i < n; ++i) {
    ColmapPoint3D p;
    p.id = r.Read<std::uint64_t>("point id");
    for (int c = 0; c < 3; ++c) p.xyz[c] = r.Read<double>("point position");
    for (int c = 0; c < 3; ++c) p.rgb[c] = r.Read<std::uint8_t>("point colour");
    p.error = r.Read<double>("point error");
    if (!p.xyz.allFinite()) r.Fail("3D point " + std::to_string(p.id) + " is not finite");
    const auto len = r.Read<std::uint64_t>("track length");
    if (len > kMaxTrack) r.Fail("track length " + std::to_string(len) + " is implausible");
    r.RequireCount(len, 8, "track elements");
    p.track.reserve(len);
    for (std::uint64_t k = 0; k < len; ++k) {
      const auto image = r.Read<std::uint32_t>("track");
      const auto idx = r.Read<std::uint32_t>("track");
      p.track.emplace_back(image, idx);
    }
    if (!m->points.emplace(p.id, std::move(p)).second) r.Fail("point id appears twice");
  }
  if (r.remaining() != 0) r.Fail("unexpected data after the last point");
}

namespace {
// Next non-comment, non-empty line.
bool NextDataLine(LineReader& lines, std::string_view* line) {
  while (lines.Next(line)) {
    const auto t = internal::Trim(*line);
    if (t.empty() || t[0] == '#') continue;
    *line = t;
    return true;
  }
  return false;
}

template <typename T>
T ParseUnsigned(LineReader& lines, std::string_view w, const char* what) {
  std::int64_t v;
  if (!internal::ParseInt64(w, &v) || v < 0 ||
      static_cast<std::uint64_t>(v) > std::numeric_limits<T>::max()) {
    lines.Fail(std::string("invalid ") + what + " '" + std::string(w) + "'");
  }
  return static_cast<T>(v);
}

double ParseNumber(LineReader& lines, std::string_view w, const char* what) {
  double v;
  if (!internal::ParseDouble(w, &v) || !std::isfinite(v)) {
    lines.Fail(std::string("invalid ") + what + " '" + std::string(w) + "'");
  }
  return v;
}
}  // namespace

void ParseColmapCamerasText(std::string_view text, const std::string& source, ColmapModel* m) {
  LineReader lines(text, source);
  std::string_view line;
  while (NextDataLine(lines, &line)) {
    const auto w = internal::SplitWords(line);
    if (w.size() < 4) lines.Fail("camera line needs CAMERA_ID MODEL WIDTH HEIGHT PARAMS");
    ColmapCamera c;
    c.id = ParseUnsigned<std::uint32_t>(lines, w[0], "camera id");
    c.model = std::string(w[1]);
    const int np = ColmapModelNumParams(c.model);
    if (np < 0) lines.Fail("unknown camera model '" + c.model + "'");
    c.width = ParseUnsigned<std::uint64_t>(lines, w[2], "width");
    c.height = ParseUnsigned<std::uint64_t>(lines, w[3], "height");
    if (static_cast<int>(w.size()) != 4 + np) {
      lines.Fail(c.model + " needs " + std::to_string(np) + " parameters, the line has " +
                 std::to_string(w.size() - 4));
    }
    for (int k = 0; k < np; ++k) c.params.push_back(ParseNumber(lines, w[4 + k], "parameter"));
    CheckCamera(c, source, "line " + std::to_string(lines.line_number()));
    ToOpenCvPixels(&c);
    if (!m->cameras.emplace(c.id, c).second) lines.Fail("camera id appears twice");
  }
}

void ParseColmapImagesText(std::string_view text, const std::string& source, ColmapModel* m) {
  LineReader lines(text, source);
  std::string_view line;
  while (NextDataLine(lines, &line)) {
    const auto w = internal::SplitWords(line);
    if (w.size() < 10) lines.Fail("image line needs IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME");
    ColmapImage im;
    im.id = ParseUnsigned<std::uint32_t>(lines, w[0], "image id");
    double v[7];
    for (int k = 0; k < 7; ++k) v[k] = ParseNumber(lines, w[1 + k], "pose value");
    im.camera_from_world_q = CheckedQuaternion(v[0], v[1], v[2], v[3], source, im.id);
    im.camera_from_world_t = Eigen::Vector3d(v[4], v[5], v[6]);
    im.camera_id = ParseUnsigned<std::uint32_t>(lines, w[8], "camera id");
    // The name is the rest of the line (it may contain spaces).
    const auto name_pos = line.find(w[9]);
    im.name = std::string(line.substr(name_pos));
    // The points line follows, possibly empty (an image without observations).
    std::string_view pts;
    if (!lines.Next(&pts)) lines.Fail("image " + std::to_string(im.id) + " lacks its points line");
    const auto p = internal::SplitWords(pts);
    if (p.size() % 3 != 0) lines.Fail("points line needs triples X Y POINT3D_ID");
    for (std::size_t k = 0; k < p.size(); k += 3) {
      const double x = ParseNumber(lines, p[k], "x"), y = ParseNumber(lines, p[k + 1], "y");
      std::int64_t id;
      if (!internal::ParseInt64(p[k + 2], &id) || id < -1) lines.Fail("invalid POINT3D_ID");
      im.points2d.emplace_back(x - 0.5, y - 0.5);
      im.point3d_ids.push_back(id);
    }
    if (!m->images.emplace(im.id, std::move(im)).second) lines.Fail("image id appears twice");
  }
}

void ParseColmapPointsText(std::string_view text, const std::string& source, ColmapModel* m) {
  LineReader lines(text, source);
  std::string_view line;
  while (NextDataLine(lines, &line)) {
    const auto w = internal::SplitWords(line);
    if (w.size() < 8 || (w.size() - 8) % 2 != 0) {
      lines.Fail("point line needs POINT3D_ID X Y Z R G B ERROR TRACK[]");
    }
    ColmapPoint3D p;
    p.id = ParseUnsigned<std::uint64_t>(lines, w[0], "point id");
    for (int c = 0; c < 3; ++c) p.xyz[c] = ParseNumber(lines, w[1 + c], "coordinate");
    for (int c = 0; c < 3; ++c) p.rgb[c] = ParseUnsigned<std::uint8_t>(lines, w[4 + c], "colour");
    p.error = ParseNumber(lines, w[7], "error");
    for (std::size_t k = 8; k < w.size(); k += 2) {
      p.track.emplace_back(ParseUnsigned<std::uint32_t>(lines, w[k], "track image id"),
                           ParseUnsigned<std::uint32_t>(lines, w[k + 1], "track point index"));
    }
    if (!m->points.emplace(p.id, std::move(p)).second) lines.Fail("point id appears twice");
  }
}

void ValidateColmapModel(const ColmapModel& m, const std::string& source) {
  for (const auto& [id, im] : m.images) {
    if (!m.cameras.count(im.camera_id)) {
      throw FormatError(source, "image " + std::to_string(id) + " uses camera " +
                                    std::to_string(im.camera_id) + " which is not defined");
    }
  }
  for (const auto& [id, p] : m.points) {
    for (const auto& [image, idx] : p.track) {
      const auto it = m.images.find(image);
      if (it == m.images.end()) {
        throw FormatError(source, "point " + std::to_string(id) + " is seen in image " +
                                      std::to_string(image) + " which is not defined");
      }
      if (idx >= it->second.points2d.size()) {
        throw FormatError(source, "point " + std::to_string(id) + " refers to 2D point " +
                                      std::to_string(idx) + " of image " + std::to_string(image) +
                                      " which has only " +
                                      std::to_string(it->second.points2d.size()));
      }
    }
  }
}

ColmapModel ReadColmapModel(const std::filesystem::path& folder) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) throw base::IoError(folder.string(), "not a folder");
  ColmapModel m;
  const bool binary = fs::exists(folder / "cameras.bin", ec);
  const bool text = fs::exists(folder / "cameras.txt", ec);
  if (!binary && !text) {
    throw base::IoError(folder.string(),
                        "no COLMAP model here (cameras.bin or cameras.txt not found)");
  }
  m.format = binary ? "binary" : "text";
  const std::string ext = binary ? ".bin" : ".txt";
  for (const char* part : {"cameras", "images", "points3D"}) {
    const fs::path p = folder / (std::string(part) + ext);
    const std::string bytes = base::ReadFileBytes(p);
    const std::string s = p.string();
    const std::string name = part;
    if (binary) {
      if (name == "cameras") ParseColmapCamerasBinary(bytes, s, &m);
      else if (name == "images") ParseColmapImagesBinary(bytes, s, &m);
      else ParseColmapPointsBinary(bytes, s, &m);
    } else {
      if (name == "cameras") ParseColmapCamerasText(bytes, s, &m);
      else if (name == "images") ParseColmapImagesText(bytes, s, &m);
      else ParseColmapPointsText(bytes, s, &m);
    }
  }
  ValidateColmapModel(m, folder.string());
  return m;
}

namespace {
template <typename T>
void Put(std::string* s, T v) {
  s->append(reinterpret_cast<const char*>(&v), sizeof(T));
}
std::vector<double> ColmapParams(const ColmapCamera& c) {
  std::vector<double> p = c.params;
  const auto [ix, iy] = ColmapPrincipalPointIndices(c.model);
  if (ix >= 0) {
    p[ix] += 0.5;
    p[iy] += 0.5;
  }
  return p;
}
}  // namespace

void WriteColmapModel(const std::filesystem::path& folder, const ColmapModel& m, bool binary) {
  for (const auto& [id, c] : m.cameras) {
    if (ColmapModelNumParams(c.model) != static_cast<int>(c.params.size())) {
      throw base::InputError("camera " + std::to_string(id) + ": wrong parameter count for " + c.model);
    }
  }
  std::string cams, imgs, pts;
  if (binary) {
    Put<std::uint64_t>(&cams, m.cameras.size());
    for (const auto& [id, c] : m.cameras) {
      Put<std::uint32_t>(&cams, id);
      Put<std::int32_t>(&cams, ColmapModelId(c.model));
      Put<std::uint64_t>(&cams, c.width);
      Put<std::uint64_t>(&cams, c.height);
      for (double p : ColmapParams(c)) Put<double>(&cams, p);
    }
    Put<std::uint64_t>(&imgs, m.images.size());
    for (const auto& [id, im] : m.images) {
      Put<std::uint32_t>(&imgs, id);
      const auto& q = im.camera_from_world_q;
      for (double v : {q.w(), q.x(), q.y(), q.z()}) Put<double>(&imgs, v);
      for (int c = 0; c < 3; ++c) Put<double>(&imgs, im.camera_from_world_t[c]);
      Put<std::uint32_t>(&imgs, im.camera_id);
      imgs += im.name;
      imgs.push_back('\0');
      Put<std::uint64_t>(&imgs, im.points2d.size());
      for (std::size_t k = 0; k < im.points2d.size(); ++k) {
        Put<double>(&imgs, im.points2d[k].x() + 0.5);
        Put<double>(&imgs, im.points2d[k].y() + 0.5);
        Put<std::uint64_t>(&imgs, im.point3d_ids[k] < 0 ? kInvalidPoint3D
                                                        : static_cast<std::uint64_t>(im.point3d_ids[k]));
      }
    }
    Put<std::uint64_t>(&pts, m.points.size());
    for (const auto& [id, p] : m.points) {
      Put<std::uint64_t>(&pts, id);
      for (int c = 0; c < 3; ++c) Put<double>(&pts, p.xyz[c]);
      for (int c = 0; c < 3; ++c) Put<std::uint8_t>(&pts, p.rgb[c]);
      Put<double>(&pts, p.error);
      Put<std::uint64_t>(&pts, p.track.size());
      for (const auto& [image, idx] : p.track) {
        Put<std::uint32_t>(&pts, image);
        Put<std::uint32_t>(&pts, idx);
      }
    }
  } else {
    std::ostringstream c, i, p;
    c.precision(17);
    i.precision(17);
    p.precision(17);
    c << "# Camera list with one line of data per camera:\n"
      << "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n";
    for (const auto& [id, cam] : m.cameras) {
      c << id << ' ' << cam.model << ' ' << cam.width << ' ' << cam.height;
      for (double v : ColmapParams(cam)) c << ' ' << v;
      c << '\n';
    }
    i << "# Image list with two lines of data per image:\n"
      << "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      << "#   POINTS2D[] as (X, Y, POINT3D_ID)\n";
    for (const auto& [id, im] : m.images) {
      const auto& q = im.camera_from_world_q;
      const auto& t = im.camera_from_world_t;
      i << id << ' ' << q.w() << ' ' << q.x() << ' ' << q.y() << ' ' << q.z() << ' ' << t[0] << ' '
        << t[1] << ' ' << t[2] << ' ' << im.camera_id << ' ' << im.name << '\n';
      for (std::size_t k = 0; k < im.points2d.size(); ++k) {
        i << (k ? " " : "") << im.points2d[k].x() + 0.5 << ' ' << im.points2d[k].y() + 0.5 << ' '
          << im.point3d_ids[k];
      }
      i << '\n';
    }
    p << "# 3D point list with one line of data per point:\n"
      << "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n";
    for (const auto& [id, pt] : m.points) {
      p << id << ' ' << pt.xyz[0] << ' ' << pt.xyz[1] << ' ' << pt.xyz[2] << ' ' << int(pt.rgb[0])
        << ' ' << int(pt.rgb[1]) << ' ' << int(pt.rgb[2]) << ' ' << pt.error;
      for (const auto& [image, idx] : pt.track) p << ' ' << image << ' ' << idx;
      p << '\n';
    }
    cams = c.str();
    imgs = i.str();
    pts = p.str();
  }
  const std::string ext = binary ? ".bin" : ".txt";
  base::WriteFileAtomic(folder / ("cameras" + ext), cams);
  base::WriteFileAtomic(folder / ("images" + ext), imgs);
  base::WriteFileAtomic(folder / ("points3D" + ext), pts);
}

}  // namespace resectar::io
