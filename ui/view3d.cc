#include "ui/view3d.h"

#include <algorithm>
#include <cmath>

#include <QEvent>
#include <QMouseEvent>
#include <QVBoxLayout>
#include <QVTKOpenGLNativeWidget.h>
#include <vtkActor.h>
#include <vtkAxesActor.h>
#include <vtkBillboardTextActor3D.h>
#include <vtkCamera.h>
#include <vtkCellPicker.h>
#include <vtkCoordinate.h>
#include <vtkSphereSource.h>
#include <vtkCaptionActor2D.h>
#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkDataSetMapper.h>
#include <vtkGenericOpenGLRenderWindow.h>
#include <vtkInteractorStyleTrackballCamera.h>
#include <vtkLookupTable.h>
#include <vtkNew.h>
#include <vtkObjectFactory.h>
#include <vtkOrientationMarkerWidget.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataMapper.h>
#include <vtkProperty.h>
#include <vtkRenderWindowInteractor.h>
#include <vtkRenderer.h>
#include <vtkScalarBarActor.h>
#include <vtkSTLReader.h>
#include <vtkPLYReader.h>
#include <vtkSmartPointer.h>
#include <vtkTextProperty.h>
#include <vtkUnsignedCharArray.h>
#include <vtkUnstructuredGrid.h>
#include <vtkXMLPolyDataReader.h>
#include <vtkXMLUnstructuredGridReader.h>

#include "core/base/error.h"
#include "core/io/point_cloud.h"

namespace resectar::ui {

namespace {

// 3D Slicer's mouse habits on VTK's trackball camera, which already rotates on left-drag, pans on
// middle-drag and Shift+left-drag and zooms on right-drag and the wheel. Its keys are not
// Slicer's: `e`/`q` would end the application, `w`/`s`/`p`/`3` change every actor's
// representation — only `r` (reset the view) is kept.
class SlicerStyle : public vtkInteractorStyleTrackballCamera {
 public:
  static SlicerStyle* New();
  vtkTypeMacro(SlicerStyle, vtkInteractorStyleTrackballCamera);
  void OnChar() override {
    const char key = GetInteractor()->GetKeyCode();
    if ((key == 'r' || key == 'R') && reset) {
      reset();
      GetInteractor()->Render();
    }
  }
  std::function<void()> reset;  // back to the view the page set up (its home)
};
vtkStandardNewMacro(SlicerStyle);

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

void CheckReadable(const fs::path& file) {
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) throw base::IoError(file.string(), "no such file");
}

vtkSmartPointer<vtkPolyData> ReadSurface(const fs::path& file) {
  CheckReadable(file);
  const std::string ext = Lower(file.extension().string());
  vtkSmartPointer<vtkPolyData> out;
  if (ext == ".vtp") {
    vtkNew<vtkXMLPolyDataReader> r;
    r->SetFileName(file.c_str());
    r->Update();
    if (r->GetErrorCode() == 0) out = r->GetOutput();
  } else if (ext == ".stl") {
    vtkNew<vtkSTLReader> r;
    r->SetFileName(file.c_str());
    r->Update();
    out = r->GetOutput();
  } else if (ext == ".ply") {
    vtkNew<vtkPLYReader> r;
    r->SetFileName(file.c_str());
    r->Update();
    out = r->GetOutput();
  } else {
    throw base::InputError(file.string() + ": not a surface the 3D view reads (.vtp, .stl, .ply)");
  }
  if (!out || out->GetNumberOfPoints() == 0) throw base::FormatError(file.string(), "unreadable or empty surface");
  return out;
}

vtkSmartPointer<vtkLookupTable> BlueRed(double lo, double hi) {
  auto lut = vtkSmartPointer<vtkLookupTable>::New();
  lut->SetHueRange(0.667, 0.0);  // blue (low) to red (high)
  lut->SetTableRange(lo, hi);
  lut->SetBelowRangeColor(0.6, 0.6, 0.6, 1.0);  // "no data" (−1) in grey
  lut->UseBelowRangeColorOn();
  lut->Build();
  return lut;
}

}  // namespace

