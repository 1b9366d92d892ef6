// Material presets (resources/materials.json): Young's modulus [kPa] and Poisson's ratio per
// tissue, with the literature source, and the healthy/tumour pair used for each organ type.
#pragma once

#include <filesystem>
#include <map>
#include <string>

namespace resectar::prep {

struct Material {
  std::string name;
  double young_modulus_kpa = 0.0;
  double poisson_ratio = 0.0;
  std::string source;
};

struct MaterialPresets {
  std::map<std::string, Material> materials;
  std::map<std::string, std::pair<std::string, std::string>> organ_types;  // healthy, tumour

  // Throws InputError naming the organ type and the known ones.
  std::pair<Material, Material> ForOrgan(const std::string& organ_type) const;
};

// Reads a presets file; throws IoError / FormatError.
MaterialPresets LoadMaterialPresets(const std::filesystem::path& file);

// The presets shipped with ResectAR: the source tree's resources/ or the one next to the
// executable. Throws IoError when neither is found.
MaterialPresets DefaultMaterialPresets();

}  // namespace resectar::prep
