// The study statistics (issue 10, core paper §3): the paper's own counts, Fisher's exact test
// against an independent computation and tabulated values, Wilson intervals, and bad study
// files named by entry.
#include "core/eval/study.h"

#include <cmath>
#include <fstream>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "tests/test_util.h"

namespace resectar::eval {
namespace {

namespace fs = std::filesystem;

// Fisher's two-tailed p computed independently: the hypergeometric probabilities of every table
// with the margins by products of ratios (no log-gamma), summed where ≤ the observed one.
double ReferenceFisher(int a, int b, int c, int d) {
  const int r1 = a + b, r2 = c + d, c1 = a + c, n = r1 + r2;
  auto prob = [&](int x) {
    // C(r1, x) C(r2, c1 - x) / C(n, c1), built as a running product.
    long double p = 1.0L;
    for (int i = 0; i < x; ++i) p *= static_cast<long double>(r1 - i) / (i + 1);
    for (int i = 0; i < c1 - x; ++i) p *= static_cast<long double>(r2 - i) / (i + 1);
    for (int i = 0; i < c1; ++i) p /= static_cast<long double>(n - i) / (i + 1);
    return p;
  };
  const long double observed = prob(a);
  long double p = 0.0L;
  for (int x = std::max(0, c1 - r2); x <= std::min(r1, c1); ++x) {
    const long double px = prob(x);
    if (px <= observed * (1.0L + 1e-9L)) p += px;
  }
  return static_cast<double>(std::min<long double>(1.0L, p));
}

TEST(Study, FisherMatchesTabulatedValues) {
  // R: fisher.test(matrix(c(3,1,1,3), 2)) — Fisher's tea tasting: p = 34/70.
  EXPECT_NEAR(FisherExactTwoTailed(3, 1, 1, 3), 34.0 / 70.0, 1e-12);
  // The textbook 1/9 vs 11/3 table: p = 0.002759.
  EXPECT_NEAR(FisherExactTwoTailed(1, 9, 11, 3), 0.002759, 5e-6);
  // One-sided extremes (zeros in the diagonal): both extreme tables count, 2 / C(10, 5).
  EXPECT_NEAR(FisherExactTwoTailed(0, 5, 5, 0), 2.0 / 252.0, 1e-12);
  EXPECT_NEAR(FisherExactTwoTailed(10, 0, 0, 10), 2.0 / 184756.0, 1e-15);
  // Degenerate margins: every table is the observed one.
  EXPECT_DOUBLE_EQ(FisherExactTwoTailed(0, 0, 0, 0), 1.0);
  EXPECT_DOUBLE_EQ(FisherExactTwoTailed(5, 0, 7, 0), 1.0);
  EXPECT_DOUBLE_EQ(FisherExactTwoTailed(0, 3, 0, 4), 1.0);
  EXPECT_THROW(FisherExactTwoTailed(-1, 2, 3, 4), base::InputError);
}

TEST(Study, FisherMatchesAnIndependentSum) {
  const int tables[][4] = {{23, 4, 13, 18}, {2, 7, 8, 2}, {0, 12, 6, 6}, {12, 0, 0, 1}, {5, 5, 5, 5},
                           {1, 0, 0, 0},    {40, 10, 25, 25}, {0, 1, 30, 2}, {7, 3, 2, 9}};
  for (const auto& t : tables) {
    const double ref = ReferenceFisher(t[0], t[1], t[2], t[3]);
    EXPECT_NEAR(FisherExactTwoTailed(t[0], t[1], t[2], t[3]), ref, 1e-9 * std::max(1.0, ref))
        << t[0] << " " << t[1] << " " << t[2] << " " << t[3];
    // The test is symmetric in rows and columns.
    EXPECT_NEAR(FisherExactTwoTailed(t[2], t[3], t[0], t[1]), ref, 1e-9 * std::max(1.0, ref));
    EXPECT_NEAR(FisherExactTwoTailed(t[0], t[2], t[1], t[3]), ref, 1e-9 * std::max(1.0, ref));
  }
}

TEST(Study, WilsonInterval) {
  // 23 of 27: 0.852 with the interval (0.675, 0.941) (e.g. statsmodels proportion_confint wilson).
  const Interval a = WilsonInterval(23, 27);
  EXPECT_NEAR(a.lo, 0.6753, 1e-3);
  EXPECT_NEAR(a.hi, 0.9408, 1e-3);
  const Interval zero = WilsonInterval(0, 10);
  EXPECT_DOUBLE_EQ(zero.lo, 0.0);
  EXPECT_NEAR(zero.hi, 0.2775, 1e-3);
  const Interval none = WilsonInterval(0, 0);
  EXPECT_DOUBLE_EQ(none.lo, 0.0);
  EXPECT_DOUBLE_EQ(none.hi, 1.0);
}

// A study of the paper's §3 outcomes: AR 23 negative + 4 contacts + 0 misses, non-AR 13 + 14 + 4,
// and 3 excluded (here: 1 AR, 2 non-AR), over invented kidneys of two tumours each.
std::string PaperStudy() {
  nlohmann::json tumours = nlohmann::json::array();
  int k = 0;
  auto add = [&](const std::string& group, const std::string& outcome, int n, const std::string& reason = "") {
    for (int i = 0; i < n; ++i, ++k) {
      nlohmann::json e = {{"case", "kidney" + std::to_string(k / 2 + 1)}, {"tumour", "T" + std::to_string(k % 2 + 1)},
                          {"group", group}, {"outcome", outcome}, {"participant", k % 3 == 0 ? "R1" : "R2"}};
      if (!reason.empty()) e["exclusion_reason"] = reason;
      tumours.push_back(e);
    }
  };
  add("AR", "negative", 23);
  add("AR", "contact", 4);
  add("AR", "excluded", 1, "conic section did not cut through");
  add("non-AR", "negative", 13);
  add("non-AR", "contact", 14);
  add("non-AR", "miss", 4);
  add("non-AR", "excluded", 2, "protocol not completed");
  return nlohmann::json({{"schema_version", 1}, {"tumours", tumours}}).dump(1);
}

TEST(Study, ThePapersCountsGiveItsNumbers) {
  test::TempDir tmp;
  const fs::path file = tmp.path() / "study.json";
  base::WriteFileAtomic(file, PaperStudy());
  const Study study = ReadStudy(file, /*check_cases=*/false);
  ASSERT_EQ(study.entries.size(), 61u);  // 27 + 31 + 3, as the paper's outcomes add up
  const StudyStatistics s = ComputeStatistics(study);
  EXPECT_NEAR(s.groups.at("AR").negative_rate(), 0.852, 5e-4);
  EXPECT_NEAR(s.groups.at("non-AR").negative_rate(), 0.419, 5e-4);
  ASSERT_EQ(s.comparisons.size(), 1u);
  EXPECT_NEAR(s.comparisons[0].fisher_p, 0.0010, 5e-5);  // the paper: p = 0.0010
  EXPECT_EQ(s.excluded.size(), 3u);
  const nlohmann::json m = StatisticsJson(s);
  EXPECT_NEAR(m["negative_margin_rate_AR"].get<double>(), 0.852, 5e-4);
  EXPECT_NEAR(m["negative_margin_rate_non-AR"].get<double>(), 0.419, 5e-4);
  EXPECT_NEAR(m["fisher_p_AR_vs_non-AR"].get<double>(), 0.0010, 5e-5);
  EXPECT_EQ(m["groups"]["non-AR"]["miss"].get<int>(), 4);
  EXPECT_EQ(m["groups"]["AR"]["contact"].get<int>(), 4);
  EXPECT_EQ(m["tumours_analysed"].get<int>(), 58);
  // Per participant, the counts add up to the groups'.
  int ar = 0;
  for (const auto& [who, groups] : s.participants) ar += groups.count("AR") ? groups.at("AR").analysed() : 0;
  EXPECT_EQ(ar, 27);
  // The table has one row per group and per participant × group.
  const std::string csv = StatisticsCsv(s);
  EXPECT_NE(csv.find("all,AR,27,23,4,0,1,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("all,non-AR,31,13,14,4,2,"), std::string::npos) << csv;
  WriteStudyChart(tmp.path() / "chart.png", s);
  EXPECT_GT(fs::file_size(tmp.path() / "chart.png"), 1000u);
}

std::string Expect(const fs::path& file, const std::string& text, bool check_cases = false) {
  base::WriteFileAtomic(file, text);
  try {
    ReadStudy(file, check_cases);
  } catch (const base::Error& e) {
    return e.what();
  }
  return "";
}

TEST(Study, BadFilesNameTheEntry) {
  test::TempDir tmp;
  const fs::path f = tmp.path() / "bad.json";
  const std::string head = R"({"schema_version": 1, "tumours": [{"case": "k1", "tumour": "T1", "group": "AR", "outcome": "negative"}, )";
  std::string why = Expect(f, head + R"({"case": "k1", "tumour": "T2", "group": "AR", "outcome": "clear"}]})");
  EXPECT_NE(why.find("tumours[1]"), std::string::npos) << why;
  EXPECT_NE(why.find("\"clear\" is not negative, contact, miss or excluded"), std::string::npos) << why;
  EXPECT_NE(why.find("bad.json"), std::string::npos) << why;
  why = Expect(f, head + R"({"case": "k1", "tumour": "T1", "group": "non-AR", "outcome": "miss"}]})");
  EXPECT_NE(why.find("tumours[1]"), std::string::npos) << why;
  EXPECT_NE(why.find("repeats case \"k1\" tumour T1 of tumours[0]"), std::string::npos) << why;
  why = Expect(f, head + R"({"case": "k1", "tumour": "T2", "group": "AR", "outcome": "excluded"}]})");
  EXPECT_NE(why.find("excluded without an \"exclusion_reason\""), std::string::npos) << why;
  why = Expect(f, head + R"({"case": "k1", "tumour": "T2", "outcome": "miss"}]})");
  EXPECT_NE(why.find("has no \"group\""), std::string::npos) << why;
  why = Expect(f, head + R"({"case": "k1", "tumour": "T2", "group": "AR", "outcome": "miss", "duration_s": -3}]})");
  EXPECT_NE(why.find("duration_s"), std::string::npos) << why;
  why = Expect(f, R"({"schema_version": 1, "tumours": []})");
  EXPECT_NE(why.find("lists no tumours"), std::string::npos) << why;
  why = Expect(f, R"({"tumours": [)");
  EXPECT_NE(why.find("not valid JSON"), std::string::npos) << why;
  // Against the cases: a case that is not there, a tumour the case does not have.
  why = Expect(f, head + R"({"case": "k1", "tumour": "T2", "group": "AR", "outcome": "miss"}]})", true);
  EXPECT_NE(why.find("tumours[0]: case \"k1\" is not a case folder"), std::string::npos) << why;
  fs::create_directories(tmp.path() / "k1");
  fs::copy(fs::path(RESECTAR_TEST_SOURCE_DIR) / ".." / "sample_cases" / "kidney" / "case.json", tmp.path() / "k1" / "case.json");
  why = Expect(f, head + R"({"case": "k1", "tumour": "T3", "group": "AR", "outcome": "miss"}]})", true);
  EXPECT_NE(why.find("tumours[1]: case \"k1\" has no tumour T3 (it has T1, T2)"), std::string::npos) << why;
  EXPECT_EQ(Expect(f, head + R"({"case": "k1", "tumour": "T2", "group": "AR", "outcome": "miss"}]})", true), "");
}

TEST(Study, PairedDesignAndMcNemar) {
  // Tabulated exact McNemar p: 2·P(X ≤ min(b, c)), X ~ Binomial(b + c, ½).
  EXPECT_NEAR(McNemarExact(1, 6), 2.0 * 8.0 / 128.0, 1e-12);
  EXPECT_NEAR(McNemarExact(0, 5), 2.0 / 32.0, 1e-12);
  EXPECT_DOUBLE_EQ(McNemarExact(3, 3), 1.0);
  EXPECT_DOUBLE_EQ(McNemarExact(0, 0), 1.0);
  // Each tumour in both groups: allowed only in a paired design, where the pairs are compared.
  test::TempDir tmp;
  const std::string entries = R"([
    {"case": "k1", "tumour": "T1", "group": "tav", "outcome": "negative", "participant": "S1"},
    {"case": "k1", "tumour": "T1", "group": "tb", "outcome": "miss", "participant": "S1"},
    {"case": "k1", "tumour": "T2", "group": "tav", "outcome": "negative", "participant": "S1"},
    {"case": "k1", "tumour": "T2", "group": "tb", "outcome": "negative", "participant": "S1"},
    {"case": "k2", "tumour": "T1", "group": "tav", "outcome": "negative", "participant": "S1"},
    {"case": "k2", "tumour": "T1", "group": "tb", "outcome": "excluded", "exclusion_reason": "no overlay", "participant": "S1"}])";
  std::string why = Expect(tmp.path() / "a.json", R"({"schema_version": 1, "tumours": )" + entries + "}");
  EXPECT_NE(why.find("repeats case \"k1\" tumour T1 of tumours[0]"), std::string::npos) << why;
  base::WriteFileAtomic(tmp.path() / "b.json", R"({"schema_version": 1, "design": "paired", "tumours": )" + entries + "}");
  const Study study = ReadStudy(tmp.path() / "b.json", false);
  EXPECT_EQ(study.design, "paired");
  const StudyStatistics s = ComputeStatistics(study);
  ASSERT_EQ(s.comparisons.size(), 1u);
  ASSERT_TRUE(s.comparisons[0].mcnemar_p.has_value());
  EXPECT_EQ(s.comparisons[0].discordant_a, 1);  // k1 T1: negative with tav only (k2 T1 is excluded in tb)
  EXPECT_EQ(s.comparisons[0].discordant_b, 0);
  EXPECT_DOUBLE_EQ(*s.comparisons[0].mcnemar_p, 1.0);
  // The same group twice for one tumour and participant is still a duplicate.
  why = Expect(tmp.path() / "c.json", R"({"schema_version": 1, "design": "paired", "tumours": [
    {"case": "k1", "tumour": "T1", "group": "tav", "outcome": "negative", "participant": "S1"},
    {"case": "k1", "tumour": "T1", "group": "tav", "outcome": "miss", "participant": "S1"}]})");
  EXPECT_NE(why.find("repeats case \"k1\" tumour T1 in group tav by S1 of tumours[0]"), std::string::npos) << why;
}

TEST(Study, WriteReadRoundTrip) {
  test::TempDir tmp;
  base::WriteFileAtomic(tmp.path() / "a.json", PaperStudy());
  const Study a = ReadStudy(tmp.path() / "a.json", false);
  WriteStudy(tmp.path() / "b.json", a);
  const Study b = ReadStudy(tmp.path() / "b.json", false);
  ASSERT_EQ(a.entries.size(), b.entries.size());
  for (std::size_t i = 0; i < a.entries.size(); ++i) {
    EXPECT_EQ(a.entries[i].case_dir, b.entries[i].case_dir);
    EXPECT_EQ(a.entries[i].outcome, b.entries[i].outcome);
    EXPECT_EQ(a.entries[i].exclusion_reason, b.entries[i].exclusion_reason);
    EXPECT_EQ(a.entries[i].participant, b.entries[i].participant);
  }
}

}  // namespace
}  // namespace resectar::eval
