// ports.json (DESIGN.md §3): the incision ports' centres [mm] in the laparoscope frame at a named
// exploration-video frame, which reconstruct makes a keyframe so that the ports enter the
// reference frame.
//   {"frame": 0, "units": "mm", "ports": [{"name": "left", "position_mm": [x, y, z]}, ...]}
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace resectar::io {

struct Port {
  std::string name;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // [mm]
};

struct PortsFile {
  int frame = 0;  // exploration-video frame whose laparoscope frame the positions are in
  std::vector<Port> ports;
};

// Throws base::IoError when missing, base::FormatError naming the file and the field: invalid
// JSON, units other than mm, no ports, a port without a name, duplicate names, non-finite
// positions, a port at the camera centre.
PortsFile ReadPorts(const std::filesystem::path& path);

// How a written port was obtained, kept beside its position (ReadPorts ignores these).
struct PortProvenance {
  std::string method;                                  // "measured", "shafts"
  Eigen::Vector3d sigma_mm = Eigen::Vector3d::Zero();  // 1-σ axes of an estimate (zero: none)
  int views = 0;                                       // shaft views used
};

// Writes ports.json atomically (and reads it back, so that what is written is what ReadPorts
// accepts). `provenance` is empty or one per port.
void WritePorts(const std::filesystem::path& path, const PortsFile& ports,
                const std::vector<PortProvenance>& provenance = {});

}  // namespace resectar::io