struct View3D::Impl {
  QVTKOpenGLNativeWidget* widget = nullptr;
  vtkNew<vtkGenericOpenGLRenderWindow> window;
  vtkNew<vtkRenderer> renderer;
  vtkNew<vtkAxesActor> axes;
  vtkNew<vtkOrientationMarkerWidget> marker;
  vtkSmartPointer<vtkScalarBarActor> bar;
  vtkNew<vtkCamera> home;  // the view set by ResetCamera/LookFrom, restored by `r`
  void SaveHome() { home->DeepCopy(renderer->GetActiveCamera()); }
  int layers = 0;
  double diagonal = 0.0;
  std::vector<vtkSmartPointer<vtkProp>> markers;
  QPoint pressed;

  void Added(vtkProp* prop, const double* bounds) {
    renderer->AddViewProp(prop);
    ++layers;
    if (bounds) {
      const double d = std::sqrt(std::pow(bounds[1] - bounds[0], 2) + std::pow(bounds[3] - bounds[2], 2) +
                                 std::pow(bounds[5] - bounds[4], 2));
      diagonal = std::max(diagonal, d);
    }
  }
  void ScalarBar(vtkLookupTable* lut, const std::string& title) {
    if (bar) renderer->RemoveViewProp(bar);
    bar = vtkSmartPointer<vtkScalarBarActor>::New();
    bar->SetLookupTable(lut);
    bar->SetTitle(title.c_str());
    bar->SetNumberOfLabels(5);
    bar->SetMaximumWidthInPixels(90);
    bar->SetPosition(0.88, 0.1);
    bar->SetHeight(0.8);
    renderer->AddViewProp(bar);
  }
};

View3D::View3D(QWidget* parent) : QWidget(parent), impl_(std::make_unique<Impl>()) {
  auto* layout = new QVBoxLayout(this);
  layout->setContentsMargins(0, 0, 0, 0);
  impl_->widget = new QVTKOpenGLNativeWidget(this);
  impl_->widget->setRenderWindow(impl_->window);
  impl_->window->AddRenderer(impl_->renderer);
  impl_->renderer->SetBackground(0.11, 0.13, 0.16);
  impl_->renderer->SetBackground2(0.28, 0.32, 0.38);
  impl_->renderer->GradientBackgroundOn();
  vtkNew<SlicerStyle> style;
  style->reset = [impl = impl_.get()] {
    impl->renderer->GetActiveCamera()->DeepCopy(impl->home);
    impl->renderer->ResetCameraClippingRange();
  };
  impl_->window->GetInteractor()->SetInteractorStyle(style);
  impl_->marker->SetOrientationMarker(impl_->axes);
  impl_->marker->SetInteractor(impl_->window->GetInteractor());
  impl_->marker->SetViewport(0.0, 0.0, 0.18, 0.25);
  impl_->marker->SetEnabled(1);
  impl_->marker->InteractiveOff();
  SetAxes("");
  // Double-clicks reach Qt before VTK's style, which grabs the mouse on press (a VTK observer
  // would miss them).
  impl_->widget->installEventFilter(this);
  layout->addWidget(impl_->widget);
}

View3D::~View3D() = default;

bool View3D::eventFilter(QObject* watched, QEvent* event) {
  if (watched == impl_->widget && event->type() == QEvent::MouseButtonDblClick &&
      static_cast<QMouseEvent*>(event)->button() == Qt::LeftButton) {
    if (on_double_click) on_double_click();
    return true;
  }
  if (watched == impl_->widget && (event->type() == QEvent::MouseButtonPress || event->type() == QEvent::MouseButtonRelease)) {
    const auto* m = static_cast<QMouseEvent*>(event);
    if (m->button() == Qt::LeftButton) {
      if (event->type() == QEvent::MouseButtonPress) {
        impl_->pressed = m->pos();
      } else if ((m->pos() - impl_->pressed).manhattanLength() <= 3 && on_click) {
        on_click(m->pos());  // not consumed: VTK's style ends its interaction as usual
      }
    }
  }
  return QWidget::eventFilter(watched, event);
}

