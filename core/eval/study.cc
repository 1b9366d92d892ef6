#include "core/eval/study.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/image_io.h"
#include "core/io/case_manifest.h"

namespace resectar::eval {

namespace fs = std::filesystem;
using nlohmann::json;

const char* ToString(Outcome o) {
  switch (o) {
    case Outcome::kNegative: return "negative";
    case Outcome::kContact: return "contact";
    case Outcome::kMiss: return "miss";
    case Outcome::kExcluded: return "excluded";
  }
  return "?";
}

namespace {

std::string RequiredString(const json& e, const char* key, const std::string& source, const std::string& field) {
  if (!e.contains(key)) throw base::FormatError(source, std::string("has no \"") + key + "\"", field);
  if (!e[key].is_string() || e[key].get<std::string>().empty()) {
    throw base::FormatError(source, std::string("\"") + key + "\" must be a non-empty string", field);
  }
  return e[key].get<std::string>();
}

std::string OptionalString(const json& e, const char* key, const std::string& source, const std::string& field) {
  if (!e.contains(key) || e[key].is_null()) return "";
  if (!e[key].is_string()) throw base::FormatError(source, std::string("\"") + key + "\" must be a string", field);
  return e[key].get<std::string>();
}

// The tumour names of a case: case.json's names, "T<i>" for unnamed ones.
std::vector<std::string> TumourNames(const io::CaseManifest& m) {
  std::vector<std::string> out;
  for (std::size_t i = 0; i < m.tumours.size(); ++i) {
    out.push_back(m.tumours[i].name.empty() ? "T" + std::to_string(i + 1) : m.tumours[i].name);
  }
  return out;
}

double LogChoose(int n, int k) { return std::lgamma(n + 1.0) - std::lgamma(k + 1.0) - std::lgamma(n - k + 1.0); }

}  // namespace

Study ReadStudy(const fs::path& file, bool check_cases) {
  Study study;
  study.file = fs::absolute(file).lexically_normal();
  const std::string source = study.file.string();
  const json j = json::parse(base::ReadFileBytes(study.file), nullptr, false);
  if (j.is_discarded()) throw base::FormatError(source, "is not valid JSON");
  if (!j.is_object()) throw base::FormatError(source, "is not a JSON object");
  if (!j.contains("schema_version") || !j["schema_version"].is_number_integer() || j["schema_version"].get<int>() != 1) {
    throw base::FormatError(source, "needs \"schema_version\": 1");
  }
  if (!j.contains("tumours") || !j["tumours"].is_array()) throw base::FormatError(source, "needs a \"tumours\" array");
  if (j["tumours"].empty()) throw base::FormatError(source, "lists no tumours");
  if (j.contains("design")) {
    if (!j["design"].is_string() || (j["design"] != "independent" && j["design"] != "paired")) {
      throw base::FormatError(source, "\"design\" must be \"independent\" or \"paired\"");
    }
    study.design = j["design"].get<std::string>();
  }
  const bool paired = study.design == "paired";
  std::map<std::vector<std::string>, int> seen;
  std::map<std::string, std::vector<std::string>> case_tumours;  // checked once per case
  static const std::set<std::string> known = {"case", "tumour", "group", "outcome", "exclusion_reason",
                                              "participant", "session", "duration_s", "notes", "specimen"};
  for (std::size_t i = 0; i < j["tumours"].size(); ++i) {
    const json& e = j["tumours"][i];
    const std::string field = "tumours[" + std::to_string(i) + "]";
    if (!e.is_object()) throw base::FormatError(source, "must be an object", field);
    for (const auto& [key, value] : e.items()) {
      if (!known.count(key)) throw base::FormatError(source, "has an unknown field \"" + key + "\"", field);
    }
    StudyEntry s;
    s.index = static_cast<int>(i);
    s.case_dir = RequiredString(e, "case", source, field);
    s.tumour = RequiredString(e, "tumour", source, field);
    s.group = RequiredString(e, "group", source, field);
    const std::string outcome = RequiredString(e, "outcome", source, field);
    if (outcome == "negative") s.outcome = Outcome::kNegative;
    else if (outcome == "contact") s.outcome = Outcome::kContact;
    else if (outcome == "miss") s.outcome = Outcome::kMiss;
    else if (outcome == "excluded") s.outcome = Outcome::kExcluded;
    else throw base::FormatError(source, "outcome \"" + outcome + "\" is not negative, contact, miss or excluded", field);
    s.exclusion_reason = OptionalString(e, "exclusion_reason", source, field);
    if (s.outcome == Outcome::kExcluded && s.exclusion_reason.empty()) {
      throw base::FormatError(source, "is excluded without an \"exclusion_reason\"", field);
    }
    if (s.outcome != Outcome::kExcluded && !s.exclusion_reason.empty()) {
      throw base::FormatError(source, "has an exclusion_reason but the outcome \"" + outcome + "\"", field);
    }
    s.participant = OptionalString(e, "participant", source, field);
    s.session = OptionalString(e, "session", source, field);
    s.notes = OptionalString(e, "notes", source, field);
    if (s.notes.empty()) s.notes = OptionalString(e, "specimen", source, field);
    if (e.contains("duration_s") && !e["duration_s"].is_null()) {
      if (!e["duration_s"].is_number() || !std::isfinite(e["duration_s"].get<double>()) || e["duration_s"].get<double>() < 0) {
        throw base::FormatError(source, "\"duration_s\" must be a number of seconds ≥ 0", field);
      }
      s.duration_s = e["duration_s"].get<double>();
    }
    const std::vector<std::string> key =
        paired ? std::vector<std::string>{s.case_dir, s.tumour, s.group, s.participant} : std::vector<std::string>{s.case_dir, s.tumour};
    if (const auto it = seen.find(key); it != seen.end()) {
      throw base::FormatError(source, "repeats case \"" + s.case_dir + "\" tumour " + s.tumour +
                                          (paired ? " in group " + s.group + (s.participant.empty() ? "" : " by " + s.participant) : "") +
                                          " of tumours[" + std::to_string(it->second) + "]", field);
    }
    seen[key] = static_cast<int>(i);
    if (check_cases) {
      auto names = case_tumours.find(s.case_dir);
      if (names == case_tumours.end()) {
        const fs::path dir = study.file.parent_path() / s.case_dir;
        if (!io::IsCaseFolder(dir)) {
          throw base::InputError(source + ": " + field + ": case \"" + s.case_dir + "\" is not a case folder (" + dir.string() +
                                 " has no case.json)");
        }
        io::CaseManifest m;
        try {
          m = io::LoadCase(dir);
        } catch (const base::Error& err) {
          throw base::InputError(source + ": " + field + ": case \"" + s.case_dir + "\" does not read: " + err.what());
        }
        names = case_tumours.emplace(s.case_dir, TumourNames(m)).first;
      }
      if (std::find(names->second.begin(), names->second.end(), s.tumour) == names->second.end()) {
        std::string have;
        for (const auto& n : names->second) have += (have.empty() ? "" : ", ") + n;
        throw base::InputError(source + ": " + field + ": case \"" + s.case_dir + "\" has no tumour " + s.tumour + " (it has " +
                               (have.empty() ? std::string("none") : have) + ")");
      }
    }
    study.entries.push_back(std::move(s));
  }
  return study;
}

void WriteStudy(const fs::path& file, const Study& study) {
  json tumours = json::array();
  for (const auto& s : study.entries) {
    json e = {{"case", s.case_dir}, {"tumour", s.tumour}, {"group", s.group}, {"outcome", ToString(s.outcome)}};
    if (!s.exclusion_reason.empty()) e["exclusion_reason"] = s.exclusion_reason;
    if (!s.participant.empty()) e["participant"] = s.participant;
    if (!s.session.empty()) e["session"] = s.session;
    if (s.duration_s) e["duration_s"] = *s.duration_s;
    if (!s.notes.empty()) e["notes"] = s.notes;
    tumours.push_back(e);
  }
  json j = {{"schema_version", 1}, {"tumours", tumours}};
  if (study.design != "independent") j["design"] = study.design;
  base::WriteFileAtomic(file, j.dump(1) + "\n");
}

double FisherExactTwoTailed(int a, int b, int c, int d) {
  if (a < 0 || b < 0 || c < 0 || d < 0) throw base::InputError("Fisher's exact test: a negative count");
  const int r1 = a + b, r2 = c + d, c1 = a + c, n = r1 + r2;
  if (n == 0) return 1.0;
  // P(X = x) for X the top-left cell, hypergeometric with the margins fixed.
  auto log_p = [&](int x) { return LogChoose(r1, x) + LogChoose(r2, c1 - x) - LogChoose(n, c1); };
  const double observed = log_p(a);
  const int lo = std::max(0, c1 - r2), hi = std::min(r1, c1);
  double p = 0.0;
  for (int x = lo; x <= hi; ++x) {
    const double lx = log_p(x);
    if (lx <= observed + 1e-7 * std::abs(observed) + 1e-12) p += std::exp(lx);
  }
  return std::min(1.0, p);
}

double McNemarExact(int b, int c) {
  if (b < 0 || c < 0) throw base::InputError("McNemar's test: a negative count");
  const int n = b + c;
  if (n == 0) return 1.0;
  const int k = std::min(b, c);
  double tail = 0.0;  // P(X ≤ k), X ~ Binomial(n, 1/2)
  for (int i = 0; i <= k; ++i) tail += std::exp(LogChoose(n, i) - n * std::log(2.0));
  return std::min(1.0, 2.0 * tail);
}

Interval WilsonInterval(int k, int n, double z) {
  if (n <= 0) return {0.0, 1.0};
  const double p = static_cast<double>(k) / n, z2 = z * z;
  const double centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
  const double half = z / (1.0 + z2 / n) * std::sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n));
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

