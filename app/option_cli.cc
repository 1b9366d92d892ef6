#include "app/option_cli.h"

#include "core/base/error.h"

namespace resectar::app {

namespace {

std::string DefaultText(const nlohmann::json& v) {
  if (v.is_null()) return "";
  if (v.is_string()) return v.get<std::string>();
  if (v.is_array()) {
    std::string s;
    for (const auto& e : v) s += (s.empty() ? "" : ",") + e.dump();
    return s;
  }
  return v.dump();
}

}  // namespace

void BindOptions(CLI::App* sub, base::OptionSet& set) {
  for (base::OptionField& field : set.fields()) {
    const base::OptionInfo& info = field.info;
    const std::string name = info.name;
    base::OptionSet* s = &set;
    if (info.type == base::OptionType::kFlag) {
      const bool value = !info.negated;  // what the flag sets
      CLI::callback_t fn = [s, name, value](const CLI::results_t& res) {
        // `--flag` alone, or `--flag=false` (CLI11 turns a false value into "-1").
        bool given = true;
        if (!res.empty() && (res.front() == "-1" || res.front() == "false" || res.front() == "0")) given = false;
        s->SetJson(name, given ? value : !value);
        return true;
      };
      CLI::Option* opt = sub->add_option(info.Flag(), fn, info.HelpText());
      opt->expected(0, 1);
      opt->default_str("");
      continue;
    }
    if (info.type == base::OptionType::kPathList) {  // repeated: every occurrence is one path
      CLI::callback_t list = [s, name](const CLI::results_t& res) {
        try {
          s->SetJson(name, nlohmann::json(res));
        } catch (const base::Error& e) {
          throw CLI::ValidationError(e.what());
        }
        return true;
      };
      CLI::Option* opt = sub->add_option(info.Flag(), list, info.HelpText());
      opt->expected(1);
      opt->allow_extra_args(false);
      opt->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
      opt->type_name("PATH");
      continue;
    }
    CLI::callback_t fn = [s, name](const CLI::results_t& res) {
      try {
        s->SetWord(name, res.back());
      } catch (const base::Error& e) {
        throw CLI::ValidationError(e.what());
      }
      return true;
    };
    CLI::Option* opt = sub->add_option(info.Flag(), fn, info.HelpText());
    opt->expected(1);
    opt->allow_extra_args(false);
    opt->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
    const std::string def = DefaultText(field.default_value);
    if (!def.empty()) opt->default_str(def);
    if (info.required && info.positional) opt->required();
    if (info.type == base::OptionType::kInt) opt->type_name("INT");
    else if (info.type == base::OptionType::kDouble) opt->type_name("NUMBER");
    else if (info.type == base::OptionType::kPath) opt->type_name("PATH");
    else if (info.type == base::OptionType::kIntList) opt->type_name("N,N,...");
    else if (info.type == base::OptionType::kEnum) opt->type_name("CHOICE");
    else opt->type_name("TEXT");
  }
}

}  // namespace resectar::app
