#include "core/io/ports.h"

#include <cmath>
#include <set>

#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::io {

using nlohmann::json;

PortsFile ReadPorts(const std::filesystem::path& path) {
  const std::string source = path.string();
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw base::IoError(source, "the ports file is missing");
  json j;
  try {
    j = json::parse(base::ReadFileBytes(path));
  } catch (const json::exception& e) {
    throw base::FormatError(source, std::string("invalid JSON: ") + e.what());
  }
  if (!j.is_object()) throw base::FormatError(source, "not a JSON object");
  PortsFile out;
  if (!j.contains("frame") || !j["frame"].is_number_integer() || j["frame"].get<int>() < 0) {
    throw base::FormatError(source, "\"frame\" must be the exploration-video frame index (an integer >= 0)");
  }
  out.frame = j["frame"].get<int>();
  if (j.contains("units") && j["units"] != "mm") {
    throw base::FormatError(source, "\"units\" is " + j["units"].dump() + "; port positions must be in mm");
  }
  if (!j.contains("ports") || !j["ports"].is_array() || j["ports"].empty()) {
    throw base::FormatError(source, "\"ports\" must be a non-empty array");
  }
  std::set<std::string> names;
  for (std::size_t i = 0; i < j["ports"].size(); ++i) {
    const json& pj = j["ports"][i];
    const std::string field = "ports[" + std::to_string(i) + "]";
    Port p;
    if (!pj.is_object() || !pj.contains("name") || !pj["name"].is_string() || pj["name"].get<std::string>().empty()) {
      throw base::FormatError(source, field + ".name must be a non-empty string");
    }
    p.name = pj["name"].get<std::string>();
    if (!names.insert(p.name).second) throw base::FormatError(source, field + ".name \"" + p.name + "\" is used twice");
    const json& pos = pj.contains("position_mm") ? pj["position_mm"] : json();
    if (!pos.is_array() || pos.size() != 3 || !pos[0].is_number() || !pos[1].is_number() || !pos[2].is_number()) {
      throw base::FormatError(source, field + ".position_mm must be [x, y, z] in mm");
    }
    p.position = Eigen::Vector3d(pos[0].get<double>(), pos[1].get<double>(), pos[2].get<double>());
    if (!p.position.allFinite()) throw base::FormatError(source, field + ".position_mm is not finite");
    if (p.position.norm() < 1e-6) throw base::FormatError(source, field + ".position_mm is the camera centre");
    out.ports.push_back(std::move(p));
  }
  return out;
}

void WritePorts(const std::filesystem::path& path, const PortsFile& ports, const std::vector<PortProvenance>& provenance) {
  json list = json::array();
  for (std::size_t i = 0; i < ports.ports.size(); ++i) {
    const Port& p = ports.ports[i];
    json pj = {{"name", p.name}, {"position_mm", {p.position.x(), p.position.y(), p.position.z()}}};
    if (i < provenance.size()) {
      pj["method"] = provenance[i].method;
      if (provenance[i].sigma_mm.squaredNorm() > 0) {
        pj["sigma_mm"] = {provenance[i].sigma_mm.x(), provenance[i].sigma_mm.y(), provenance[i].sigma_mm.z()};
      }
      if (provenance[i].views > 0) pj["views"] = provenance[i].views;
    }
    list.push_back(pj);
  }
  const json j = {{"frame", ports.frame}, {"units", "mm"},
                  {"frame_of_reference", "laparoscope at exploration frame " + std::to_string(ports.frame)},
                  {"ports", list}};
  // Checked by the reader before it replaces anything.
  std::filesystem::path check = path;
  check += ".check";
  base::WriteFileAtomic(check, j.dump(2) + "\n");
  std::error_code ec;
  try {
    ReadPorts(check);
  } catch (...) {
    std::filesystem::remove(check, ec);
    throw;
  }
  std::filesystem::rename(check, path, ec);
  if (ec) throw base::IoError(path.string(), "cannot replace: " + ec.message());
}

}  // namespace resectar::io
