#include "core/io/pose_csv.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::io {

std::vector<PoseRow> ReadPoseCsv(const std::filesystem::path& path) {
  std::istringstream in(base::ReadFileBytes(path));
  std::string line;
  if (!std::getline(in, line)) throw base::FormatError(path.string(), "is empty (expected a header line)");
  std::vector<PoseRow> rows;
  int number = 1;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty() || line == "\r") continue;
    const std::string where = "line " + std::to_string(number);
    double v[14];
    int n = 0;
    const char* p = line.c_str();
    while (*p && n < 14) {
      char* end = nullptr;
      errno = 0;
      v[n] = std::strtod(p, &end);
      if (end == p || errno == ERANGE || !std::isfinite(v[n])) {
        throw base::FormatError(path.string(), "column " + std::to_string(n + 1) + " is not a number", where);
      }
      ++n;
      p = end;
      if (*p == ',') ++p;
      else if (*p && *p != '\r') throw base::FormatError(path.string(), "unexpected character after column " + std::to_string(n), where);
    }
    if (n != 14 || (*p && *p != '\r')) throw base::FormatError(path.string(), "needs 14 columns (frame, time_s, R row-major, t)", where);
    PoseRow r;
    r.frame = static_cast<int>(v[0]);
    r.time_s = v[1];
    Eigen::Matrix3d R;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) R(a, b) = v[2 + 3 * a + b];
    if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-5 || R.determinant() < 0) {
      throw base::FormatError(path.string(), "the rotation is not orthonormal", where);
    }
    r.camera_from_scene.linear() = R;
    r.camera_from_scene.translation() = Eigen::Vector3d(v[11], v[12], v[13]);
    rows.push_back(r);
  }
  return rows;
}

nlohmann::json TransformJson(const Eigen::Isometry3d& T) {
  nlohmann::json m = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) {
    nlohmann::json row = nlohmann::json::array();
    for (int c = 0; c < 4; ++c) row.push_back(T.matrix()(r, c));
    m.push_back(row);
  }
  return m;
}

Eigen::Isometry3d TransformFromJson(const nlohmann::json& j, const std::string& source, const std::string& field) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (!j.is_array() || j.size() < 3) throw base::FormatError(source, "must be a 4×4 array", "field '" + field + "'");
  for (int a = 0; a < 3; ++a) {
    if (!j[a].is_array() || j[a].size() != 4) throw base::FormatError(source, "must be a 4×4 array", "field '" + field + "'");
    for (int b = 0; b < 4; ++b) {
      if (!j[a][b].is_number()) throw base::FormatError(source, "must hold numbers", "field '" + field + "'");
      T.matrix()(a, b) = j[a][b].get<double>();
    }
  }
  return T;
}

}  // namespace resectar::io
