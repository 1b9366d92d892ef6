#include "core/geometry/surface_ops.h"

#include <vtkCellArray.h>
#include <vtkCleanPolyData.h>
#include <vtkDoubleArray.h>
#include <vtkFlyingEdges3D.h>
#include <vtkIdList.h>
#include <vtkImageData.h>
#include <vtkNew.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkQuadricDecimation.h>
#include <vtkTriangleFilter.h>
#include <vtkWindowedSincPolyDataFilter.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "core/base/error.h"
#include "core/geometry/surface_repair.h"

namespace resectar::geometry {

namespace {

TriMesh FromPolyData(vtkPolyData* poly) {
  TriMesh m;
  m.V.resize(poly->GetNumberOfPoints(), 3);
  for (vtkIdType i = 0; i < poly->GetNumberOfPoints(); ++i) {
    double p[3];
    poly->GetPoint(i, p);
    m.V.row(i) << p[0], p[1], p[2];
  }
  std::vector<Eigen::Vector3i> tris;
  vtkCellArray* polys = poly->GetPolys();
  vtkNew<vtkIdList> ids;
  polys->InitTraversal();
  while (polys->GetNextCell(ids)) {
    if (ids->GetNumberOfIds() == 3) {
      tris.emplace_back(static_cast<int>(ids->GetId(0)), static_cast<int>(ids->GetId(1)),
                        static_cast<int>(ids->GetId(2)));
    }
  }
  m.F.resize(static_cast<Eigen::Index>(tris.size()), 3);
  for (std::size_t f = 0; f < tris.size(); ++f) m.F.row(f) = tris[f].transpose();
  return m;
}

// Iso-surface of a scalar grid (x fastest) at `level`, with optional smoothing/decimation.
vtkSmartPointer<vtkPolyData> IsoSurface(const std::vector<float>& values, const Eigen::Vector3i& dims,
                                        const Eigen::Vector3d& origin, double spacing, double level) {
  vtkNew<vtkImageData> image;
  image->SetDimensions(dims.x(), dims.y(), dims.z());
  image->SetOrigin(origin.x(), origin.y(), origin.z());
  image->SetSpacing(spacing, spacing, spacing);
  image->AllocateScalars(VTK_FLOAT, 1);
  float* data = static_cast<float*>(image->GetScalarPointer());
  std::copy(values.begin(), values.end(), data);
  vtkNew<vtkFlyingEdges3D> iso;
  iso->SetInputData(image);
  iso->SetValue(0, level);
  iso->ComputeNormalsOff();
  iso->ComputeGradientsOff();
  iso->ComputeScalarsOff();
  vtkNew<vtkCleanPolyData> clean;  // merges coincident points so the mesh is connected
  clean->SetInputConnection(iso->GetOutputPort());
  clean->Update();
  vtkSmartPointer<vtkPolyData> out = clean->GetOutput();
  return out;
}

}  // namespace

TriMesh SurfaceFromLabels(const std::vector<std::int32_t>& voxels, const Eigen::Vector3i& size,
                          const std::vector<std::int32_t>& labels,
                          const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& world_from_index,
                          const LabelSurfaceOptions& options) {
  // A one-voxel border of background so that structures touching the volume's edge close.
  const Eigen::Vector3i dims = size.array() + 2;
  std::vector<float> mask(static_cast<std::size_t>(dims.x()) * dims.y() * dims.z(), 0.0f);
  std::size_t count = 0;
  for (int k = 0; k < size.z(); ++k)
    for (int j = 0; j < size.y(); ++j)
      for (int i = 0; i < size.x(); ++i) {
        const std::int32_t v = voxels[i + static_cast<std::size_t>(size.x()) * (j + static_cast<std::size_t>(size.y()) * k)];
        if (std::find(labels.begin(), labels.end(), v) != labels.end()) {
          mask[(i + 1) + static_cast<std::size_t>(dims.x()) * ((j + 1) + static_cast<std::size_t>(dims.y()) * (k + 1))] = 1.0f;
          ++count;
        }
      }
  if (count == 0) throw base::InputError("no voxel carries the requested label(s)");
  vtkSmartPointer<vtkPolyData> poly = IsoSurface(mask, dims, Eigen::Vector3d::Constant(-1.0), 1.0, 0.5);
  if (options.smoothing_iterations > 0) {
    vtkNew<vtkWindowedSincPolyDataFilter> smooth;  // Taubin-style: does not shrink the volume
    smooth->SetInputData(poly);
    smooth->SetNumberOfIterations(options.smoothing_iterations);
    smooth->SetPassBand(options.smoothing_passband);
    smooth->BoundarySmoothingOff();
    smooth->FeatureEdgeSmoothingOff();
    smooth->NonManifoldSmoothingOn();
    smooth->NormalizeCoordinatesOn();
    smooth->Update();
    poly = smooth->GetOutput();
  }
  if (options.target_triangles > 0 && poly->GetNumberOfPolys() > options.target_triangles) {
    vtkNew<vtkQuadricDecimation> decimate;
    decimate->SetInputData(poly);
    decimate->SetTargetReduction(1.0 - static_cast<double>(options.target_triangles) /
                                           static_cast<double>(poly->GetNumberOfPolys()));
    decimate->VolumePreservationOn();
    decimate->Update();
    poly = decimate->GetOutput();
  }
  TriMesh m = FromPolyData(poly);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    m.V.row(i) = world_from_index(m.V.row(i).transpose()).transpose();
  }
  return m;
}

