// Tetrahedral meshes, calibrations, COLMAP models and video.
#include <cmath>
#include <cstring>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/calibration.h"
#include "core/io/colmap_model.h"
#include "core/io/ports.h"
#include "core/io/tet_mesh_io.h"
#include "core/io/video.h"
#include "tests/test_util.h"

namespace resectar::io {
namespace {

using test::TempDir;

TetMesh TwoTets() {
  TetMesh m;
  m.V.resize(5, 3);
  m.V << 0, 0, 0, 10, 0, 0, 0, 10, 0, 0, 0, 10, 10, 10, 10;
  m.T.resize(2, 4);
  m.T << 0, 1, 2, 3, 1, 2, 3, 4;
  m.point_data["displacement"] = Eigen::MatrixXd::Random(5, 3);
  m.cell_data["young_kpa"] = Eigen::MatrixXd::Constant(2, 1, 7.0);
  return m;
}

TEST(TetMeshIo, VtuRoundTripKeepsData) {
  TempDir dir;
  const TetMesh m = TwoTets();
  WriteTetMesh(dir / "fem.vtu", m);
  const TetMeshFile f = ReadTetMesh(dir / "fem.vtu");
  EXPECT_TRUE(f.mesh.V.isApprox(m.V));
  EXPECT_EQ(f.mesh.T, m.T);
  EXPECT_TRUE(f.mesh.point_data.at("displacement").isApprox(m.point_data.at("displacement")));
  EXPECT_DOUBLE_EQ(f.mesh.cell_data.at("young_kpa")(1, 0), 7.0);
  const Eigen::VectorXd vol = SignedVolumes(f.mesh);
  EXPECT_NEAR(vol[0], 1000.0 / 6.0, 1e-9);
}

TEST(TetMeshIo, GmshVersion2AsciiAndBinary) {
  const std::string ascii =
      "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n5\n1 0 0 0\n2 10 0 0\n3 0 10 0\n4 0 0 10\n"
      "9 10 10 10\n$EndNodes\n$Elements\n3\n1 2 2 7 1 1 2 3\n2 4 2 7 1 1 2 3 4\n"
      "3 4 2 8 1 2 3 4 9\n$EndElements\n";
  const TetMeshFile a = ParseGmsh(ascii, "a.msh");
  EXPECT_EQ(a.format, "msh-2-ascii");
  EXPECT_EQ(a.mesh.T.rows(), 2);
  EXPECT_EQ(a.num_ignored_cells, 1);  // the triangle
  EXPECT_EQ(a.mesh.T(1, 3), 4);       // node id 9 is the fifth node
  EXPECT_DOUBLE_EQ(a.mesh.cell_data.at("gmsh:physical")(1, 0), 8.0);

  std::string bin = "$MeshFormat\n2.2 1 8\n";
  auto put_i = [&](std::int32_t v) { bin.append(reinterpret_cast<const char*>(&v), 4); };
  auto put_d = [&](double v) { bin.append(reinterpret_cast<const char*>(&v), 8); };
  put_i(1);
  bin += "\n$EndMeshFormat\n$Nodes\n4\n";
  const double p[4][3] = {{0, 0, 0}, {10, 0, 0}, {0, 10, 0}, {0, 0, 10}};
  for (int i = 0; i < 4; ++i) {
    put_i(i + 1);
    for (double c : p[i]) put_d(c);
  }
  bin += "\n$EndNodes\n$Elements\n1\n";
  put_i(4);  // type: tet
  put_i(1);  // count
  put_i(2);  // tags
  put_i(1);  // id
  put_i(5);  // physical
  put_i(1);  // elementary
  for (int k = 1; k <= 4; ++k) put_i(k);
  bin += "\n$EndElements\n";
  const TetMeshFile b = ParseGmsh(bin, "b.msh");
  EXPECT_EQ(b.format, "msh-2-binary");
  ASSERT_EQ(b.mesh.T.rows(), 1);
  EXPECT_NEAR(SignedVolumes(b.mesh)[0], 1000.0 / 6.0, 1e-9);
}

TEST(TetMeshIo, MalformedGmsh) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n", "not supported"},
      {"$NOD\n3\n1 0 0 0\n", "truncated"},
      {"$NOD\n1\n1 0 0 nan\n$ENDNOD\n$ELM\n0\n$ENDELM\n", "non-finite"},
      {"$NOD\n1\n1 0 0 0\n$ENDNOD\n$ELM\n1\n1 4 1 1 4 1 2 3 4\n$ENDELM\n", "not defined"},
      {"$NOD\n999999999\n", "larger than the file"},
      {"hello\n", "not a Gmsh mesh"},
  };
  for (const auto& [text, phrase] : cases) {
    try {
      ParseGmsh(text, "bad.msh");
      ADD_FAILURE() << text;
    } catch (const base::FormatError& e) {
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
    }
  }
}