StudyStatistics ComputeStatistics(const Study& study) {
  StudyStatistics s;
  auto add = [](GroupCounts& g, Outcome o) {
    switch (o) {
      case Outcome::kNegative: ++g.negative; break;
      case Outcome::kContact: ++g.contact; break;
      case Outcome::kMiss: ++g.miss; break;
      case Outcome::kExcluded: ++g.excluded; break;
    }
  };
  for (const auto& e : study.entries) {
    add(s.groups[e.group], e.outcome);
    if (!e.participant.empty()) add(s.participants[e.participant][e.group], e.outcome);
    if (e.outcome == Outcome::kExcluded) s.excluded.push_back(&e);
  }
  // Paired designs: each (case, tumour, participant)'s outcome per group.
  std::map<std::vector<std::string>, std::map<std::string, Outcome>> pairs;
  if (study.design == "paired") {
    for (const auto& e : study.entries) pairs[{e.case_dir, e.tumour, e.participant}][e.group] = e.outcome;
  }
  for (auto a = s.groups.begin(); a != s.groups.end(); ++a) {
    for (auto b = std::next(a); b != s.groups.end(); ++b) {
      const GroupCounts &A = a->second, &B = b->second;
      StudyStatistics::Comparison c{a->first, b->first,
                                    FisherExactTwoTailed(A.negative, A.analysed() - A.negative, B.negative, B.analysed() - B.negative)};
      if (study.design == "paired") {
        for (const auto& [key, by_group] : pairs) {
          const auto oa = by_group.find(a->first), ob = by_group.find(b->first);
          if (oa == by_group.end() || ob == by_group.end() || oa->second == Outcome::kExcluded || ob->second == Outcome::kExcluded) continue;
          const bool na = oa->second == Outcome::kNegative, nb = ob->second == Outcome::kNegative;
          c.discordant_a += na && !nb;
          c.discordant_b += nb && !na;
        }
        c.mcnemar_p = McNemarExact(c.discordant_a, c.discordant_b);
      }
      s.comparisons.push_back(c);
    }
  }
  return s;
}

