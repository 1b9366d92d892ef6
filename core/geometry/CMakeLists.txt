# core/geometry: triangle meshes and their analysis; later AABB queries, repair (CGAL, few TUs)
# and the CPU rasterizer.
add_library(resectar_geometry STATIC
  shapes.cc shapes.h
  tri_mesh.cc tri_mesh.h
)
target_link_libraries(resectar_geometry PUBLIC resectar_base Eigen3::Eigen)
