// The ex-vivo study's statistics (issue 10; core paper §3: 29 porcine kidneys, pseudo-tumours
// resected with or without AR guidance, each outcome a negative margin, a contact or a complete
// miss; the negative-margin rate per group, 85.2 % AR (23 of 27) vs 41.9 % non-AR (13 of 31),
// p = 0.0010 by a two-tailed Fisher's exact test; three tumours excluded).
//
// A study file lists one entry per tumour:
//   {"schema_version": 1, "tumours": [
//     {"case": "kidney01", "tumour": "T1", "group": "AR", "outcome": "negative",
//      "participant": "R1", "session": "sessions/20261218T101500Z", "duration_s": 312, "notes": "..."},
//     {"case": "kidney01", "tumour": "T2", "group": "AR", "outcome": "excluded",
//      "exclusion_reason": "conic section did not cut through"}, ...]}
// `case` is a case folder relative to the study file; `tumour` one of its tumours (T1, …);
// `group` a free label; `outcome` negative | contact | miss | excluded (excluded needs its
// exclusion_reason). A (case, tumour) pair appears once — unless the study says
// "design": "paired" (each tumour resected in every group, as `simulate-study` does), where a
// (case, tumour, group, participant) entry appears once and each pair of groups is also compared
// by McNemar's exact test on the tumours both resected. The paper's own counts do not add up
// (59 tumours in the abstract, 62 in §3.2, 61 in the outcomes), so a study is checked against
// its entries only, never against a stated total.
//
// The statistics are written here rather than taken from a library: Debian 12's C++ archive has
// no statistics package (Boost.Math has the hypergeometric distribution but not the two-sided
// Fisher test, and the project does not otherwise need Boost). Both are textbook closed forms.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace resectar::eval {

enum class Outcome { kNegative, kContact, kMiss, kExcluded };
const char* ToString(Outcome o);

struct StudyEntry {
  std::string case_dir;  // as written (relative to the study file)
  std::string tumour;
  std::string group;
  Outcome outcome = Outcome::kNegative;
  std::string exclusion_reason;
  std::string participant, session, notes;
  std::optional<double> duration_s;
  int index = 0;  // position in the file (tumours[index])
};

struct Study {
  std::filesystem::path file;  // absolute
  std::string design = "independent";  // or "paired"
  std::vector<StudyEntry> entries;
};

// Reads and checks a study file: every entry's fields, outcomes, the exclusion reasons, the
// duplicates, and (when `check_cases`) that each case folder exists and has that tumour.
// Throws base::FormatError / InputError naming the file and the entry (tumours[i]).
Study ReadStudy(const std::filesystem::path& file, bool check_cases = true);
void WriteStudy(const std::filesystem::path& file, const Study& study);

// The two-tailed Fisher's exact test of the 2×2 table [[a, b], [c, d]]: the probability, under
// fixed margins, of every table no more likely than the observed one (the usual definition, as
// R's fisher.test; a relative tolerance of 1e-7 counts ties).
double FisherExactTwoTailed(int a, int b, int c, int d);
// McNemar's exact test: two-tailed binomial p of b discordant pairs one way and c the other.
double McNemarExact(int b, int c);

// The 95 % Wilson score interval of k successes in n (z = 1.959964); [0, 1] when n = 0.
struct Interval {
  double lo = 0.0, hi = 1.0;
};
Interval WilsonInterval(int k, int n, double z = 1.959963984540054);

// Counts of one group (or one participant's group).
struct GroupCounts {
  int negative = 0, contact = 0, miss = 0, excluded = 0;
  int analysed() const { return negative + contact + miss; }
  double negative_rate() const { return analysed() > 0 ? static_cast<double>(negative) / analysed() : 0.0; }
};

struct StudyStatistics {
  std::map<std::string, GroupCounts> groups;                                    // by group
  std::map<std::string, std::map<std::string, GroupCounts>> participants;       // participant → group
  struct Comparison {
    std::string a, b;
    double fisher_p = 1.0;
    std::optional<double> mcnemar_p;  // paired designs: exact, on the discordant pairs
    int discordant_a = 0, discordant_b = 0;  // pairs negative in a only, in b only
  };
  std::vector<Comparison> comparisons;  // every pair of groups, in name order
  std::vector<const StudyEntry*> excluded;
};
StudyStatistics ComputeStatistics(const Study& study);

// The report's metrics: per group its counts, the negative-margin rate and its Wilson interval;
// per pair the Fisher p; per participant the same table; the excluded tumours with reasons; and
// the flat names negative_margin_rate_<group>, fisher_p_<a>_vs_<b>.
nlohmann::json StatisticsJson(const StudyStatistics& s);

// The table as CSV: one row per group and per participant × group.
std::string StatisticsCsv(const StudyStatistics& s);

// A bar chart of the outcomes per group (stacked negative / contact / miss as fractions of the
// analysed tumours), each group's negative-margin rate with its 95 % interval, and the Fisher p
// of each pair; written as PNG. Throws base::IoError.
void WriteStudyChart(const std::filesystem::path& png, const StudyStatistics& s);

}  // namespace resectar::eval
