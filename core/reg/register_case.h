// `register` on a case folder (DESIGN.md §3): reads the model package, the keyframes, the dense
// cloud and the operator's annotations; crops the cloud with the lasso (cloud/organ.ply, core
// paper §2.3); snaps the contour strokes to edges and saves the fragments beside them
// (annotations/contours.json); initialises (PnP + scale); runs the rigid baseline and the
// stiff-to-flexible deformable registration; writes registration/ (staged, moved in only when
// the registration succeeded, so a failed run never replaces an earlier result).
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/base/progress.h"
#include "core/io/ports.h"
#include "core/reg/contours.h"
#include "core/reg/init.h"
#include "core/reg/register.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::reg {

struct CaseRegisterOptions {
  RegisterOptions solver;
  SnapOptions snap;
  InitOptions init;
  // The flags of `register` (and the GUI's Register form).
  void Declare(base::OptionSet& set);
  bool Check() const { return solver.Check() && snap.Check() && init.Check(); }
};

struct CaseRegisterResult {
  bool ok = false;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs, outputs, warnings;  // case-relative
};

// Throws base::Error for missing or malformed input (no model, no reconstruction, no
// annotations, a contour keyframe without a pose); a registration that cannot succeed is a
// result with ok == false.
CaseRegisterResult RunRegister(const std::filesystem::path& case_dir, const CaseRegisterOptions& options,
                               const base::Progress& progress = base::Progress(),
                               const std::function<void(const std::string&)>& log_line = {});

// registration/result.json as evaluate and later stages read it.
struct RegistrationRecord {
  double scale = 0.0;                                                      // s [mm per SfM unit]
  Eigen::Isometry3d reference_from_model = Eigen::Isometry3d::Identity();  // the rigid part
  std::string dir;                                                         // case-relative folder of the surfaces
};
// Throws base::InputError when the case has no registration, FormatError when it is malformed.
// `rigid`: the rigid baseline's (registration/rigid/) instead.
RegistrationRecord ReadRegistration(const std::filesystem::path& case_dir, bool rigid = false);

// The layers of a check image (registration/check_NNNNNN.png and the GUI's Register view).
struct CheckLayers {
  bool organ = true;      // the registered organ: green tint and outline
  bool rigid = true;      // the rigid baseline's outline (blue)
  bool tumours = true;    // magenta, seen through the organ
  bool strokes = true;    // the operator's strokes (thin red)
  bool fragments = true;  // their snapped contour fragments (yellow)
  bool support = true;    // the support plane's contact line on the organ (cyan), when registered with one
  bool legend = true;
};
// The keyframes that have check images: every contour keyframe and the initialisation's.
std::vector<int> CheckFrames(const std::filesystem::path& case_dir);
// The check image of keyframe `frame` drawn from the case's registration on disk (BGR), with
// the chosen layers. Throws base::Error naming the file when the registration, the keyframe or
// its pose is missing.
cv::Mat DrawCheckImage(const std::filesystem::path& case_dir, int frame, const CheckLayers& layers);

// ports.json's ports in the reference frame: the laparoscope frame of the exploration frame it
// names, under that keyframe's pose (R, s·t). Empty, with `why` set, when the case has no
// ports.json or that frame is not a posed keyframe. Throws base::FormatError for a malformed
// ports.json.
std::vector<io::Port> PortsInReferenceFrame(const std::filesystem::path& case_dir, double scale, std::string* why);

}  // namespace resectar::reg
