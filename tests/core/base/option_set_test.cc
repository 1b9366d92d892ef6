// Options declared once (base::OptionSet): values from words and JSON, defaults, ranges, enums,
// effective options, and the failure reasons that name the flag.
#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/option_set.h"
#include "core/base/options.h"

namespace resectar::base {
namespace {

enum class Mode { kFast, kCareful };

struct Demo {
  int count = 3;
  double size_mm = 6.0;
  bool feature = true;   // --no-feature
  bool deformable = true;  // --rigid clears it
  Mode mode = Mode::kFast;
  std::vector<int> frames;
  std::optional<double> margin;
  std::string name = "x";
  void Declare(OptionSet& s) {
    s.Int("count", count, "", "how many", {1, 10});
    s.Double("size", size_mm, "mm", "how big", {0.5, 50});
    s.NoFlag("feature", feature, "turn the feature off");
    s.InverseFlag("rigid", deformable, "rigid only");
    s.Enum("mode", mode, {{Mode::kFast, "fast"}, {Mode::kCareful, "careful"}}, "speed");
    s.IntList("frames", frames, "frames", AtLeast(0));
    s.OptionalDouble("margin", margin, "mm", "margin", "per tumour", {0.1, 50});
    s.String("name", name, "a name");
  }
  bool Check() const {
    RESECTAR_CHECK_OPTION_MSG(count * size_mm < 100, "--count × --size must stay under 100 mm");
    return true;
  }
};

TEST(OptionSet, DefaultsAreTheStructsAndEffectiveOptionsListEveryOption) {
  Demo d;
  OptionSet s("demo");
  d.Declare(s);
  const nlohmann::json j = s.ToJson();
  EXPECT_EQ(j["count"], 3);
  EXPECT_DOUBLE_EQ(j["size"].get<double>(), 6.0);
  EXPECT_EQ(j["feature"], true);
  EXPECT_EQ(j["rigid"], false);
  EXPECT_EQ(j["mode"], "fast");
  EXPECT_TRUE(j["frames"].is_array());
  EXPECT_TRUE(j["margin"].is_null());
  EXPECT_EQ(j.size(), 8u);
  EXPECT_TRUE(s.GivenNames().empty());
}

TEST(OptionSet, WordsAndJsonSetTheStructsFields) {
  Demo d;
  OptionSet s("demo");
  d.Declare(s);
  s.SetWord("count", "7");
  s.SetWord("size", "2.5");
  s.SetWord("mode", "careful");
  s.SetWord("frames", "0,30,60");
  s.SetWord("margin", "4");
  s.SetJson("feature", false);
  s.SetJson("rigid", true);
  EXPECT_EQ(d.count, 7);
  EXPECT_DOUBLE_EQ(d.size_mm, 2.5);
  EXPECT_EQ(d.mode, Mode::kCareful);
  EXPECT_EQ(d.frames, (std::vector<int>{0, 30, 60}));
  ASSERT_TRUE(d.margin.has_value());
  EXPECT_DOUBLE_EQ(*d.margin, 4.0);
  EXPECT_FALSE(d.feature);
  EXPECT_FALSE(d.deformable);
  EXPECT_EQ(s.GivenNames().size(), 7u);

  // An options file: field names, and a negated flag by its flag name.
  Demo e;
  OptionSet t("demo");
  e.Declare(t);
  t.ApplyJson({{"count", 2}, {"no-feature", true}, {"mode", "careful"}, {"frames", {5}}}, "opts.json");
  EXPECT_EQ(e.count, 2);
  EXPECT_FALSE(e.feature);
  EXPECT_EQ(e.mode, Mode::kCareful);
  EXPECT_EQ(e.frames, std::vector<int>{5});
}

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(OptionSet, BadValuesNameTheFlagAndWhatIsWrong) {
  Demo d;
  OptionSet s("demo");
  d.Declare(s);
  EXPECT_EQ(ErrorOf([&] { s.SetWord("count", "abc"); }), "--count: must be a whole number, got \"abc\"");
  EXPECT_EQ(ErrorOf([&] { s.SetWord("mode", "slow"); }), "--mode: must be one of fast, careful, got \"slow\"");
  EXPECT_EQ(ErrorOf([&] { s.SetWord("frames", "1,x"); }), "--frames: \"x\" is not a whole number");
  EXPECT_EQ(ErrorOf([&] { s.SetJson("size", "big"); }), "--size: must be a number");
  EXPECT_NE(ErrorOf([&] { s.ApplyJson({{"colour", 1}}, "o.json"); }).find("o.json: 'colour' is not an option of `demo`"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { s.ApplyJson(nlohmann::json::array(), "o.json"); }).find("one JSON object"), std::string::npos);
  // Nothing was changed by the refused values.
  EXPECT_EQ(d.count, 3);
  EXPECT_EQ(d.mode, Mode::kFast);
}

TEST(OptionSet, DeclaredRangesAndChecksGiveTheFlagAndNeverAStaleReason) {
  Demo d;
  OptionSet s("demo");
  d.Declare(s);
  s.SetWord("size", "0");
  EXPECT_EQ(ErrorOf([&] { CheckOptionSet(s, [&] { return d.Check(); }); }),
            "invalid demo options: --size: must be in [0.5, 50] mm, got 0");
  s.SetWord("size", "20");
  s.SetWord("count", "9");
  EXPECT_EQ(ErrorOf([&] { CheckOptionSet(s, [&] { return d.Check(); }); }),
            "invalid demo options: --count × --size must stay under 100 mm");
  s.SetWord("count", "2");
  EXPECT_EQ(ErrorOf([&] { CheckOptionSet(s, [&] { return d.Check(); }); }), "");
  // A Check() that fails without a reason must not repeat the last one.
  EXPECT_EQ(ErrorOf([&] { CheckOptionSet(s, [] { return false; }); }),
            "invalid demo options: the combination of values is not allowed");
  s.SetWord("frames", "3,-1");
  EXPECT_EQ(ErrorOf([&] { CheckOptionSet(s, [&] { return d.Check(); }); }),
            "invalid demo options: --frames: every entry must be ≥ 0, got -1");
}

TEST(OptionSet, HelpTextCarriesUnitRangeChoicesAndUnsetMeaning) {
  Demo d;
  OptionSet s("demo");
  d.Declare(s);
  EXPECT_EQ(s.Find("size")->info.HelpText(), "how big [in [0.5, 50] mm]");
  EXPECT_EQ(s.Find("mode")->info.HelpText(), "speed {fast|careful}");
  EXPECT_EQ(s.Find("margin")->info.HelpText(), "margin [in [0.1, 50] mm] (unset: per tumour)");
  EXPECT_EQ(s.Find("feature")->info.Flag(), "--no-feature");
  EXPECT_EQ(s.Find("nothing"), nullptr);
}

}  // namespace
}  // namespace resectar::base
