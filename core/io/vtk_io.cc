#include "core/io/vtk_io.h"

#include <Eigen/Dense>
#include <vtkCallbackCommand.h>
#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkCellType.h>
#include <vtkDoubleArray.h>
#include <vtkFieldData.h>
#include <vtkIdList.h>
#include <vtkNew.h>
#include <vtkDataArray.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataReader.h>
#include <vtkSmartPointer.h>
#include <vtkStringArray.h>
#include <vtkUnstructuredGrid.h>
#include <vtkXMLPolyDataReader.h>
#include <vtkXMLPolyDataWriter.h>
#include <vtkXMLUnstructuredGridReader.h>
#include <vtkXMLUnstructuredGridWriter.h>

#include <vector>

#include "core/base/error.h"

namespace resectar::io {
namespace {

// Collects VTK error events of one algorithm so they become one FormatError.
class ErrorCollector {
 public:
  explicit ErrorCollector(vtkObject* object) {
    vtkObject::GlobalWarningDisplayOff();
    callback_->SetClientData(this);
    callback_->SetCallback([](vtkObject*, unsigned long, void* client, void* call) {
      auto* self = static_cast<ErrorCollector*>(client);
      std::string msg = call ? static_cast<const char*>(call) : "unknown VTK error";
      // VTK prefixes "ERROR: In file, line N\nclass (0x..): "; keep the last part.
      const auto pos = msg.rfind("): ");
      if (pos != std::string::npos) msg = msg.substr(pos + 3);
      while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
      if (self->first_.empty()) self->first_ = msg;
    });
    object->AddObserver(vtkCommand::ErrorEvent, callback_);
    object->AddObserver(vtkCommand::WarningEvent, callback_);
  }
  bool failed() const { return !first_.empty(); }
  const std::string& message() const { return first_; }

 private:
  vtkNew<vtkCallbackCommand> callback_;
  std::string first_;
};

Space SpaceFromFieldData(vtkFieldData* fd) {
  if (!fd) return Space::kUnknown;
  auto* a = vtkStringArray::SafeDownCast(fd->GetAbstractArray("SPACE"));
  if (!a || a->GetNumberOfValues() < 1) return Space::kUnknown;
  try {
    return ParseSpace(a->GetValue(0));
  } catch (const base::Error&) {
    return Space::kUnknown;
  }
}

Eigen::MatrixX3d PointsToEigen(vtkPoints* points, const std::string& source) {
  Eigen::MatrixX3d V(points ? points->GetNumberOfPoints() : 0, 3);
  for (Eigen::Index i = 0; i < V.rows(); ++i) {
    double p[3];
    points->GetPoint(i, p);
    V.row(i) << p[0], p[1], p[2];
    if (!V.row(i).allFinite()) {
      throw base::FormatError(source, "point " + std::to_string(i) +
                                          " has a non-finite coordinate (NaN or inf)");
    }
  }
  return V;
}

vtkSmartPointer<vtkPoints> EigenToPoints(const Eigen::MatrixX3d& V) {
  auto points = vtkSmartPointer<vtkPoints>::New();
  points->SetDataTypeToDouble();
  points->SetNumberOfPoints(V.rows());
  for (Eigen::Index i = 0; i < V.rows(); ++i) points->SetPoint(i, V(i, 0), V(i, 1), V(i, 2));
  return points;
}

Eigen::MatrixXd ArrayToEigen(vtkDataArray* a, const std::vector<vtkIdType>* rows) {
  const vtkIdType n = rows ? static_cast<vtkIdType>(rows->size()) : a->GetNumberOfTuples();
  Eigen::MatrixXd m(n, a->GetNumberOfComponents());
  for (vtkIdType i = 0; i < n; ++i) {
    const vtkIdType src = rows ? (*rows)[i] : i;
    for (int c = 0; c < a->GetNumberOfComponents(); ++c) m(i, c) = a->GetComponent(src, c);
  }
  return m;
}

vtkSmartPointer<vtkDoubleArray> EigenToArray(const std::string& name, const Eigen::MatrixXd& m) {
  auto a = vtkSmartPointer<vtkDoubleArray>::New();
  a->SetName(name.c_str());
  a->SetNumberOfComponents(static_cast<int>(m.cols()));
  a->SetNumberOfTuples(m.rows());
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    for (Eigen::Index c = 0; c < m.cols(); ++c) a->SetComponent(i, static_cast<int>(c), m(i, c));
  }
  return a;
}

}  // namespace

