// Options declared once (DESIGN.md §2): an options struct keeps its in-class defaults and gains
// one `void Declare(base::OptionSet& set)` that names each field once — flag name, type,
// unit, allowed range or enum spellings, one-line help. Everything else derives from that
// declaration: the CLI11 flags (app/option_cli.h), `--options FILE.json` (ApplyJson), the
// effective options written into reports (ToJson), the range and choice checks that name the
// flag (CheckDeclared), and the forms the GUI builds (fields(), info).
//
// An OptionSet binds to one instance: `PrepareOptions o; base::OptionSet s("prepare"); o.Declare(s);`
// then setting a value through `s` writes into `o`. Values travel as JSON: numbers, booleans,
// strings, arrays of numbers. Nothing here is templated beyond the enum helper, so including it
// costs little.
#pragma once

#include <cstdint>
#include <functional>
#include <initializer_list>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace resectar::base {

enum class OptionType {
  kFlag,     // bool; `--name` sets it (a `--no-name` flag clears it when declared negated)
  kInt,      // int
  kDouble,   // double
  kString,   // free text
  kPath,     // a file or folder (relative paths are taken from the working directory)
  kEnum,     // one of `choices`, stored as the struct's enum
  kIntList,  // comma-separated integers on the command line, a JSON array in files
  kPathList, // files: the flag repeated on the command line (`--tumour A --tumour B`), a JSON
             // array in files, ';'-separated in a single word (forms)
};

// What a form or a help text needs to know about one option.
struct OptionInfo {
  std::string name;   // the flag without "--" ("spacing"); for a negated flag, the field's name
                      // ("organ-wireframe") shown as --no-organ-wireframe
  std::string help;   // one line
  std::string unit;   // "mm", "px", "s", "" (none)
  OptionType type = OptionType::kString;
  double min = -std::numeric_limits<double>::infinity();  // inclusive, numbers only
  double max = std::numeric_limits<double>::infinity();
  std::vector<std::string> choices;  // kEnum spellings, in order
  bool required = false;             // must be given (e.g. --case)
  bool negated = false;              // kFlag shown as --no-<name>: the flag clears it
  bool positional = false;           // given without a flag (`resectar info PATH`)
  bool nullable = false;             // may be unset (JSON null): "not given" has a meaning
  std::string null_meaning;          // what unset means, for help ("per tumour from case.json")

  // "--spacing" or "--no-organ-wireframe": how a user writes it.
  std::string Flag() const;
  // The text for --help: help, unit, range/choices and what unset means.
  std::string HelpText() const;
};

// One declared option bound to its field.
struct OptionField {
  OptionInfo info;
  std::function<nlohmann::json()> get;              // current value (null when unset)
  std::function<void(const nlohmann::json&)> set;   // stores a value already checked by type
  nlohmann::json default_value;                     // the value at declaration time
  bool given = false;                               // set from a file or the command line
};

// Inclusive bounds for a number.
struct Range {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
};
inline Range AtLeast(double v) { return {v, std::numeric_limits<double>::infinity()}; }

class OptionSet {
 public:
  explicit OptionSet(std::string owner = "") : owner_(std::move(owner)) {}

  // Declarations. `name` is the flag without "--"; `unit` may be "".
  OptionSet& Flag(const char* name, bool& field, const char* help);
  // A default-on feature turned off by --no-<name> (true means on).
  OptionSet& NoFlag(const char* name, bool& field, const char* help);
  // A flag whose presence clears `field` (--rigid clears `deformable`): the option's value is
  // !field.
  OptionSet& InverseFlag(const char* name, bool& field, const char* help);
  // A positional argument (info's PATH); at most one per set.
  OptionSet& Positional(const char* name, std::string& field, const char* help, bool required = true);
  OptionSet& Int(const char* name, int& field, const char* unit, const char* help, Range range = {});
  OptionSet& Double(const char* name, double& field, const char* unit, const char* help,
                    Range range = {});
  // An optional number: unset (std::nullopt) has the meaning `null_meaning`.
  OptionSet& OptionalDouble(const char* name, std::optional<double>& field, const char* unit,
                            const char* help, const char* null_meaning, Range range = {});
  OptionSet& OptionalInt(const char* name, std::optional<int>& field, const char* unit,
                         const char* help, const char* null_meaning, Range range = {});
  // A random seed (unsigned 32-bit).
  OptionSet& Seed(const char* name, std::uint32_t& field, const char* help);
  OptionSet& String(const char* name, std::string& field, const char* help);
  OptionSet& Path(const char* name, std::string& field, const char* help, bool required = false);
  OptionSet& IntList(const char* name, std::vector<int>& field, const char* help, Range range = {});
  OptionSet& PathList(const char* name, std::vector<std::string>& field, const char* help);
  // An enum with its spellings: Enum("mesher", o.mesher, {{Mesher::kGrid, "grid"}, ...}, help).
  template <typename E>
  OptionSet& Enum(const char* name, E& field, std::initializer_list<std::pair<E, const char*>> choices,
                  const char* help) {
    std::vector<std::pair<int, std::string>> c;
    for (const auto& [value, spelling] : choices) c.emplace_back(static_cast<int>(value), spelling);
    E* p = &field;
    return EnumImpl(
        name, [p] { return static_cast<int>(*p); }, [p](int v) { *p = static_cast<E>(v); }, std::move(c),
        help);
  }

  // Marks the last declared option as required.
  OptionSet& Required();

  const std::string& owner() const { return owner_; }
  std::vector<OptionField>& fields() { return fields_; }
  const std::vector<OptionField>& fields() const { return fields_; }
  // nullptr when no option has that name.
  OptionField* Find(const std::string& name);
  const OptionField* Find(const std::string& name) const;

  // Sets an option from a JSON value (a file's) or from a command-line word (`word`: the text
  // after the flag). Throws InputError naming the flag and what is wrong (wrong type, not one
  // of the choices, out of range, not a number).
  void SetJson(const std::string& name, const nlohmann::json& value, const std::string& source = "");
  void SetWord(const std::string& name, const std::string& word);

  // Applies a flat JSON object {"name": value} (an options file). Keys that are not options
  // throw FormatError naming `source` and the key; `ignore` names keys to skip (e.g. "case").
  void ApplyJson(const nlohmann::json& object, const std::string& source,
                 const std::vector<std::string>& ignore = {});
  // The effective value of every option (given or default): {"spacing": 6.0, "mesher": "grid"}.
  nlohmann::json ToJson() const;
  // The names given explicitly (from a file or the command line).
  std::vector<std::string> GivenNames() const;

  // The declared constraints: required options given, numbers in range, lists' items in range.
  // Returns "" when they hold, else the reason naming the flag ("--spacing: must be ≥ 0.5 mm,
  // got 0").
  std::string CheckDeclared() const;

 private:
  OptionSet& Add(OptionField field);
  OptionSet& EnumImpl(const char* name, std::function<int()> get, std::function<void(int)> set,
                      std::vector<std::pair<int, std::string>> choices, const char* help);
  std::string owner_;
  std::vector<OptionField> fields_;
};

// Checks an options struct the way every command and the GUI do: its declared constraints
// first (naming the flag), then its own Check() for relations between fields. Throws
// InputError("invalid <owner> options: <reason>").
void CheckOptionSet(const OptionSet& set, const std::function<bool()>& check);

// Declares, checks and returns the effective options of an options struct in one go.
template <typename Options>
nlohmann::json EffectiveOptions(const Options& options, const std::string& owner) {
  Options copy = options;
  OptionSet set(owner);
  copy.Declare(set);
  return set.ToJson();
}

}  // namespace resectar::base
