# core/reg: initialisation (PnP + scale), contour fragments; later the energy terms and the
# stiff-to-flexible solver (DESIGN.md §4).
add_library(resectar_reg STATIC
  contours.cc contours.h
  correspondences.cc correspondences.h
  gauss_newton.cc gauss_newton.h
  init.cc init.h
  model.cc model.h
  terms.cc terms.h
)
target_link_libraries(resectar_reg PUBLIC resectar_base resectar_geometry resectar_io resectar_fem opencv_core
  PRIVATE opencv_imgproc opencv_calib3d Ceres::ceres)
