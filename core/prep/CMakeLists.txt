# core/prep: segmentation -> surfaces -> margins -> tet meshing -> FEM -> model package.
add_library(resectar_prep STATIC
  materials.cc materials.h
  prepare.cc prepare.h
  tetgen.cc tetgen.h
)
target_link_libraries(resectar_prep PUBLIC resectar_base resectar_geometry resectar_io resectar_fem)
