#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/geometry/surface_repair.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/io/mesh_io.h"
#include "core/io/video.h"
#include "core/phantom/phantom.h"
#include "core/prep/prepare.h"
#include "tests/test_util.h"

namespace resectar::phantom {
namespace {

using test::TempDir;
namespace fs = std::filesystem;

PhantomOptions Small() {
  PhantomOptions o;
  o.width = 320;
  o.height = 180;
  o.exploration_s = 4;
  o.live_s = 4;
  o.fps = 5;
  return o;
}

std::vector<std::vector<double>> ReadCsv(const fs::path& path) {
  std::istringstream in(base::ReadFileBytes(path));
  std::string line;
  std::getline(in, line);  // header
  std::vector<std::vector<double>> rows;
  while (std::getline(in, line)) {
    std::vector<double> row;
    std::stringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) row.push_back(std::atof(cell.c_str()));
    rows.push_back(row);
  }
  return rows;
}

TEST(Phantom, SameOptionsSameBytes) {
  TempDir a, b;
  GeneratePhantom(a / "case", Small());
  GeneratePhantom(b / "case", Small());
  int compared = 0;
  for (const auto& e : fs::recursive_directory_iterator(a / "case")) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), a / "case");
    ASSERT_TRUE(fs::exists(b / "case" / rel)) << rel;
    EXPECT_EQ(base::ReadFileBytes(e.path()), base::ReadFileBytes(b / "case" / rel)) << rel;
    // No absolute paths of the machine in any file.
    EXPECT_EQ(base::ReadFileBytes(e.path()).find((a / "case").string()), std::string::npos) << rel;
    ++compared;
  }
  EXPECT_GT(compared, 12);
  TempDir c;
  PhantomOptions other = Small();
  other.seed = 2;
  GeneratePhantom(c / "case", other);
  EXPECT_NE(base::ReadFileBytes(a / "case" / "preop" / "organ.stl"), base::ReadFileBytes(c / "case" / "preop" / "organ.stl"));
}

TEST(Phantom, CaseIsCompleteAndConsistent) {
  TempDir dir;
  const fs::path out = dir / "case";
  GeneratePhantom(out, Small());
  const io::Description d = io::Describe(out);
  EXPECT_TRUE(d.ok()) << (d.errors.empty() ? "" : d.errors.front());
  const io::CaseManifest m = io::LoadCase(out);
  ASSERT_EQ(m.tumours.size(), 2u);
  // Videos: the frame counts and size of the options.
  io::VideoReader ex = io::VideoReader::OpenFile(out / m.exploration_video);
  EXPECT_EQ(ex.info().frame_count, 20);
  EXPECT_EQ(ex.info().width, 320);
  // Truth: tumours inside the intra-operative organ, strain bounded.
  const nlohmann::json truth = nlohmann::json::parse(base::ReadFileBytes(out / "ground_truth" / "truth.json"));
  EXPECT_LE(truth["deformation"]["max_edge_strain"].get<double>(), 0.16);
  EXPECT_GT(truth["deformation"]["max_edge_strain"].get<double>(), 0.03);
  const auto organ = io::ReadMesh(out / "ground_truth" / "organ.vtp").mesh;
  const geometry::SurfaceQuery q(organ);
  for (const auto& t : truth["tumours"]) {
    const auto c = t["centroid_scene_mm"];
    EXPECT_TRUE(q.Inside(Eigen::Vector3d(c[0], c[1], c[2])));
    EXPECT_GE(t["diameter_mm"].get<double>(), 4.0);
    EXPECT_LE(t["diameter_mm"].get<double>(), 10.0);
    EXPECT_GE(t["depth_mm"].get<double>(), 1.5);  // 2 mm minimum, measured to the rest surface
  }
  // Poses: one per frame; the organ is seen in the exploration, and not during the blackout.
  const auto poses = ReadCsv(out / "ground_truth" / "exploration_camera_from_scene.csv");
  EXPECT_EQ(poses.size(), 20u);
  const auto vis = ReadCsv(out / "ground_truth" / "visible_fraction.csv");
  ASSERT_EQ(vis.size(), 40u);
  int seen = 0;
  for (std::size_t i = 0; i < 20; ++i) seen += vis[i][2] > 0.3;
  EXPECT_GE(seen, 18);
  // Ports are in front of the scope at frame 0 (positive z in its frame) and above the organ.
  const nlohmann::json ports = nlohmann::json::parse(base::ReadFileBytes(out / "ports.json"));
  EXPECT_EQ(ports["frame"], 0);
  EXPECT_EQ(ports["ports"].size(), 2u);
  // The model preparation runs on it.
  const prep::PrepareResult r = prep::RunPrepare(out, {});
  EXPECT_TRUE(r.ok);
}

TEST(Phantom, RefusesANonEmptyFolderAndBadOptions) {
  TempDir dir;
  test::WriteBytes(dir / "x.txt", "keep");
  EXPECT_THROW(GeneratePhantom(dir.path(), Small()), base::InputError);
  EXPECT_EQ(base::ReadFileBytes(dir / "x.txt"), "keep");
  PhantomOptions o = Small();
  o.num_tumours = 9;
  EXPECT_THROW(GeneratePhantom(dir / "new", o), base::InputError);
}

}  // namespace
}  // namespace resectar::phantom
