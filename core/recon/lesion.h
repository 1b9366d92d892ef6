// Lesion localisation by colour (issue 18 item 6; seed 002 §4.3, where a coloured lesion is
// segmented and its centre placed in the fused model): `resectar localize --case DIR
// [--colour blue|green|hsv:H1-H2,SMIN,VMIN]`.
//
// Per posed keyframe (keyframes/keyframes.json, undistorted images): the pixels of the colour
// (OpenCV HSV; H in degrees here, 0–360, a range may wrap through red), opened by 2 px so that
// speckle does not count, and the largest connected patch kept when it has at least
// `min_pixels`. Its centroid is the lesion's centre seen from that keyframe. (The centroid of a
// small patch is not quite the image of its 3D centre under perspective; for a 4 mm mark seen
// from 50–150 mm the difference is a small fraction of a pixel.) The centres of all views are
// triangulated as the point nearest their rays (least squares); the view whose reprojection is
// worst is dropped while it exceeds `max_reprojection_px` (a wrong patch: a similar colour
// elsewhere, an instrument), down to two views, which must see it from at least 2° apart.
// (Lifting the patch onto the dense cloud instead — the centroid of the cloud's points of the
// colour near the rays' point — was measured and not kept: 1.88 mm against the rays' 1.42 mm
// on a 640×360 kidney phantom; with the true keyframe poses the rays' point is 0.26 mm off.)
//
// Written to lesion/ (a ResultTransaction): lesion.json — the centre in the SfM world, and in
// the reference frame in mm (DESIGN.md §4: the world scaled by the registration's s, or by the
// stereo scale of a stereo reconstruction before registration; absent when neither exists),
// the views (frame, found, pixels, centroid, reprojection error, used), the colour, the
// triangulation angle — and check.png, the keyframe with the largest patch, its outline and the
// triangulated centre reprojected. A case without posed keyframes is refused by name; no view
// of the colour, or too few consistent views, is a failed result and lesion/ is left as it was.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "core/base/progress.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::recon {

struct ColourRange {
  double h_min_deg = 0, h_max_deg = 360;  // hue range, degrees; h_min > h_max wraps through 0
  int s_min = 0, v_min = 0;               // OpenCV 8-bit saturation and value minima
};
// "blue" (methylene-blue dye: H 200–250°, S ≥ 110, V ≥ 40), "green" (ICG-like dye: H 90–160°,
// S ≥ 90, V ≥ 40), or "hsv:H1-H2,SMIN,VMIN". Throws base::InputError naming the text.
ColourRange ParseColourRange(const std::string& text);

struct LocalizeOptions {
  std::string colour = "blue";
  int min_pixels = 30;               // the smallest patch that counts as seen [px]
  double max_reprojection_px = 3.0;  // a view whose centre misses the triangulated point by more is dropped
  double min_angle_deg = 2.0;        // the widest angle between the used views' rays
  void Declare(base::OptionSet& set);
  bool Check() const;
};

struct LocalizeResult {
  bool ok = false;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs, outputs;
  std::vector<std::string> warnings;
  Eigen::Vector3d centre_world = Eigen::Vector3d::Zero();  // SfM world units
};

// Throws base::Error for bad input (no keyframes, unreadable images, a bad colour).
LocalizeResult RunLocalize(const std::filesystem::path& case_dir, const LocalizeOptions& options,
                           const base::Progress& progress = base::Progress());

// The point nearest the rays (centre c_i, unit direction d_i) in the least-squares sense; false
// when the rays are (nearly) parallel.
bool NearestPointToRays(const std::vector<Eigen::Vector3d>& centres, const std::vector<Eigen::Vector3d>& directions,
                        Eigen::Vector3d* point);

}  // namespace resectar::recon
