#include "core/base/option_set.h"

#include <cmath>
#include <sstream>

#include "core/base/error.h"
#include "core/base/options.h"

namespace resectar::base {

using nlohmann::json;

namespace {

std::string NumberText(double v) {
  if (std::isinf(v)) return v > 0 ? "∞" : "-∞";
  std::ostringstream s;
  s << v;
  return s.str();
}

std::string UnitSuffix(const OptionInfo& info) { return info.unit.empty() ? "" : " " + info.unit; }

bool InRange(const OptionInfo& info, double v) { return v >= info.min && v <= info.max; }

std::string RangeText(const OptionInfo& info) {
  const bool lo = std::isfinite(info.min), hi = std::isfinite(info.max);
  if (lo && hi) return "in [" + NumberText(info.min) + ", " + NumberText(info.max) + "]" + UnitSuffix(info);
  if (lo) return "≥ " + NumberText(info.min) + UnitSuffix(info);
  if (hi) return "≤ " + NumberText(info.max) + UnitSuffix(info);
  return "";
}

// A JSON value as the option's type wants it, or a reason why not.
json Coerce(const OptionInfo& info, const json& v, std::string& why) {
  if (v.is_null()) {
    if (info.nullable) return v;
    why = "must be given a value";
    return {};
  }
  switch (info.type) {
    case OptionType::kFlag:
      if (v.is_boolean()) return v;
      why = "must be true or false";
      return {};
    case OptionType::kInt:
      if (v.is_number_integer()) return v;
      if (v.is_number_float() && std::floor(v.get<double>()) == v.get<double>()) return static_cast<long long>(v.get<double>());
      why = "must be a whole number";
      return {};
    case OptionType::kDouble:
      if (v.is_number()) {
        if (!std::isfinite(v.get<double>())) {
          why = "must be a finite number";
          return {};
        }
        return v.get<double>();
      }
      why = "must be a number";
      return {};
    case OptionType::kString:
    case OptionType::kPath:
      if (v.is_string()) return v;
      if (v.is_number()) return v.dump();
      why = "must be a string";
      return {};
    case OptionType::kEnum:
      if (v.is_string()) {
        for (const auto& c : info.choices) {
          if (c == v.get<std::string>()) return v;
        }
      }
      {
        std::string list;
        for (const auto& c : info.choices) list += (list.empty() ? "" : ", ") + c;
        why = "must be one of " + list + ", got " + v.dump();
      }
      return {};
    case OptionType::kPathList:
      if (v.is_string()) return json::array({v});
      if (v.is_array()) {
        for (const auto& e : v) {
          if (!e.is_string()) {
            why = "must be a list of paths (strings)";
            return {};
          }
        }
        return v;
      }
      why = "must be a list of paths (strings)";
      return {};
    case OptionType::kIntList:
      if (v.is_array()) {
        for (const auto& e : v) {
          if (!e.is_number_integer()) {
            why = "must be a list of whole numbers";
            return {};
          }
        }
        return v;
      }
      if (v.is_number_integer()) return json::array({v});
      why = "must be a list of whole numbers";
      return {};
  }
  why = "has an unknown type";
  return {};
}

// Parses a command-line word into the option's JSON value, or a reason why not.
json ParseWord(const OptionInfo& info, const std::string& word, std::string& why) {
  auto parse_number = [&](const std::string& t, bool integer, json& out) {
    try {
      std::size_t used = 0;
      if (integer) {
        const long long v = std::stoll(t, &used);
        out = v;
      } else {
        const double v = std::stod(t, &used);
        out = v;
      }
      return used == t.size();
    } catch (const std::exception&) {
      return false;
    }
  };
  switch (info.type) {
    case OptionType::kFlag: {
      if (word == "true" || word == "1" || word == "on" || word == "yes") return true;
      if (word == "false" || word == "0" || word == "off" || word == "no") return false;
      why = "must be true or false, got \"" + word + "\"";
      return {};
    }
    case OptionType::kInt:
    case OptionType::kDouble: {
      json out;
      if ((word == "none" || word.empty()) && info.nullable) return nullptr;
      if (!parse_number(word, info.type == OptionType::kInt, out)) {
        why = std::string(info.type == OptionType::kInt ? "must be a whole number" : "must be a number") +
              ", got \"" + word + "\"";
        return {};
      }
      return out;
    }
    case OptionType::kString:
    case OptionType::kPath:
    case OptionType::kEnum:
      return word;
    case OptionType::kPathList: {
      json a = json::array();
      std::stringstream ss(word);
      for (std::string t; std::getline(ss, t, ';');) {
        if (!t.empty()) a.push_back(t);
      }
      return a;
    }
    case OptionType::kIntList: {
      json a = json::array();
      std::stringstream ss(word);
      for (std::string t; std::getline(ss, t, ',');) {
        if (t.empty()) continue;
        json v;
        if (!parse_number(t, true, v)) {
          why = "\"" + t + "\" is not a whole number";
          return {};
        }
        a.push_back(v);
      }
      return a;
    }
  }
  why = "has an unknown type";
  return {};
}

OptionField Field(const char* name, const char* help, const char* unit, OptionType type, std::function<json()> get,
                  std::function<void(const json&)> set) {
  OptionField f;
  f.info.name = name;
  f.info.help = help;
  f.info.unit = unit;
  f.info.type = type;
  f.get = std::move(get);
  f.set = std::move(set);
  return f;
}

}  // namespace

std::string OptionInfo::Flag() const {
  if (positional) return name;
  return (negated ? "--no-" : "--") + name;
}

std::string OptionInfo::HelpText() const {
  std::string text = help;
  if (type == OptionType::kEnum) {
    std::string list;
    for (const auto& c : choices) list += (list.empty() ? "" : "|") + c;
    text += " {" + list + "}";
  }
  const std::string range = RangeText(*this);
  if (!range.empty()) text += " [" + range + "]";
  else if (!unit.empty() && type != OptionType::kFlag) text += " [" + unit + "]";
  if (nullable && !null_meaning.empty()) text += " (unset: " + null_meaning + ")";
  return text;
}

OptionSet& OptionSet::Add(OptionField field) {
  field.default_value = field.get();
  fields_.push_back(std::move(field));
  return *this;
}

OptionSet& OptionSet::Flag(const char* name, bool& field, const char* help) {
  bool* p = &field;
  return Add(Field(name, help, "", OptionType::kFlag, [p] { return json(*p); },
              [p](const json& v) { *p = v.get<bool>(); }));
}

OptionSet& OptionSet::NoFlag(const char* name, bool& field, const char* help) {
  bool* p = &field;
  OptionField f = Field(name, help, "", OptionType::kFlag, [p] { return json(*p); },
                [p](const json& v) { *p = v.get<bool>(); });
  f.info.negated = true;
  return Add(std::move(f));
}

OptionSet& OptionSet::InverseFlag(const char* name, bool& field, const char* help) {
  bool* p = &field;
  return Add(Field(name, help, "", OptionType::kFlag, [p] { return json(!*p); },
              [p](const json& v) { *p = !v.get<bool>(); }));
}

OptionSet& OptionSet::Positional(const char* name, std::string& field, const char* help, bool required) {
  std::string* p = &field;
  OptionField f = Field(name, help, "", OptionType::kPath, [p] { return json(*p); },
                [p](const json& v) { *p = v.get<std::string>(); });
  f.info.positional = true;
  f.info.required = required;
  return Add(std::move(f));
}

OptionSet& OptionSet::Int(const char* name, int& field, const char* unit, const char* help, Range range) {
  int* p = &field;
  OptionField f = Field(name, help, unit, OptionType::kInt, [p] { return json(*p); },
                [p](const json& v) { *p = v.get<int>(); });
  f.info.min = range.min;
  f.info.max = range.max;
  return Add(std::move(f));
}

OptionSet& OptionSet::Double(const char* name, double& field, const char* unit, const char* help, Range range) {
  double* p = &field;
  OptionField f = Field(name, help, unit, OptionType::kDouble, [p] { return json(*p); },
                [p](const json& v) { *p = v.get<double>(); });
  f.info.min = range.min;
  f.info.max = range.max;
  return Add(std::move(f));
}

namespace {
// An optional number: unset (JSON null) has the meaning `null_meaning`.
template <typename T>
OptionField OptionalField(const char* name, std::optional<T>& field, const char* unit, const char* help,
                          const char* null_meaning, Range range, OptionType type) {
  auto* p = &field;
  OptionField f = Field(name, help, unit, type, [p] { return *p ? json(**p) : json(nullptr); },
                        [p](const json& v) {
                          if (v.is_null()) p->reset();
                          else *p = v.get<T>();
                        });
  f.info.min = range.min;
  f.info.max = range.max;
  f.info.nullable = true;
  f.info.null_meaning = null_meaning;
  return f;
}
}  // namespace

OptionSet& OptionSet::OptionalDouble(const char* name, std::optional<double>& field, const char* unit,
                                     const char* help, const char* null_meaning, Range range) {
  return Add(OptionalField(name, field, unit, help, null_meaning, range, OptionType::kDouble));
}

OptionSet& OptionSet::OptionalInt(const char* name, std::optional<int>& field, const char* unit, const char* help,
                                  const char* null_meaning, Range range) {
  return Add(OptionalField(name, field, unit, help, null_meaning, range, OptionType::kInt));
}

OptionSet& OptionSet::Seed(const char* name, std::uint32_t& field, const char* help) {
  std::uint32_t* p = &field;
  OptionField f = Field(name, help, "", OptionType::kInt, [p] { return json(*p); },
                [p](const json& v) { *p = static_cast<std::uint32_t>(v.get<long long>()); });
  f.info.min = 0;
  f.info.max = 4294967295.0;
  return Add(std::move(f));
}

OptionSet& OptionSet::String(const char* name, std::string& field, const char* help) {
  std::string* p = &field;
  return Add(Field(name, help, "", OptionType::kString, [p] { return json(*p); },
              [p](const json& v) { *p = v.get<std::string>(); }));
}

OptionSet& OptionSet::Path(const char* name, std::string& field, const char* help, bool required) {
  std::string* p = &field;
  OptionField f = Field(name, help, "", OptionType::kPath, [p] { return json(*p); },
                [p](const json& v) { *p = v.get<std::string>(); });
  f.info.required = required;
  return Add(std::move(f));
}

OptionSet& OptionSet::PathList(const char* name, std::vector<std::string>& field, const char* help) {
  auto* p = &field;
  return Add(Field(name, help, "", OptionType::kPathList, [p] { return json(*p); },
                   [p](const json& v) { *p = v.get<std::vector<std::string>>(); }));
}

OptionSet& OptionSet::IntList(const char* name, std::vector<int>& field, const char* help, Range range) {
  auto* p = &field;
  OptionField f = Field(name, help, "", OptionType::kIntList, [p] { return json(*p); },
                [p](const json& v) { *p = v.get<std::vector<int>>(); });
  f.info.min = range.min;
  f.info.max = range.max;
  return Add(std::move(f));
}

OptionSet& OptionSet::EnumImpl(const char* name, std::function<int()> get, std::function<void(int)> set,
                               std::vector<std::pair<int, std::string>> choices, const char* help) {
  OptionField f = Field(name, help, "", OptionType::kEnum, nullptr, nullptr);
  for (const auto& c : choices) f.info.choices.push_back(c.second);
  f.get = [get, choices]() -> json {
    const int v = get();
    for (const auto& c : choices) {
      if (c.first == v) return c.second;
    }
    return nullptr;
  };
  f.set = [set, choices](const json& v) {
    for (const auto& c : choices) {
      if (c.second == v.get<std::string>()) set(c.first);
    }
  };
  return Add(std::move(f));
}

OptionSet& OptionSet::Required() {
  if (!fields_.empty()) fields_.back().info.required = true;
  return *this;
}

OptionField* OptionSet::Find(const std::string& name) {
  for (auto& f : fields_) {
    if (f.info.name == name) return &f;
  }
  return nullptr;
}

const OptionField* OptionSet::Find(const std::string& name) const {
  return const_cast<OptionSet*>(this)->Find(name);
}

void OptionSet::SetJson(const std::string& name, const json& value, const std::string& source) {
  OptionField* f = Find(name);
  if (!f) throw InputError((source.empty() ? "" : source + ": ") + "'" + name + "' is not an option");
  std::string why;
  const json v = Coerce(f->info, value, why);
  if (!why.empty()) {
    throw InputError((source.empty() ? "" : source + ": ") + f->info.Flag() + ": " + why);
  }
  f->set(v);
  f->given = true;
}

void OptionSet::SetWord(const std::string& name, const std::string& word) {
  OptionField* f = Find(name);
  if (!f) throw InputError("'" + name + "' is not an option");
  std::string why;
  const json v = ParseWord(f->info, word, why);
  if (!why.empty()) throw InputError(f->info.Flag() + ": " + why);
  SetJson(name, v);
}

void OptionSet::ApplyJson(const json& object, const std::string& source, const std::vector<std::string>& ignore) {
  if (!object.is_object()) {
    throw FormatError(source, "an options file holds one JSON object {\"name\": value}");
  }
  for (const auto& [key, value] : object.items()) {
    bool skip = false;
    for (const auto& i : ignore) skip = skip || i == key;
    if (skip) continue;
    // A negated flag may be written by its field name ("organ-wireframe": false) or by its flag
    // name ("no-organ-wireframe": true).
    std::string name = key;
    json v = value;
    if (!Find(name) && key.rfind("no-", 0) == 0) {
      const OptionField* f = Find(key.substr(3));
      if (f && f->info.negated) {
        name = key.substr(3);
        if (v.is_boolean()) v = !v.get<bool>();
      }
    }
    if (!Find(name)) {
      throw FormatError(source, "'" + key + "' is not an option" + (owner_.empty() ? "" : " of `" + owner_ + "`") +
                                    (owner_.empty() ? "" : " (see resectar " + owner_ + " --help)"));
    }
    try {
      SetJson(name, v);
    } catch (const InputError& e) {
      throw FormatError(source, e.what(), "option '" + key + "'");
    }
  }
}

json OptionSet::ToJson() const {
  json j = json::object();
  for (const auto& f : fields_) j[f.info.name] = f.get();
  return j;
}

std::vector<std::string> OptionSet::GivenNames() const {
  std::vector<std::string> names;
  for (const auto& f : fields_) {
    if (f.given) names.push_back(f.info.name);
  }
  return names;
}

std::string OptionSet::CheckDeclared() const {
  for (const auto& f : fields_) {
    const OptionInfo& info = f.info;
    const json v = f.get();
    if (info.required && (v.is_null() || (v.is_string() && v.get<std::string>().empty()))) {
      return info.Flag() + ": is required";
    }
    if (v.is_null()) continue;
    if (info.type == OptionType::kInt || info.type == OptionType::kDouble) {
      const double d = v.get<double>();
      if (!std::isfinite(d)) return info.Flag() + ": must be a finite number";
      if (!InRange(info, d)) return info.Flag() + ": must be " + RangeText(info) + ", got " + NumberText(d);
    } else if (info.type == OptionType::kIntList) {
      for (const auto& e : v) {
        const double d = e.get<double>();
        if (!InRange(info, d)) {
          return info.Flag() + ": every entry must be " + RangeText(info) + ", got " + NumberText(d);
        }
      }
    }
  }
  return "";
}

void CheckOptionSet(const OptionSet& set, const std::function<bool()>& check) {
  const std::string what = set.owner().empty() ? "" : set.owner() + " ";
  const std::string declared = set.CheckDeclared();
  if (!declared.empty()) throw InputError("invalid " + what + "options: " + declared);
  ClearOptionFailure();
  if (check && !check()) {
    const std::string reason = LastOptionFailure();
    throw InputError("invalid " + what + "options: " +
                     (reason.empty() ? "the combination of values is not allowed" : reason));
  }
}

}  // namespace resectar::base