namespace {

json CountsJson(const GroupCounts& g) {
  const Interval ci = WilsonInterval(g.negative, g.analysed());
  return {{"negative", g.negative},
          {"contact", g.contact},
          {"miss", g.miss},
          {"excluded", g.excluded},
          {"analysed", g.analysed()},
          {"negative_margin_rate", g.analysed() > 0 ? json(g.negative_rate()) : json(nullptr)},
          {"negative_margin_rate_ci95", {ci.lo, ci.hi}}};
}

}  // namespace

json StatisticsJson(const StudyStatistics& s) {
  json m = json::object();
  json groups = json::object();
  for (const auto& [name, g] : s.groups) {
    groups[name] = CountsJson(g);
    if (g.analysed() > 0) m["negative_margin_rate_" + name] = g.negative_rate();
  }
  m["groups"] = groups;
  json comparisons = json::array();
  for (const auto& c : s.comparisons) {
    json cj = {{"a", c.a}, {"b", c.b}, {"fisher_p", c.fisher_p}, {"test", "two-tailed Fisher's exact, negative vs not"}};
    m["fisher_p_" + c.a + "_vs_" + c.b] = c.fisher_p;
    if (c.mcnemar_p) {
      cj["mcnemar_p"] = *c.mcnemar_p;
      cj["discordant"] = {c.discordant_a, c.discordant_b};
      m["mcnemar_p_" + c.a + "_vs_" + c.b] = *c.mcnemar_p;
    }
    comparisons.push_back(cj);
  }
  m["comparisons"] = comparisons;
  json participants = json::object();
  for (const auto& [who, by_group] : s.participants) {
    json g = json::object();
    for (const auto& [name, counts] : by_group) g[name] = CountsJson(counts);
    participants[who] = g;
  }
  m["participants"] = participants;
  json excluded = json::array();
  for (const StudyEntry* e : s.excluded) {
    excluded.push_back({{"entry", e->index}, {"case", e->case_dir}, {"tumour", e->tumour}, {"group", e->group},
                        {"reason", e->exclusion_reason}});
  }
  m["excluded"] = excluded;
  int total = 0, analysed = 0;
  for (const auto& [name, g] : s.groups) {
    total += g.analysed() + g.excluded;
    analysed += g.analysed();
  }
  m["tumours"] = total;
  m["tumours_analysed"] = analysed;
  return m;
}

