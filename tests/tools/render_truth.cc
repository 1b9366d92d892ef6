// Renders a FEM phantom's truth deformation for looking at (issue 11: "colour by displacement
// magnitude"): the intra-operative organ of ground_truth/organ.vtp, each vertex coloured by the
// length of its displacement from the rest shape (phantom_fem.json, same vertex order), seen
// from above and from the side, with a colour bar. Not a test; run under xvfb-run.
//
//   resectar_render_truth CASE OUT.png
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>
#include <vtkActor.h>
#include <vtkCamera.h>
#include <vtkDoubleArray.h>
#include <vtkLookupTable.h>
#include <vtkNew.h>
#include <vtkPNGWriter.h>
#include <vtkPointData.h>
#include <vtkPolyData.h>
#include <vtkPolyDataMapper.h>
#include <vtkPolyDataNormals.h>
#include <vtkRenderWindow.h>
#include <vtkRenderer.h>
#include <vtkScalarBarActor.h>
#include <vtkTextProperty.h>
#include <vtkWindowToImageFilter.h>
#include <vtkXMLPolyDataReader.h>

#include "core/base/file_util.h"

namespace fs = std::filesystem;

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s CASE OUT.png\n", argv[0]);
    return 2;
  }
  const fs::path dir = argv[1];
  const auto fem = nlohmann::json::parse(resectar::base::ReadFileBytes(dir / "phantom_fem.json"));
  vtkNew<vtkXMLPolyDataReader> reader;
  reader->SetFileName((dir / "ground_truth" / "organ.vtp").c_str());
  reader->Update();
  vtkPolyData* organ = reader->GetOutput();
  const auto& u = fem.at("organ_displacement_mm");
  if (static_cast<std::size_t>(3 * organ->GetNumberOfPoints()) != u.size()) {
    std::fprintf(stderr, "%s: %lld points, phantom_fem.json has %zu values\n", argv[1],
                 static_cast<long long>(organ->GetNumberOfPoints()), u.size());
    return 1;
  }
  vtkNew<vtkDoubleArray> magnitude;
  magnitude->SetName("displacement_mm");
  double top = 0.0;
  for (vtkIdType i = 0; i < organ->GetNumberOfPoints(); ++i) {
    const double m = std::hypot(u[3 * i].get<double>(), u[3 * i + 1].get<double>(), u[3 * i + 2].get<double>());
    magnitude->InsertNextValue(m);
    top = std::max(top, m);
  }
  organ->GetPointData()->SetScalars(magnitude);
  vtkNew<vtkPolyDataNormals> normals;
  normals->SetInputData(organ);
  vtkNew<vtkLookupTable> lut;
  lut->SetHueRange(0.667, 0.0);
  lut->SetTableRange(0.0, top);
  lut->Build();
  vtkNew<vtkRenderWindow> window;
  window->SetOffScreenRendering(1);
  window->SetSize(1600, 700);
  const double views[2][4] = {{0.0, 0.0, 0.5, 1.0}, {0.5, 0.0, 1.0, 1.0}};
  for (int v = 0; v < 2; ++v) {
    vtkNew<vtkPolyDataMapper> mapper;
    mapper->SetInputConnection(normals->GetOutputPort());
    mapper->SetLookupTable(lut);
    mapper->SetScalarRange(0.0, top);
    vtkNew<vtkActor> actor;
    actor->SetMapper(mapper);
    vtkNew<vtkRenderer> renderer;
    renderer->SetViewport(views[v]);
    renderer->SetBackground(0.12, 0.12, 0.14);
    renderer->AddActor(actor);
    renderer->ResetCamera();
    vtkCamera* camera = renderer->GetActiveCamera();
    if (v == 0) {
      camera->SetViewUp(0, 1, 0);  // from above (the scene's z is up)
    } else {
      camera->Elevation(-60);  // obliquely from the side
    }
    renderer->ResetCamera();
    camera->Zoom(1.3);
    if (v == 1) {
      vtkNew<vtkScalarBarActor> bar;
      bar->SetLookupTable(lut);
      bar->SetTitle("|u| mm");
      bar->SetNumberOfLabels(5);
      bar->SetWidth(0.12);
      renderer->AddActor2D(bar);
    }
    window->AddRenderer(renderer);
  }
  window->Render();
  vtkNew<vtkWindowToImageFilter> grab;
  grab->SetInput(window);
  vtkNew<vtkPNGWriter> writer;
  writer->SetFileName(argv[2]);
  writer->SetInputConnection(grab->GetOutputPort());
  writer->Write();
  std::printf("%s: max |u| %.2f mm\n", argv[2], top);
  return 0;
}
