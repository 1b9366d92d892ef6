#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "tests/test_util.h"

namespace resectar::io {
namespace {

using nlohmann::json;
using test::TempDir;

json Minimal() {
  return json::parse(R"({
    "schema_version": 1, "units": "mm", "name": "c",
    "preop": {"organ": "preop/organ.stl",
              "tumours": [{"name": "T1", "surface": "preop/t1.stl", "margin_mm": 4}]},
    "calibration": "calibration/camera.yml"})");
}

TEST(CaseManifest, RoundTripKeepsFieldsAndUnknownKeys) {
  TempDir dir;
  json j = Minimal();
  j["lab_notes"] = "kept";
  CaseManifest m = CaseManifest::FromJson(j, "case.json");
  EXPECT_EQ(m.organ, "preop/organ.stl");
  ASSERT_EQ(m.tumours.size(), 1u);
  EXPECT_DOUBLE_EQ(m.tumours[0].margin_mm, 4.0);
  SaveCase(dir.path(), m);
  const CaseManifest back = LoadCase(dir.path());
  EXPECT_EQ(back.ToJson(), m.ToJson());
  EXPECT_EQ(back.extra["lab_notes"], "kept");
  const auto missing = CheckCaseFiles(dir.path(), back);
  ASSERT_EQ(missing.size(), 3u);
  EXPECT_EQ(missing[0], "preop.organ: preop/organ.stl is missing");
}

TEST(CaseManifest, ErrorsNameTheField) {
  const std::vector<std::pair<std::function<void(json&)>, std::string>> cases = {
      {[](json& j) { j.erase("schema_version"); }, "field 'schema_version': missing"},
      {[](json& j) { j["schema_version"] = 7; }, "not supported"},
      {[](json& j) { j["schema_version"] = "1"; }, "field 'schema_version': must be an integer"},
      {[](json& j) { j["units"] = "m"; }, "field 'units'"},
      {[](json& j) { j["preop"]["organ"] = 3; }, "field 'preop.organ': must be a string"},
      {[](json& j) { j["preop"]["organ"] = "/etc/passwd"; }, "must be relative"},
      {[](json& j) { j["calibration"] = "../../secret.yml"; }, "outside the case folder"},
      {[](json& j) { j["preop"]["tumours"][0]["margin_mm"] = -1; },
       "field 'preop.tumours[0].margin_mm'"},
      {[](json& j) { j["preop"]["tumours"][0].erase("name"); }, "field 'preop.tumours[0].name'"},
      {[](json& j) { j["preop"].erase("organ"); }, "needs an organ surface"},
      {[](json& j) { j.erase("calibration"); }, "field 'calibration': missing"},
      {[](json& j) {
         j["preop"]["label_volume"] = {{"path", "l.nii"}, {"labels", {{"x", {{"role", "organ"}}}}}};
       },
       "label keys must be integers"},
  };
  for (const auto& [mutate, phrase] : cases) {
    json j = Minimal();
    mutate(j);
    try {
      CaseManifest::FromJson(j, "case.json");
      ADD_FAILURE() << phrase;
    } catch (const base::FormatError& e) {
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
      EXPECT_EQ(std::string(e.what()).rfind("case.json", 0), 0u) << e.what();
    }
  }
}

TEST(CaseManifest, InvalidJsonAndMissingFolder) {
  TempDir dir;
  EXPECT_THROW(LoadCase(dir / "nope"), base::IoError);
  EXPECT_THROW(LoadCase(dir.path()), base::IoError);
  test::WriteBytes(dir / "case.json", "{\"schema_version\": 1,");
  EXPECT_THROW(LoadCase(dir.path()), base::FormatError);
}

TEST(Describe, CaseListsMissingFiles) {
  TempDir dir;
  SaveCase(dir.path(), CaseManifest::FromJson(Minimal(), "case.json"));
  const Description d = Describe(dir.path());
  EXPECT_EQ(d.kind, "case");
  EXPECT_FALSE(d.ok());
  EXPECT_EQ(d.errors.size(), 3u);
  EXPECT_EQ(d.details["files"]["preop.organ"]["status"], "missing");
  EXPECT_EQ(d.details["stage_results"]["model"], "not yet");
}

}  // namespace
}  // namespace resectar::io
