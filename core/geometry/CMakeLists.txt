# core/geometry: triangle meshes and their analysis; later AABB queries, repair (CGAL, few TUs)
# and the CPU rasterizer.
add_library(resectar_geometry STATIC
  rasterizer.cc rasterizer.h
  shading.cc shading.h
  shapes.cc shapes.h
  surface_ops.cc surface_ops.h
  surface_repair.cc surface_repair.h
  tri_mesh.cc tri_mesh.h
)
target_link_libraries(resectar_geometry PUBLIC resectar_base Eigen3::Eigen opencv_core PRIVATE opencv_imgproc opencv_calib3d CGAL::CGAL VTK::CommonCore VTK::CommonDataModel VTK::FiltersCore)
