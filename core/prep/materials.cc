#include "core/prep/materials.h"

#include <cmath>
#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/resources.h"

namespace resectar::prep {

std::pair<Material, Material> MaterialPresets::ForOrgan(const std::string& organ_type) const {
  const auto it = organ_types.find(organ_type);
  if (it == organ_types.end()) {
    std::string known;
    for (const auto& [name, pair] : organ_types) known += (known.empty() ? "" : ", ") + name;
    throw base::InputError("unknown organ type '" + organ_type + "' (presets exist for " + known + ")");
  }
  return {materials.at(it->second.first), materials.at(it->second.second)};
}

MaterialPresets LoadMaterialPresets(const std::filesystem::path& file) {
  const std::string text = base::ReadFileBytes(file, 1u << 20);
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  const std::string src = file.string();
  if (j.is_discarded() || !j.is_object()) throw base::FormatError(src, "not a JSON object");
  MaterialPresets p;
  if (!j.contains("materials") || !j["materials"].is_object()) {
    throw base::FormatError(src, "missing", "field 'materials'");
  }
  for (const auto& [name, m] : j["materials"].items()) {
    const std::string field = "materials." + name;
    if (!m.is_object() || !m.contains("young_modulus_kpa") || !m["young_modulus_kpa"].is_number() ||
        !m.contains("poisson_ratio") || !m["poisson_ratio"].is_number()) {
      throw base::FormatError(src, "needs numbers young_modulus_kpa and poisson_ratio", "field '" + field + "'");
    }
    Material mat{name, m["young_modulus_kpa"].get<double>(), m["poisson_ratio"].get<double>(),
                 m.value("source", "")};
    if (!(mat.young_modulus_kpa > 0) || !(mat.poisson_ratio > -1 && mat.poisson_ratio < 0.5)) {
      throw base::FormatError(src, "E must be > 0 and -1 < nu < 0.5", "field '" + field + "'");
    }
    p.materials[name] = mat;
  }
  if (j.contains("organ_types")) {
    for (const auto& [organ, pair] : j["organ_types"].items()) {
      const std::string field = "organ_types." + organ;
      if (!pair.is_object() || !pair.contains("healthy") || !pair.contains("tumour") ||
          !p.materials.count(pair["healthy"].get<std::string>()) ||
          !p.materials.count(pair["tumour"].get<std::string>())) {
        throw base::FormatError(src, "needs known 'healthy' and 'tumour' materials", "field '" + field + "'");
      }
      p.organ_types[organ] = {pair["healthy"].get<std::string>(), pair["tumour"].get<std::string>()};
    }
  }
  return p;
}

MaterialPresets DefaultMaterialPresets() { return LoadMaterialPresets(base::FindResource("materials.json")); }

}  // namespace resectar::prep
