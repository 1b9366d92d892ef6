// Writes one small valid file of every format `resectar info` reads, with the project's own
// writers, for tests/app/cli_test.sh. usage: resectar_make_test_files OUT_DIR
#include <iostream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/geometry/shapes.h"
#include "core/io/calibration.h"
#include "core/io/colmap_model.h"
#include "core/io/label_volume.h"
#include "core/io/mesh_io.h"
#include "core/io/point_cloud.h"
#include "core/io/tet_mesh_io.h"
#include "core/phantom/stereo_scene.h"

int main(int argc, char** argv) {
  using namespace resectar;
  if (argc != 2) {
    std::cerr << "usage: resectar_make_test_files OUT_DIR\n";
    return 2;
  }
  const std::filesystem::path out = argv[1];
  try {
    const auto sphere = geometry::MakeIcosphere(2, 30.0);
    for (const char* ext : {"stl", "ply", "obj", "vtp"}) {
      io::WriteMesh(out / (std::string("mesh.") + ext), sphere, io::Space::kRAS);
    }
    io::PointCloud cloud;
    cloud.points = sphere.V;
    cloud.normals = sphere.V.rowwise().normalized();
    io::WritePointCloud(out / "cloud.ply", cloud);
    io::LabelVolume v;
    v.size = {8, 6, 4};
    v.spacing = {0.7, 0.7, 2.5};
    v.space = io::Space::kRAS;
    v.labels.assign(v.num_voxels(), 0);
    for (std::size_t i = 0; i < v.labels.size() / 2; ++i) v.labels[i] = 1;
    v.labels[3] = 2;
    for (const char* ext : {"nii", "nii.gz", "nrrd", "mha"}) {
      io::WriteLabelVolume(out / (std::string("labels.") + ext), v);
    }
    io::TetMesh tets;
    tets.V.resize(4, 3);
    tets.V << 0, 0, 0, 10, 0, 0, 0, 10, 0, 0, 0, 10;
    tets.T.resize(1, 4);
    tets.T << 0, 1, 2, 3;
    io::WriteTetMesh(out / "fem.vtu", tets);
    // Stretched by 10 % along x: E11 = 0.105, an energy known in closed form.
    io::TetMesh stretched = tets;
    stretched.V.col(0) *= 1.1;
    io::WriteTetMesh(out / "fem_stretched.vtu", stretched);
    // Material as cell data (uterus-like): overrides the command's flags.
    io::TetMesh with_material = tets;
    with_material.cell_data["young_modulus"] = Eigen::MatrixXd::Constant(1, 1, 96.0);
    with_material.cell_data["poisson_ratio"] = Eigen::MatrixXd::Constant(1, 1, 0.45);
    io::WriteTetMesh(out / "fem_material.vtu", with_material);
    io::Calibration c;
    c.left.width = 640;
    c.left.height = 480;
    c.left.K << 500, 0, 319.5, 0, 500, 239.5, 0, 0, 1;
    c.left.distortion = Eigen::VectorXd::Zero(5);
    io::WriteCalibration(out / "camera.yml", c);
    c.right = c.left;
    c.stereo = io::StereoExtrinsics();
    c.stereo->right_from_left_t = {-5, 0, 0};
    io::WriteCalibration(out / "stereo.xml", c);
    // A rendered stereo pair of tissue with its calibration, for `resectar stereo`.
    {
      phantom::StereoSceneOptions so;
      so.width = 320;
      so.height = 180;
      so.fx = 280;
      const phantom::StereoScene scene = phantom::RenderStereoScene(so);
      cv::imwrite((out / "stereo_left.png").string(), scene.left);
      cv::imwrite((out / "stereo_right.png").string(), scene.right);
      io::WriteCalibration(out / "stereo_scene.yml", scene.calibration);
      cv::Mat mask = cv::Mat::zeros(scene.left.size(), CV_8U);
      cv::circle(mask, cv::Point(160, 90), 60, cv::Scalar(255), cv::FILLED);
      cv::imwrite((out / "stereo_mask.png").string(), mask);
      cv::imwrite((out / "stereo_mask_small.png").string(), cv::Mat::zeros(90, 160, CV_8U));
    }
    io::ColmapModel m;
    io::ColmapCamera cam{1, "PINHOLE", 640, 480, {500, 500, 319.5, 239.5}};
    m.cameras[1] = cam;
    io::ColmapImage im;
    im.id = 1;
    im.camera_id = 1;
    im.name = "k.png";
    im.points2d = {{10, 10}};
    im.point3d_ids = {1};
    m.images[1] = im;
    io::ColmapPoint3D p;
    p.id = 1;
    p.xyz = {0, 0, 5};
    p.error = 0.5;
    p.track = {{1, 0}};
    m.points[1] = p;
    io::WriteColmapModel(out / "colmap_txt", m, false);
    io::WriteColmapModel(out / "colmap_bin", m, true);
    cv::VideoWriter w((out / "clip.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30,
                      cv::Size(64, 48));
    for (int i = 0; i < 10; ++i) w.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar(i * 20, 0, 0)));
    base::WriteFileAtomic(out / "mesh.vtk",
                          "# vtk DataFile Version 3.0\nSPACE=LPS\nASCII\nDATASET POLYDATA\n"
                          "POINTS 4 float\n0 0 0 10 0 0 0 10 0 0 0 10\n"
                          "POLYGONS 4 16\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n");
    base::WriteFileAtomic(out / "mesh_ascii.stl",
                          "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
                          "vertex 0 1 0\nendloop\nendfacet\nendsolid t\n");
    base::WriteFileAtomic(out / "fem.msh",
                          "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n4\n1 0 0 0\n2 10 0 0\n"
                          "3 0 10 0\n4 0 0 10\n$EndNodes\n$Elements\n1\n1 4 2 1 1 1 2 3 4\n"
                          "$EndElements\n");
  } catch (const base::Error& e) {
    std::cerr << e.what() << std::endl;
    return 1;
  }
  return 0;
}