std::string StatisticsCsv(const StudyStatistics& s) {
  std::ostringstream out;
  out << "participant,group,analysed,negative,contact,miss,excluded,negative_margin_rate,ci95_lo,ci95_hi\n";
  auto row = [&](const std::string& who, const std::string& group, const GroupCounts& g) {
    const Interval ci = WilsonInterval(g.negative, g.analysed());
    out << who << ',' << group << ',' << g.analysed() << ',' << g.negative << ',' << g.contact << ',' << g.miss << ','
        << g.excluded << ',';
    if (g.analysed() > 0) out << g.negative_rate();
    out << ',' << ci.lo << ',' << ci.hi << '\n';
  };
  for (const auto& [name, g] : s.groups) row("all", name, g);
  for (const auto& [who, by_group] : s.participants) {
    for (const auto& [name, g] : by_group) row(who, name, g);
  }
  return out.str();
}

void WriteStudyChart(const fs::path& png, const StudyStatistics& s) {
  const int groups = static_cast<int>(s.groups.size());
  const int bar = 110, gap = 60, left = 80, top = 60, plot_h = 360;
  const int width = std::max(760, left + groups * (bar + gap) + 40);
  const int height = top + plot_h + 130 + 22 * static_cast<int>(s.comparisons.size());
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar ink(40, 40, 40), grid(225, 225, 225);
  const cv::Scalar colours[3] = {cv::Scalar(96, 174, 39), cv::Scalar(18, 156, 243), cv::Scalar(60, 76, 231)};  // BGR
  const char* names[3] = {"negative", "contact", "miss"};
  auto y_of = [&](double f) { return top + static_cast<int>(std::lround((1.0 - f) * plot_h)); };
  cv::putText(img, "Outcomes per group (fraction of analysed tumours)", {left, 30}, cv::FONT_HERSHEY_SIMPLEX, 0.6, ink, 1,
              cv::LINE_AA);
  for (int t = 0; t <= 10; t += 2) {
    const int y = y_of(t / 10.0);
    cv::line(img, {left, y}, {width - 20, y}, grid, 1);
    cv::putText(img, std::to_string(t * 10) + "%", {left - 50, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, ink, 1, cv::LINE_AA);
  }
  int x = left + gap / 2;
  for (const auto& [name, g] : s.groups) {
    const int n = std::max(1, g.analysed());
    const int counts[3] = {g.negative, g.contact, g.miss};
    double base = 0.0;
    for (int k = 0; k < 3; ++k) {
      const double f = static_cast<double>(counts[k]) / n;
      if (f > 0) cv::rectangle(img, cv::Point(x, y_of(base + f)), cv::Point(x + bar, y_of(base)), colours[k], cv::FILLED);
      base += f;
    }
    if (g.analysed() > 0) {
      const Interval ci = WilsonInterval(g.negative, g.analysed());
      const int cx = x + bar / 2;
      cv::line(img, {cx, y_of(ci.lo)}, {cx, y_of(ci.hi)}, ink, 2, cv::LINE_AA);
      cv::line(img, {cx - 8, y_of(ci.lo)}, {cx + 8, y_of(ci.lo)}, ink, 2, cv::LINE_AA);
      cv::line(img, {cx - 8, y_of(ci.hi)}, {cx + 8, y_of(ci.hi)}, ink, 2, cv::LINE_AA);
    }
    cv::putText(img, name, {x, top + plot_h + 22}, cv::FONT_HERSHEY_SIMPLEX, 0.55, ink, 1, cv::LINE_AA);
    cv::putText(img, "n=" + std::to_string(g.analysed()) + (g.excluded ? " (+" + std::to_string(g.excluded) + " excl.)" : ""),
                {x, top + plot_h + 42}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1, cv::LINE_AA);
    if (g.analysed() > 0) {
      char text[64];
      std::snprintf(text, sizeof text, "neg. %.1f%%", 100.0 * g.negative_rate());
      cv::putText(img, text, {x, top + plot_h + 60}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1, cv::LINE_AA);
    }
    x += bar + gap;
  }
  int ly = top + plot_h + 90;
  int lx = left;
  for (int k = 0; k < 3; ++k) {
    cv::rectangle(img, cv::Point(lx, ly - 12), cv::Point(lx + 14, ly + 2), colours[k], cv::FILLED);
    cv::putText(img, names[k], {lx + 20, ly}, cv::FONT_HERSHEY_SIMPLEX, 0.45, ink, 1, cv::LINE_AA);
    lx += 110;
  }
  cv::putText(img, "I  95% Wilson interval of the negative rate", {lx, ly}, cv::FONT_HERSHEY_SIMPLEX, 0.45, ink, 1, cv::LINE_AA);
  for (const auto& c : s.comparisons) {
    ly += 22;
    char text[160];
    std::snprintf(text, sizeof text, "%s vs %s: two-tailed Fisher p = %.4g", c.a.c_str(), c.b.c_str(), c.fisher_p);
    cv::putText(img, text, {left, ly}, cv::FONT_HERSHEY_SIMPLEX, 0.45, ink, 1, cv::LINE_AA);
  }
  io::WriteImageAtomic(png, img);
}

}  // namespace resectar::eval