PolyMesh ParseVtkPolyData(std::string_view bytes, const std::string& source, bool xml) {
  if (bytes.empty()) throw base::FormatError(source, "file is empty");
  vtkSmartPointer<vtkPolyData> poly;
  std::string error;
  if (xml) {
    vtkNew<vtkXMLPolyDataReader> reader;
    ErrorCollector errors(reader);
    reader->ReadFromInputStringOn();
    reader->SetInputString(std::string(bytes));
    reader->Update();
    poly = reader->GetOutput();
    if (errors.failed()) error = errors.message();
  } else {
    vtkNew<vtkPolyDataReader> reader;
    ErrorCollector errors(reader);
    reader->ReadFromInputStringOn();
    reader->SetInputString(bytes.data(), static_cast<int>(bytes.size()));
    reader->Update();
    poly = reader->GetOutput();
    if (errors.failed()) error = errors.message();
  }
  if (!error.empty()) throw base::FormatError(source, "VTK could not read it: " + error);
  if (!poly || poly->GetNumberOfPoints() == 0) {
    throw base::FormatError(source, "contains no points (not a VTK PolyData surface?)");
  }
  PolyMesh out;
  out.space = SpaceFromFieldData(poly->GetFieldData());
  if (out.space == Space::kUnknown) {
    const std::string head(bytes.substr(0, std::min<std::size_t>(bytes.size(), 512)));
    const auto pos = head.find("SPACE=");
    if (pos != std::string::npos) {
      const std::string v = head.substr(pos + 6, 3);
      if (v == "RAS") out.space = Space::kRAS;
      if (v == "LPS") out.space = Space::kLPS;
    }
  }
  out.mesh.V = PointsToEigen(poly->GetPoints(), source);
  if (vtkPointData* pd = poly->GetPointData()) {
    for (int a = 0; a < pd->GetNumberOfArrays(); ++a) {
      vtkDataArray* array = pd->GetArray(a);  // null for non-numeric arrays
      if (!array || !array->GetName() || array->GetNumberOfTuples() != poly->GetNumberOfPoints()) continue;
      Eigen::MatrixXd m(array->GetNumberOfTuples(), array->GetNumberOfComponents());
      for (vtkIdType i = 0; i < array->GetNumberOfTuples(); ++i)
        for (int c = 0; c < array->GetNumberOfComponents(); ++c) m(i, c) = array->GetComponent(i, c);
      if (!m.allFinite()) throw base::FormatError(source, "has non-finite values", std::string("point data '") + array->GetName() + "'");
      out.point_data[array->GetName()] = std::move(m);
    }
  }
  std::vector<Eigen::Vector3i> tris;
  vtkCellArray* polys = poly->GetPolys();
  vtkNew<vtkIdList> ids;
  if (polys) {
    polys->InitTraversal();
    while (polys->GetNextCell(ids)) {
      const vtkIdType n = ids->GetNumberOfIds();
      if (n < 3) {
        ++out.num_ignored_cells;
        continue;
      }
      if (n > 3) ++out.num_split_polygons;
      for (vtkIdType k = 1; k + 1 < n; ++k) {
        tris.emplace_back(static_cast<int>(ids->GetId(0)), static_cast<int>(ids->GetId(k)),
                          static_cast<int>(ids->GetId(k + 1)));
      }
    }
  }
  out.num_ignored_cells += static_cast<int>(poly->GetNumberOfVerts() + poly->GetNumberOfLines() +
                                            poly->GetNumberOfStrips());
  out.mesh.F.resize(static_cast<Eigen::Index>(tris.size()), 3);
  for (std::size_t i = 0; i < tris.size(); ++i) out.mesh.F.row(i) = tris[i].transpose();
  return out;
}