std::optional<Eigen::Vector3d> View3D::PickSurface(const QPoint& p) const {
  // Qt's logical pixels, top-down; VTK's device pixels, bottom-up.
  const double ratio = impl_->widget->devicePixelRatioF();
  const int* size = impl_->window->GetSize();
  vtkNew<vtkCellPicker> picker;
  picker->SetTolerance(0.0005);
  // Markers are not pickable (AddMarker): they do not hide the surface under them.
  const int hit = picker->Pick(p.x() * ratio, size[1] - 1 - p.y() * ratio, 0.0, impl_->renderer);
  if (!hit || picker->GetCellId() < 0) return std::nullopt;
  const double* x = picker->GetPickPosition();
  return Eigen::Vector3d(x[0], x[1], x[2]);
}

QPoint View3D::ProjectToWidget(const Eigen::Vector3d& w) const {
  vtkNew<vtkCoordinate> c;
  c->SetCoordinateSystemToWorld();
  c->SetValue(w.x(), w.y(), w.z());
  const double* d = c->GetComputedDoubleDisplayValue(impl_->renderer);
  const double ratio = impl_->widget->devicePixelRatioF();
  const int* size = impl_->window->GetSize();
  return QPoint(static_cast<int>(std::lround(d[0] / ratio)), static_cast<int>(std::lround((size[1] - 1 - d[1]) / ratio)));
}

void View3D::AddMarker(const Eigen::Vector3d& position, double radius, const QColor& colour, const std::string& label) {
  vtkNew<vtkSphereSource> sphere;
  sphere->SetCenter(position.x(), position.y(), position.z());
  sphere->SetRadius(radius);
  sphere->SetThetaResolution(16);
  sphere->SetPhiResolution(12);
  vtkNew<vtkPolyDataMapper> mapper;
  mapper->SetInputConnection(sphere->GetOutputPort());
  auto actor = vtkSmartPointer<vtkActor>::New();
  actor->SetMapper(mapper);
  actor->GetProperty()->SetColor(colour.redF(), colour.greenF(), colour.blueF());
  actor->PickableOff();
  impl_->renderer->AddViewProp(actor);
  impl_->markers.push_back(actor);
  if (!label.empty()) {
    auto text = vtkSmartPointer<vtkBillboardTextActor3D>::New();
    text->SetInput(label.c_str());
    text->SetPosition(position.x() + radius, position.y() + radius, position.z() + radius);
    text->GetTextProperty()->SetFontSize(18);
    text->GetTextProperty()->SetColor(colour.redF(), colour.greenF(), colour.blueF());
    text->GetTextProperty()->BoldOn();
    text->PickableOff();
    impl_->renderer->AddViewProp(text);
    impl_->markers.push_back(text);
  }
}

void View3D::ClearMarkers() {
  for (const auto& m : impl_->markers) impl_->renderer->RemoveViewProp(m);
  impl_->markers.clear();
}

void View3D::Clear() {
  impl_->markers.clear();
  impl_->renderer->RemoveAllViewProps();
  impl_->bar = nullptr;
  impl_->layers = 0;
  impl_->diagonal = 0.0;
}

void View3D::AddSurface(const fs::path& file, const QColor& colour, double opacity, bool wireframe) {
  vtkSmartPointer<vtkPolyData> data = ReadSurface(file);
  data->GetPointData()->SetScalars(nullptr);  // one colour, whatever arrays the file has
  vtkNew<vtkPolyDataMapper> mapper;
  mapper->SetInputData(data);
  mapper->ScalarVisibilityOff();
  vtkNew<vtkActor> actor;
  actor->SetMapper(mapper);
  actor->GetProperty()->SetColor(colour.redF(), colour.greenF(), colour.blueF());
  actor->GetProperty()->SetOpacity(opacity);
  if (wireframe) actor->GetProperty()->SetRepresentationToWireframe();
  impl_->Added(actor, data->GetBounds());
}

