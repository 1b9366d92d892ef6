# fem/: the mechanics leaf library (StVK, the grid model, embeddings, statics), plain Eigen API.
# It links nothing above Eigen (tests/layering checks the includes); threads come from the
# standard library.
add_library(resectar_fem STATIC
  grid_model.cc grid_model.h
  quality.cc quality.h
  statics.cc statics.h
  stvk.cc stvk.h
)
target_include_directories(resectar_fem PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_fem PUBLIC Eigen3::Eigen Threads::Threads)