std::string SerializeVtp(const geometry::TriMesh& mesh, Space space,
                         const std::map<std::string, Eigen::MatrixXd>* point_data) {
  vtkNew<vtkPolyData> poly;
  poly->SetPoints(EigenToPoints(mesh.V));
  vtkNew<vtkCellArray> cells;
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f) {
    const vtkIdType ids[3] = {mesh.F(f, 0), mesh.F(f, 1), mesh.F(f, 2)};
    cells->InsertNextCell(3, ids);
  }
  poly->SetPolys(cells);
  if (point_data) {
    for (const auto& [name, m] : *point_data) {
      if (m.rows() == mesh.V.rows()) poly->GetPointData()->AddArray(EigenToArray(name, m));
    }
  }
  if (space != Space::kUnknown) {
    vtkNew<vtkStringArray> s;
    s->SetName("SPACE");
    s->InsertNextValue(SpaceName(space));
    poly->GetFieldData()->AddArray(s);
  }
  vtkNew<vtkXMLPolyDataWriter> writer;
  ErrorCollector errors(writer);
  writer->SetInputData(poly);
  writer->WriteToOutputStringOn();
  writer->SetDataModeToBinary();
  writer->Write();
  if (errors.failed()) throw base::Error("VTK could not write a .vtp: " + errors.message());
  return writer->GetOutputString();
}

TetMeshFile ParseVtu(std::string_view bytes, const std::string& source) {
  if (bytes.empty()) throw base::FormatError(source, "file is empty");
  vtkNew<vtkXMLUnstructuredGridReader> reader;
  ErrorCollector errors(reader);
  reader->ReadFromInputStringOn();
  reader->SetInputString(std::string(bytes));
  reader->Update();
  if (errors.failed()) throw base::FormatError(source, "VTK could not read it: " + errors.message());
  vtkUnstructuredGrid* grid = reader->GetOutput();
  if (!grid || grid->GetNumberOfPoints() == 0) {
    throw base::FormatError(source, "contains no points (not a VTK unstructured grid?)");
  }
  TetMeshFile out;
  out.format = "vtu";
  out.mesh.V = PointsToEigen(grid->GetPoints(), source);
  std::vector<vtkIdType> tet_cells;
  for (vtkIdType c = 0; c < grid->GetNumberOfCells(); ++c) {
    if (grid->GetCellType(c) == VTK_TETRA) {
      tet_cells.push_back(c);
    } else {
      ++out.num_ignored_cells;
    }
  }
  out.mesh.T.resize(static_cast<Eigen::Index>(tet_cells.size()), 4);
  vtkNew<vtkIdList> ids;
  for (std::size_t t = 0; t < tet_cells.size(); ++t) {
    grid->GetCellPoints(tet_cells[t], ids);
    for (int k = 0; k < 4; ++k) out.mesh.T(t, k) = static_cast<int>(ids->GetId(k));
  }
  for (int a = 0; a < grid->GetPointData()->GetNumberOfArrays(); ++a) {
    vtkDataArray* arr = grid->GetPointData()->GetArray(a);
    if (arr && arr->GetName()) out.mesh.point_data[arr->GetName()] = ArrayToEigen(arr, nullptr);
  }
  for (int a = 0; a < grid->GetCellData()->GetNumberOfArrays(); ++a) {
    vtkDataArray* arr = grid->GetCellData()->GetArray(a);
    if (arr && arr->GetName()) out.mesh.cell_data[arr->GetName()] = ArrayToEigen(arr, &tet_cells);
  }
  return out;
}

std::string SerializeVtu(const TetMesh& mesh) {
  vtkNew<vtkUnstructuredGrid> grid;
  grid->SetPoints(EigenToPoints(mesh.V));
  grid->Allocate(mesh.T.rows());
  for (Eigen::Index t = 0; t < mesh.T.rows(); ++t) {
    const vtkIdType ids[4] = {mesh.T(t, 0), mesh.T(t, 1), mesh.T(t, 2), mesh.T(t, 3)};
    grid->InsertNextCell(VTK_TETRA, 4, ids);
  }
  for (const auto& [name, m] : mesh.point_data) {
    if (m.rows() == mesh.V.rows()) grid->GetPointData()->AddArray(EigenToArray(name, m));
  }
  for (const auto& [name, m] : mesh.cell_data) {
    if (m.rows() == mesh.T.rows()) grid->GetCellData()->AddArray(EigenToArray(name, m));
  }
  vtkNew<vtkXMLUnstructuredGridWriter> writer;
  ErrorCollector errors(writer);
  writer->SetInputData(grid);
  writer->WriteToOutputStringOn();
  writer->SetDataModeToBinary();
  writer->Write();
  if (errors.failed()) throw base::Error("VTK could not write a .vtu: " + errors.message());
  return writer->GetOutputString();
}

}  // namespace resectar::io