void View3D::AddSurfaceScalars(const fs::path& file, const std::string& array, double lo, double hi,
                               const std::string& title) {
  vtkSmartPointer<vtkPolyData> data = ReadSurface(file);
  if (!data->GetPointData()->GetArray(array.c_str()))
    throw base::FormatError(file.string(), "has no point-data array '" + array + "'");
  vtkSmartPointer<vtkLookupTable> lut = BlueRed(lo, hi);
  vtkNew<vtkPolyDataMapper> mapper;
  mapper->SetInputData(data);
  mapper->SetScalarModeToUsePointFieldData();
  mapper->SelectColorArray(array.c_str());
  mapper->SetLookupTable(lut);
  mapper->SetScalarRange(lo, hi);
  mapper->UseLookupTableScalarRangeOn();
  mapper->ScalarVisibilityOn();
  vtkNew<vtkActor> actor;
  actor->SetMapper(mapper);
  impl_->Added(actor, data->GetBounds());
  impl_->ScalarBar(lut, title);
}

void View3D::AddTetMesh(const fs::path& file, const std::string& cell_array, double lo, double hi,
                        const std::string& title) {
  CheckReadable(file);
  vtkNew<vtkXMLUnstructuredGridReader> reader;
  reader->SetFileName(file.c_str());
  reader->Update();
  vtkUnstructuredGrid* grid = reader->GetOutput();
  if (reader->GetErrorCode() != 0 || !grid || grid->GetNumberOfCells() == 0)
    throw base::FormatError(file.string(), "unreadable or empty tetrahedral mesh");
  vtkNew<vtkDataSetMapper> mapper;
  mapper->SetInputData(grid);
  vtkNew<vtkActor> actor;
  actor->SetMapper(mapper);
  if (cell_array.empty()) {
    mapper->ScalarVisibilityOff();
    actor->GetProperty()->SetRepresentationToWireframe();
    actor->GetProperty()->SetColor(0.85, 0.85, 0.8);
    actor->GetProperty()->SetOpacity(0.5);
  } else {
    if (!grid->GetCellData()->GetArray(cell_array.c_str()))
      throw base::FormatError(file.string(), "has no cell-data array '" + cell_array + "'");
    vtkSmartPointer<vtkLookupTable> lut = BlueRed(lo, hi);
    mapper->SetScalarModeToUseCellFieldData();
    mapper->SelectColorArray(cell_array.c_str());
    mapper->SetLookupTable(lut);
    mapper->SetScalarRange(lo, hi);
    mapper->UseLookupTableScalarRangeOn();
    mapper->ScalarVisibilityOn();
    actor->GetProperty()->EdgeVisibilityOn();
    actor->GetProperty()->SetEdgeColor(0.2, 0.2, 0.2);
    impl_->ScalarBar(lut, title);
  }
  impl_->Added(actor, grid->GetBounds());
}

void View3D::AddPointCloud(const fs::path& file, const QColor& colour, double point_size) {
  AddPointCloud(io::ReadPointCloud(file), colour, point_size);  // our reader: its errors name the file
}

void View3D::AddPoints(const std::vector<Eigen::Vector3d>& xyz, const QColor& colour, double point_size) {
  io::PointCloud cloud;
  cloud.points.resize(static_cast<Eigen::Index>(xyz.size()), 3);
  for (std::size_t i = 0; i < xyz.size(); ++i) cloud.points.row(static_cast<Eigen::Index>(i)) = xyz[i].transpose();
  AddPointCloud(cloud, colour, point_size);
}

void View3D::AddPointCloud(const io::PointCloud& cloud, const QColor& colour, double point_size) {
  vtkNew<vtkPoints> points;
  vtkNew<vtkCellArray> verts;
  points->SetNumberOfPoints(cloud.size());
  for (int i = 0; i < cloud.size(); ++i) {
    points->SetPoint(i, cloud.points(i, 0), cloud.points(i, 1), cloud.points(i, 2));
    verts->InsertNextCell(1);
    verts->InsertCellPoint(i);
  }
  vtkNew<vtkPolyData> data;
  data->SetPoints(points);
  data->SetVerts(verts);
  vtkNew<vtkPolyDataMapper> mapper;
  mapper->SetInputData(data);
  vtkNew<vtkActor> actor;
  if (cloud.has_colors()) {
    vtkNew<vtkUnsignedCharArray> rgb;
    rgb->SetNumberOfComponents(3);
    rgb->SetNumberOfTuples(cloud.size());
    for (int i = 0; i < cloud.size(); ++i) {
      for (int c = 0; c < 3; ++c) rgb->SetValue(3 * i + c, cloud.colors(i, c));
    }
    data->GetPointData()->SetScalars(rgb);
    mapper->SetColorModeToDirectScalars();
  } else {
    mapper->ScalarVisibilityOff();
    actor->GetProperty()->SetColor(colour.redF(), colour.greenF(), colour.blueF());
  }
  actor->SetMapper(mapper);
  actor->GetProperty()->SetPointSize(static_cast<float>(point_size));
  impl_->Added(actor, data->GetBounds());
}

