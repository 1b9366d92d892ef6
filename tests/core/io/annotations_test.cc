// Annotation files: what a person's input may hold, and the messages for what it must not.
#include "core/io/annotations.h"

#include <gtest/gtest.h>

#include "core/base/error.h"

namespace resectar::io {
namespace {

using nlohmann::json;

AnnotationContext Context() {
  AnnotationContext c;
  c.width = 1280;
  c.height = 720;
  c.keyframes = {0, 30, 60};
  return c;
}

json GoodInit() {
  return {{"schema_version", 1}, {"frame", 0}, {"units", "mm"},
          {"pairs", {{{"model_mm", {0, 0, 0}}, {"pixel", {100, 100}}},
                     {{"model_mm", {30, 0, 0}}, {"pixel", {600, 120}}},
                     {{"model_mm", {0, 20, 5}}, {"pixel", {140, 500}}},
                     {{"model_mm", {25, 25, 10}}, {"pixel", {640, 520}}}}}};
}

std::string MessageOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const base::FormatError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(Annotations, ValidFilesRoundTrip) {
  const InitAnnotations init = ParseInit(GoodInit(), "init.json", Context());
  ASSERT_EQ(init.pairs.size(), 4u);
  EXPECT_EQ(ParseInit(ToJson(init), "again", Context()).pairs[3].pixel, Eigen::Vector2d(640, 520));
  const json contours = {{"schema_version", 1},
                         {"keyframes", {{{"frame", 30}, {"strokes", {{{10, 10}, {20, 12}, {30, 15}}}}}}}};
  const ContourAnnotations c = ParseContours(contours, "contours.json", Context());
  ASSERT_EQ(c.keyframes.size(), 1u);
  EXPECT_EQ(c.keyframes[0].strokes[0].size(), 3u);
  EXPECT_EQ(ParseContours(ToJson(c), "again", Context()).keyframes[0].frame, 30);
  const json crop = {{"schema_version", 1}, {"lassos", {{{"frame", 0}, {"polygon", {{0, 0}, {100, 0}, {100, 100}, {0, 100}}}}}}};
  EXPECT_EQ(ParseCrop(crop, "crop.json", Context()).lassos[0].polygon.size(), 4u);
}

TEST(Annotations, InitNeedsFourSpreadPairs) {
  json three = GoodInit();
  three["pairs"].erase(3);
  EXPECT_NE(MessageOf([&] { ParseInit(three, "init.json", Context()); }).find("at least 4"), std::string::npos);
  json collinear = GoodInit();
  for (int i = 0; i < 4; ++i) collinear["pairs"][i]["pixel"] = {100 + 100 * i, 200 + 50 * i};
  EXPECT_NE(MessageOf([&] { ParseInit(collinear, "init.json", Context()); }).find("one line"), std::string::npos);
  json repeated = GoodInit();
  repeated["pairs"][2]["pixel"] = repeated["pairs"][1]["pixel"];
  EXPECT_NE(MessageOf([&] { ParseInit(repeated, "init.json", Context()); }).find("same point"), std::string::npos);
}

TEST(Annotations, MessagesNameTheFieldAndTheProblem) {
  json outside = GoodInit();
  outside["pairs"][2]["pixel"] = {1400, 20};
  const std::string m = MessageOf([&] { ParseInit(outside, "a/init.json", Context()); });
  EXPECT_NE(m.find("a/init.json"), std::string::npos) << m;
  EXPECT_NE(m.find("pairs[2].pixel"), std::string::npos) << m;
  EXPECT_NE(m.find("outside the 1280×720 image"), std::string::npos) << m;
  json not_key = GoodInit();
  not_key["frame"] = 7;
  EXPECT_NE(MessageOf([&] { ParseInit(not_key, "init.json", Context()); }).find("not a keyframe"), std::string::npos);
  json nan = GoodInit();
  nan["pairs"][0]["model_mm"][1] = "x";
  EXPECT_NE(MessageOf([&] { ParseInit(nan, "init.json", Context()); }).find("model_mm[1]"), std::string::npos);
  json version = GoodInit();
  version["schema_version"] = 2;
  EXPECT_NE(MessageOf([&] { ParseInit(version, "init.json", Context()); }).find("schema_version"), std::string::npos);
  json metres = GoodInit();
  metres["units"] = "m";
  EXPECT_NE(MessageOf([&] { ParseInit(metres, "init.json", Context()); }).find("millimetres"), std::string::npos);
}

TEST(Annotations, LassoMustBeASimpleLoopWithArea) {
  const json bow = {{"schema_version", 1}, {"lassos", {{{"frame", 0}, {"polygon", {{0, 0}, {100, 100}, {100, 0}, {0, 100}}}}}}};
  EXPECT_NE(MessageOf([&] { ParseCrop(bow, "crop.json", Context()); }).find("crosses itself"), std::string::npos);
  const json flat = {{"schema_version", 1}, {"lassos", {{{"frame", 0}, {"polygon", {{0, 0}, {500, 0}, {1000, 0.1}}}}}}};
  EXPECT_NE(MessageOf([&] { ParseCrop(flat, "crop.json", Context()); }).find("less than 100"), std::string::npos);
  const json stroke = {{"schema_version", 1}, {"keyframes", {{{"frame", 0}, {"strokes", {{{5, 5}}}}}}}};
  EXPECT_NE(MessageOf([&] { ParseContours(stroke, "contours.json", Context()); }).find("at least 2 points"), std::string::npos);
  EXPECT_FALSE(PolygonSelfIntersects({{0, 0}, {10, 0}, {10, 10}, {0, 10}}));
  EXPECT_TRUE(PolygonSelfIntersects({{0, 0}, {10, 10}, {10, 0}, {0, 10}}));
}

}  // namespace
}  // namespace resectar::io
