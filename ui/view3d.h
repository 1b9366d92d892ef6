// A 3D view of the workstation (issue 9): a QVTKOpenGLNativeWidget with 3D Slicer's mouse habits
// (left-drag rotates, right-drag or the wheel zooms, middle-drag or Shift+left-drag pans, `r`
// returns to the view the page set up; a double-click asks the page to maximise the view), the case's surfaces, FEM
// meshes, point clouds and camera frusta as layers, and the scanner frame's RAS/LPS axes.
// VTK stays behind this header (pimpl): pages include Qt only, which keeps the build fast.
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <QColor>
#include <QWidget>

namespace resectar::io {
struct PointCloud;
}

namespace resectar::ui {

namespace fs = std::filesystem;

class View3D : public QWidget {
 public:
  explicit View3D(QWidget* parent = nullptr);
  ~View3D() override;

  // Removes every layer (the axes stay).
  void Clear();
  // A surface (.vtp, .stl, .ply with faces): one colour, or a point-data array through a
  // blue–red colour map over [lo, hi] with a scalar bar titled `title`, with negative values
  // (no data) in grey. Throws base::Error naming the file when it cannot be read or is empty.
  void AddSurface(const fs::path& file, const QColor& colour, double opacity = 1.0, bool wireframe = false);
  void AddSurfaceScalars(const fs::path& file, const std::string& array, double lo, double hi, const std::string& title);
  // A tetrahedral mesh (.vtu): wireframe when `cell_array` is empty, else its cells coloured by
  // that cell-data array over [lo, hi] (a scalar bar titled `title`).
  void AddTetMesh(const fs::path& file, const std::string& cell_array, double lo, double hi, const std::string& title);
  // A point cloud (.ply), in its colours when it has them, else `colour`.
  void AddPointCloud(const fs::path& file, const QColor& colour, double point_size = 2.0);
  void AddPointCloud(const io::PointCloud& cloud, const QColor& colour, double point_size = 2.0);
  void AddPoints(const std::vector<Eigen::Vector3d>& points, const QColor& colour, double point_size = 2.0);
  // A camera frustum: the pinhole camera K (width × height) at `camera_from_world`, drawn to
  // `depth` world units.
  void AddFrustum(const Eigen::Isometry3d& camera_from_world, const Eigen::Matrix3d& K, int width, int height,
                  double depth, const QColor& colour);
  // The orientation axes labelled for the frame: "RAS" (+x Right, +y Anterior, +z Superior),
  // "LPS", or anything else (x, y, z).
  void SetAxes(const std::string& space);
  void ResetCamera();
  // Looks through a pinhole camera (K, height in pixels) at `camera_from_world`: what that keyframe
  // saw, the scene's clipping range reset. Like ResetCamera, it sets the view `r` returns to.
  void LookFrom(const Eigen::Isometry3d& camera_from_world, const Eigen::Matrix3d& K, int height);
  void Render();
  int layers() const;
  // The VTK camera's position (world units): for tests of the interaction.
  Eigen::Vector3d CameraPosition() const;
  // The last file's bounds diagonal (world units), 0 before any layer: for frustum sizes.
  double SceneDiagonal() const;

  // Called on a double-click (the page maximises or restores the view).
  std::function<void()> on_double_click;
  // Called on a left click that did not drag (≤ 3 px between press and release), with the
  // widget position: e.g. to pick a surface point.
  std::function<void(const QPoint&)> on_click;
  // The surface point under a widget position (the nearest surface cell hit, world units), or
  // none over the background.
  std::optional<Eigen::Vector3d> PickSurface(const QPoint& widget_position) const;
  // A numbered marker: a sphere of `radius` world units and its label beside it. Markers are
  // kept apart from the layers: ClearMarkers removes them only.
  void AddMarker(const Eigen::Vector3d& position, double radius, const QColor& colour, const std::string& label);
  void ClearMarkers();
  // The widget position a world point projects to (for tests).
  QPoint ProjectToWidget(const Eigen::Vector3d& world) const;

 protected:
  bool eventFilter(QObject* watched, QEvent* event) override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace resectar::ui
