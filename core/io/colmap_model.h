// COLMAP sparse models (cameras, images, points3D) in COLMAP's text and binary formats, for
// every camera model COLMAP 3.8 writes. COLMAP puts the centre of the top-left pixel at
// (0.5, 0.5), OpenCV and ResectAR at (0, 0) (DESIGN.md §7): the reader subtracts 0.5 from
// principal points and 2D observations, the writer adds it back, so that in memory everything
// is in OpenCV's convention.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace resectar::io {

struct ColmapCamera {
  std::uint32_t id = 0;
  std::string model;           // "PINHOLE", "OPENCV", ...
  std::uint64_t width = 0, height = 0;
  std::vector<double> params;  // COLMAP's order; principal point in OpenCV convention
};

struct ColmapImage {
  std::uint32_t id = 0;
  Eigen::Quaterniond camera_from_world_q = Eigen::Quaterniond::Identity();  // (qw qx qy qz)
  Eigen::Vector3d camera_from_world_t = Eigen::Vector3d::Zero();  // [SfM units]
  std::uint32_t camera_id = 0;
  std::string name;
  std::vector<Eigen::Vector2d> points2d;  // [px], OpenCV convention
  std::vector<std::int64_t> point3d_ids;  // -1 where the observation has no 3D point
};

struct ColmapPoint3D {
  std::uint64_t id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();  // [SfM units]
  Eigen::Matrix<std::uint8_t, 3, 1> rgb = Eigen::Matrix<std::uint8_t, 3, 1>::Zero();
  double error = 0.0;  // mean reprojection error [px]
  std::vector<std::pair<std::uint32_t, std::uint32_t>> track;  // (image id, point2D index)
};

struct ColmapModel {
  std::map<std::uint32_t, ColmapCamera> cameras;
  std::map<std::uint32_t, ColmapImage> images;
  std::map<std::uint64_t, ColmapPoint3D> points;
  std::string format;  // "text" or "binary"
};

// Number of parameters of a COLMAP camera model, -1 if unknown; and model id <-> name.
int ColmapModelNumParams(const std::string& model);
std::string ColmapModelName(int model_id);
int ColmapModelId(const std::string& model);
// Indices of cx, cy in the parameter vector of a model.
std::pair<int, int> ColmapPrincipalPointIndices(const std::string& model);

// Reads a model folder holding cameras/images/points3D as .bin (preferred) or .txt.
// Throws IoError / FormatError naming the file. Checks cross references (an image's camera, a
// track's image and 2D index).
ColmapModel ReadColmapModel(const std::filesystem::path& folder);

// Parsers over bytes (each file on its own), for tests and fuzzing.
void ParseColmapCamerasBinary(std::string_view bytes, const std::string& source, ColmapModel* m);
void ParseColmapImagesBinary(std::string_view bytes, const std::string& source, ColmapModel* m);
void ParseColmapPointsBinary(std::string_view bytes, const std::string& source, ColmapModel* m);
void ParseColmapCamerasText(std::string_view text, const std::string& source, ColmapModel* m);
void ParseColmapImagesText(std::string_view text, const std::string& source, ColmapModel* m);
void ParseColmapPointsText(std::string_view text, const std::string& source, ColmapModel* m);
// Throws FormatError when references between the three parts do not resolve.
void ValidateColmapModel(const ColmapModel& m, const std::string& source);

// Writes the three files into `folder` (created if needed), atomically each.
void WriteColmapModel(const std::filesystem::path& folder, const ColmapModel& model, bool binary);

}  // namespace resectar::io