TEST(TetMeshIo, SofaLiverGmshVersion1) {
  RESECTAR_REQUIRE_SHARED(dir, "sofa-liver");
  const TetMeshFile f = ReadTetMesh(dir / "tetra" / "liver.msh");
  EXPECT_EQ(f.format, "msh-1");
  EXPECT_EQ(f.mesh.V.rows(), 181);
  EXPECT_EQ(f.mesh.T.rows(), 596);
  const Eigen::VectorXd vol = SignedVolumes(f.mesh);
  EXPECT_EQ((vol.array() <= 0).count(), 0);  // consistently oriented, none flat
  const TetMeshFile g = ReadTetMesh(dir / "tetra" / "liver2.msh");  // non-contiguous node ids
  EXPECT_GT(g.mesh.T.rows(), 0);
}

Calibration Stereo() {
  Calibration c;
  c.left.width = 1280;
  c.left.height = 720;
  c.left.K << 914.0, 0, 639.5, 0, 915.0, 359.5, 0, 0, 1;
  c.left.distortion.resize(5);
  c.left.distortion << -0.1, 0.02, 0.001, -0.002, 0.0;
  c.right = c.left;
  c.right->K(0, 2) = 641.0;
  StereoExtrinsics s;
  s.right_from_left_R = Eigen::AngleAxisd(0.01, Eigen::Vector3d::UnitY()).toRotationMatrix();
  s.right_from_left_t = {-5.0, 0.01, 0.02};
  c.stereo = s;
  return c;
}

TEST(Calibration, StereoRoundTripInYamlAndXml) {
  TempDir dir;
  for (const char* ext : {"yml", "xml"}) {
    const auto path = dir / (std::string("camera.") + ext);
    WriteCalibration(path, Stereo());
    const Calibration c = ReadCalibration(path);
    ASSERT_TRUE(c.is_stereo()) << ext;
    EXPECT_TRUE(c.left.K.isApprox(Stereo().left.K));
    EXPECT_TRUE(c.left.distortion.isApprox(Stereo().left.distortion));
    EXPECT_DOUBLE_EQ(c.right->cx(), 641.0);
    EXPECT_NEAR(c.stereo->baseline_mm(), 5.0, 1e-4);
    EXPECT_NEAR(c.left.HorizontalFov() * 180 / M_PI, 70.0, 0.1);
  }
}

TEST(Calibration, MalformedFilesNameTheField) {
  TempDir dir;
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"%YAML:1.0\nimage_width: 640\n", "'image_height'"},
      {"%YAML:1.0\nimage_width: 640\nimage_height: 480\n", "'camera_matrix'"},
      {"%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
       "  rows: 2\n  cols: 2\n  dt: d\n  data: [1, 0, 0, 1]\n",
       "3×3"},
      {"%YAML:1.0\nimage_width: -5\nimage_height: 480\n", "positive"},
      {"%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
       "  rows: 3\n  cols: 3\n  dt: d\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n"
       "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 3\n  dt: d\n"
       "  data: [0, 0, 0]\n",
       "4, 5, 8, 12 or 14"},
      {"this is : not : yaml : [", "FileStorage"},
      {"%YAML:1.0\nM1: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n",
       "calibrate --import"},
  };
  int n = 0;
  for (const auto& [text, phrase] : cases) {
    const auto path = dir / ("bad" + std::to_string(n++) + ".yml");
    test::WriteBytes(path, text);
    try {
      ReadCalibration(path);
      ADD_FAILURE() << text;
    } catch (const base::Error& e) {
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(path.filename().string()), std::string::npos);
    }
  }
}