void View3D::AddFrustum(const Eigen::Isometry3d& camera_from_world, const Eigen::Matrix3d& K, int width, int height,
                        double depth, const QColor& colour) {
  const Eigen::Isometry3d world_from_camera = camera_from_world.inverse();
  const Eigen::Matrix3d Kinv = K.inverse();
  vtkNew<vtkPoints> points;
  const Eigen::Vector3d c = world_from_camera.translation();
  points->InsertNextPoint(c.data());
  const double corners[4][2] = {{0, 0}, {double(width), 0}, {double(width), double(height)}, {0, double(height)}};
  for (const auto& uv : corners) {
    const Eigen::Vector3d ray = Kinv * Eigen::Vector3d(uv[0], uv[1], 1.0);
    const Eigen::Vector3d p = world_from_camera * (ray * depth);
    points->InsertNextPoint(p.data());
  }
  vtkNew<vtkCellArray> lines;
  for (int i = 1; i <= 4; ++i) {
    const vtkIdType ray[2] = {0, i};
    lines->InsertNextCell(2, ray);
    const vtkIdType edge[2] = {i, i % 4 + 1};
    lines->InsertNextCell(2, edge);
  }
  vtkNew<vtkPolyData> data;
  data->SetPoints(points);
  data->SetLines(lines);
  vtkNew<vtkPolyDataMapper> mapper;
  mapper->SetInputData(data);
  vtkNew<vtkActor> actor;
  actor->SetMapper(mapper);
  actor->GetProperty()->SetColor(colour.redF(), colour.greenF(), colour.blueF());
  actor->GetProperty()->SetLineWidth(1.5f);
  impl_->Added(actor, nullptr);
}

void View3D::SetAxes(const std::string& space) {
  const char* labels[3] = {"x", "y", "z"};
  if (space == "RAS") {
    labels[0] = "R", labels[1] = "A", labels[2] = "S";
  } else if (space == "LPS") {
    labels[0] = "L", labels[1] = "P", labels[2] = "S";
  }
  impl_->axes->SetXAxisLabelText(labels[0]);
  impl_->axes->SetYAxisLabelText(labels[1]);
  impl_->axes->SetZAxisLabelText(labels[2]);
}

void View3D::ResetCamera() {
  impl_->renderer->ResetCamera();
  impl_->SaveHome();
}

void View3D::LookFrom(const Eigen::Isometry3d& camera_from_world, const Eigen::Matrix3d& K, int height) {
  const Eigen::Isometry3d world_from_camera = camera_from_world.inverse();
  const Eigen::Vector3d centre = world_from_camera.translation();
  const Eigen::Vector3d forward = world_from_camera.linear().col(2), down = world_from_camera.linear().col(1);
  const double distance = std::max(1e-6, impl_->diagonal);
  const Eigen::Vector3d focal = centre + forward * distance;
  vtkCamera* camera = impl_->renderer->GetActiveCamera();
  camera->SetPosition(centre.data());
  camera->SetFocalPoint(focal.data());
  camera->SetViewUp(-down.x(), -down.y(), -down.z());  // image y points down
  camera->SetViewAngle(2.0 * std::atan(0.5 * height / K(1, 1)) * 180.0 / M_PI);
  impl_->renderer->ResetCameraClippingRange();
  impl_->SaveHome();
}

void View3D::Render() { impl_->window->Render(); impl_->widget->update(); }

int View3D::layers() const { return impl_->layers; }

Eigen::Vector3d View3D::CameraPosition() const {
  double p[3];
  impl_->renderer->GetActiveCamera()->GetPosition(p);
  return {p[0], p[1], p[2]};
}

double View3D::SceneDiagonal() const { return impl_->diagonal; }

}  // namespace resectar::ui
