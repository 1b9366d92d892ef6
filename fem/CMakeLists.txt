# fem/: the mechanics leaf library (StVK, grid model, embeddings), plain Eigen API. It may link
# nothing above Eigen (tests/layering checks the includes). Its sources arrive with the model
# preparation issue; until then the target only carries the dependency rule.
add_library(resectar_fem INTERFACE)
target_include_directories(resectar_fem INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_fem INTERFACE Eigen3::Eigen)