ColmapModel SampleModel() {
  ColmapModel m;
  std::uint32_t id = 1;
  for (const char* model : {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV",
                            "OPENCV_FISHEYE", "FULL_OPENCV", "FOV", "SIMPLE_RADIAL_FISHEYE",
                            "RADIAL_FISHEYE", "THIN_PRISM_FISHEYE"}) {
    ColmapCamera c;
    c.id = id++;
    c.model = model;
    c.width = 1280;
    c.height = 720;
    c.params.assign(ColmapModelNumParams(model), 0.01);
    c.params[0] = 900.0;
    const auto [ix, iy] = ColmapPrincipalPointIndices(model);
    c.params[ix] = 639.5;
    c.params[iy] = 359.5;
    m.cameras[c.id] = c;
  }
  for (std::uint32_t i = 1; i <= 3; ++i) {
    ColmapImage im;
    im.id = i;
    im.camera_id = 2;
    im.name = "frame_" + std::to_string(100 * i) + ".png";
    im.camera_from_world_q = Eigen::Quaterniond(Eigen::AngleAxisd(0.1 * i, Eigen::Vector3d::UnitY()));
    im.camera_from_world_t = {0.1 * i, 0, 1};
    im.points2d = {{10.0, 20.0}, {30.5, 40.25}};
    im.point3d_ids = {7, -1};
    m.images[i] = im;
  }
  ColmapPoint3D p;
  p.id = 7;
  p.xyz = {0.1, 0.2, 3.0};
  p.rgb << 200, 100, 50;
  p.error = 0.4;
  p.track = {{1, 0}, {2, 0}, {3, 0}};
  m.points[7] = p;
  return m;
}

TEST(ColmapModel, TextAndBinaryRoundTripInOpenCvPixels) {
  for (bool binary : {false, true}) {
    TempDir dir;
    WriteColmapModel(dir.path(), SampleModel(), binary);
    const ColmapModel m = ReadColmapModel(dir.path());
    EXPECT_EQ(m.format, binary ? "binary" : "text");
    ASSERT_EQ(m.cameras.size(), 11u);
    EXPECT_EQ(m.cameras.at(11).model, "THIN_PRISM_FISHEYE");
    EXPECT_NEAR(m.cameras.at(2).params[2], 639.5, 1e-12);
    EXPECT_EQ(m.images.at(3).name, "frame_300.png");
    EXPECT_NEAR(m.images.at(2).points2d[1].x(), 30.5, 1e-12);
    EXPECT_EQ(m.images.at(2).point3d_ids[1], -1);
    EXPECT_TRUE(m.images.at(2).camera_from_world_q.isApprox(SampleModel().images.at(2).camera_from_world_q));
    EXPECT_EQ(m.points.at(7).track.size(), 3u);
    EXPECT_EQ(m.points.at(7).rgb[0], 200);
  }
}

TEST(ColmapModel, PixelCentresAreShiftedByHalfAPixel) {
  // COLMAP's (0.5, 0.5) is the centre of the top-left pixel, OpenCV's (0, 0).
  const std::string cams = "1 PINHOLE 640 480 500 500 320 240\n";
  ColmapModel m;
  ParseColmapCamerasText(cams, "cameras.txt", &m);
  EXPECT_DOUBLE_EQ(m.cameras.at(1).params[2], 319.5);
  EXPECT_DOUBLE_EQ(m.cameras.at(1).params[3], 239.5);
  ParseColmapImagesText("1 1 0 0 0 0 0 0 1 a.png\n0.5 0.5 -1\n", "images.txt", &m);
  EXPECT_DOUBLE_EQ(m.images.at(1).points2d[0].x(), 0.0);
}