TriMesh DecimateSurface(const TriMesh& mesh, int target_triangles) {
  if (target_triangles <= 0 || mesh.num_faces() <= target_triangles) return mesh;
  vtkNew<vtkPolyData> poly;
  vtkNew<vtkPoints> points;
  points->SetDataTypeToDouble();
  for (Eigen::Index i = 0; i < mesh.V.rows(); ++i) points->InsertNextPoint(mesh.V(i, 0), mesh.V(i, 1), mesh.V(i, 2));
  vtkNew<vtkCellArray> cells;
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f) {
    const vtkIdType ids[3] = {mesh.F(f, 0), mesh.F(f, 1), mesh.F(f, 2)};
    cells->InsertNextCell(3, ids);
  }
  poly->SetPoints(points);
  poly->SetPolys(cells);
  vtkNew<vtkQuadricDecimation> decimate;
  decimate->SetInputData(poly);
  decimate->SetTargetReduction(1.0 - static_cast<double>(target_triangles) / mesh.num_faces());
  decimate->VolumePreservationOn();
  decimate->Update();
  return FromPolyData(decimate->GetOutput());
}

TriMesh OffsetSurface(const TriMesh& closed, double w, double voxel) {
  if (!(w > 0.0) || !std::isfinite(w)) throw base::InputError("margin width must be positive");
  const Eigen::Vector3d lo = closed.V.colwise().minCoeff().transpose();
  const Eigen::Vector3d hi = closed.V.colwise().maxCoeff().transpose();
  if (voxel <= 0.0) voxel = w / 8.0;
  constexpr double kMaxSamples = 2.5e6;
  auto samples = [&](double h) {
    const Eigen::Vector3d n = ((hi - lo).array() + 2 * w + 4 * h) / h;
    return n.prod();
  };
  while (samples(voxel) > kMaxSamples) voxel *= 1.25;
  const Eigen::Vector3d origin = lo.array() - w - 2 * voxel;
  Eigen::Vector3i dims;
  for (int a = 0; a < 3; ++a) dims[a] = static_cast<int>(std::ceil((hi[a] - lo[a] + 2 * w + 4 * voxel) / voxel)) + 1;
  const SurfaceQuery query(closed);
  // Exact distances are needed only near the level set: a coarse pass (every 4th sample) bounds
  // the rest, since distance is 1-Lipschitz. A fine sample p whose nearest coarse node c has
  // |d(c) − w| > |p − c| + 2·voxel is more than a voxel from the level set, and so are the
  // grid edges at p: its value is taken from c (same side), not computed.
  constexpr int kCoarse = 4;
  const Eigen::Vector3i cdims = (dims.array() + kCoarse - 1) / kCoarse + 1;
  std::vector<float> coarse(static_cast<std::size_t>(cdims.prod()));
  for (int k = 0; k < cdims.z(); ++k)
    for (int j = 0; j < cdims.y(); ++j)
      for (int i = 0; i < cdims.x(); ++i) {
        coarse[i + static_cast<std::size_t>(cdims.x()) * (j + static_cast<std::size_t>(cdims.y()) * k)] =
            static_cast<float>(query.Distance(origin + voxel * kCoarse * Eigen::Vector3d(i, j, k)));
      }
  std::vector<float> sdf(static_cast<std::size_t>(dims.x()) * dims.y() * dims.z());
  for (int k = 0; k < dims.z(); ++k)
    for (int j = 0; j < dims.y(); ++j) {
      // Inside/outside of the whole row by the parity of the surface crossings before x.
      const double y = origin.y() + voxel * j, z = origin.z() + voxel * k;
      const std::vector<double> crossings = query.CrossingsAlongX(y, z);
      std::size_t before = 0;
      const int cj = (j + kCoarse / 2) / kCoarse, ck = (k + kCoarse / 2) / kCoarse;
      for (int i = 0; i < dims.x(); ++i) {
        const Eigen::Vector3d p = origin + voxel * Eigen::Vector3d(i, j, k);
        while (before < crossings.size() && crossings[before] < p.x()) ++before;
        const int ci = (i + kCoarse / 2) / kCoarse;
        const double dc = coarse[ci + static_cast<std::size_t>(cdims.x()) * (cj + static_cast<std::size_t>(cdims.y()) * ck)];
        const double offset = voxel * Eigen::Vector3d(i - ci * kCoarse, j - cj * kCoarse, k - ck * kCoarse).norm();
        const double d = std::abs(dc - w) > offset + 2 * voxel ? dc : query.Distance(p);
        sdf[i + static_cast<std::size_t>(dims.x()) * (j + static_cast<std::size_t>(dims.y()) * k)] =
            static_cast<float>(before % 2 == 1 ? -d : d);
      }
    }
  vtkSmartPointer<vtkPolyData> poly = IsoSurface(sdf, dims, origin, voxel, w);
  return FromPolyData(poly);
}

}  // namespace resectar::geometry
