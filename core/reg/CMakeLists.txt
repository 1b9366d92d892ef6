# core/reg: initialisation (PnP + scale), contour fragments, the energy terms, the
# stiff-to-flexible solver and the `register` stage of a case (DESIGN.md §4). Uses core/recon
# for the keyframes and the crop of the cloud.
add_library(resectar_reg STATIC
  contours.cc contours.h
  correspondences.cc correspondences.h
  gauss_newton.cc gauss_newton.h
  init.cc init.h
  model.cc model.h
  normal_equations.cc normal_equations.h
  register.cc register.h
  register_case.cc register_case.h
  support.cc support.h
  terms.cc terms.h
)
target_link_libraries(resectar_reg PUBLIC resectar_base resectar_geometry resectar_io resectar_fem opencv_core
  PRIVATE resectar_recon resectar_guide opencv_imgproc opencv_imgcodecs opencv_calib3d Ceres::ceres cholmod_lib)