TEST(ColmapModel, ImpossibleCountsAndBrokenReferences) {
  std::string bin(8, '\0');
  const std::uint64_t huge = 1ull << 60;
  std::memcpy(bin.data(), &huge, 8);
  ColmapModel m;
  try {
    ParseColmapPointsBinary(bin, "points3D.bin", &m);
    FAIL();
  } catch (const base::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("too short"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ParseColmapCamerasText("1 PINHOLE 640 480 500\n", "cameras.txt", &m),
               base::FormatError);
  EXPECT_THROW(ParseColmapCamerasText("1 NOT_A_MODEL 640 480 500\n", "cameras.txt", &m),
               base::FormatError);
  ColmapModel broken = SampleModel();
  broken.points.at(7).track.push_back({99, 0});
  EXPECT_THROW(ValidateColmapModel(broken, "model"), base::FormatError);
  broken = SampleModel();
  broken.images.at(1).camera_id = 42;
  EXPECT_THROW(ValidateColmapModel(broken, "model"), base::FormatError);
}

TEST(Video, OpensCountsSeeksAndReads) {
  TempDir dir;
  const auto path = dir / "clip.avi";
  {
    cv::VideoWriter w(path.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 25.0,
                      cv::Size(64, 48));
    ASSERT_TRUE(w.isOpened());
    for (int i = 0; i < 20; ++i) {
      cv::Mat frame(48, 64, CV_8UC3, cv::Scalar(0, 0, 0));
      cv::rectangle(frame, cv::Rect(i * 3, 10, 5, 5), cv::Scalar(255, 255, 255), cv::FILLED);
      w.write(frame);
    }
  }
  VideoReader r = VideoReader::OpenFile(path);
  EXPECT_EQ(r.info().width, 64);
  EXPECT_EQ(r.info().height, 48);
  EXPECT_EQ(r.info().frame_count, 20);
  EXPECT_NEAR(r.info().fps, 25.0, 1e-6);
  EXPECT_NEAR(r.info().duration_s(), 0.8, 1e-6);
  r.Seek(10);
  cv::Mat frame;
  ASSERT_TRUE(r.Read(&frame));
  // The white square of frame 10 starts at x = 30 (MJPG is lossy: look at its centre).
  EXPECT_GT(frame.at<cv::Vec3b>(12, 32)[0], 200);
  EXPECT_LT(frame.at<cv::Vec3b>(12, 20)[0], 50);
  EXPECT_EQ(r.position(), 11);
  EXPECT_THROW(r.Seek(20), base::InputError);
}

TEST(Video, UnreadableFilesGiveClearErrors) {
  TempDir dir;
  EXPECT_THROW(VideoReader::OpenFile(dir / "missing.mp4"), base::IoError);
  test::WriteBytes(dir / "garbage.mp4", std::string(4096, '\x42'));
  try {
    VideoReader::OpenFile(dir / "garbage.mp4");
    FAIL();
  } catch (const base::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("garbage.mp4"), std::string::npos);
  }
  test::WriteBytes(dir / "empty.avi", "");
  EXPECT_THROW(VideoReader::OpenFile(dir / "empty.avi"), base::FormatError);
}

TEST(Ports, ReadsPortsAndNamesWhatIsWrong) {
  const test::TempDir tmp;
  const auto write = [&](const std::string& text) {
    base::WriteFileAtomic(tmp / "ports.json", text);
    return tmp / "ports.json";
  };
  const PortsFile p = ReadPorts(write(R"({"frame": 3, "units": "mm", "ports": [
      {"name": "left", "position_mm": [-80, -90, 1]}, {"name": "right", "position_mm": [50, -130, 20]}]})"));
  EXPECT_EQ(p.frame, 3);
  ASSERT_EQ(p.ports.size(), 2u);
  EXPECT_EQ(p.ports[1].name, "right");
  EXPECT_DOUBLE_EQ(p.ports[1].position.y(), -130);
  const auto message = [&](const std::string& text) {
    try {
      ReadPorts(write(text));
    } catch (const base::Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(R"({"frame": 0, "units": "cm", "ports": [{"name": "a", "position_mm": [1, 2, 3]}]})").find("units"), std::string::npos);
  EXPECT_NE(message(R"({"frame": 0, "ports": []})").find("non-empty"), std::string::npos);
  EXPECT_NE(message(R"({"frame": 0, "ports": [{"name": "a", "position_mm": [1, 2, 3]}, {"name": "a", "position_mm": [4, 5, 6]}]})")
                .find("ports[1].name"), std::string::npos);
  EXPECT_NE(message(R"({"frame": 0, "ports": [{"name": "a", "position_mm": [1, 2]}]})").find("ports[0].position_mm"), std::string::npos);
  EXPECT_NE(message(R"({"ports": [{"name": "a", "position_mm": [1, 2, 3]}]})").find("frame"), std::string::npos);
  EXPECT_NE(message("{not json").find("invalid JSON"), std::string::npos);
  EXPECT_THROW(ReadPorts(tmp / "missing.json"), base::IoError);
}

}  // namespace
}  // namespace resectar::io
