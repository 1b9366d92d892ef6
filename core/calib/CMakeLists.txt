# core/calib: camera, stereo and hand-eye calibration, pattern detection (issue 18, seed 002).
add_library(resectar_calib STATIC
  calibrate.cc calibrate.h
  handeye.cc handeye.h
  image_set.cc image_set.h
  import.cc import.h
  pattern.cc pattern.h
  render.cc render.h
)
target_link_libraries(resectar_calib PUBLIC resectar_base resectar_io opencv_core
  PRIVATE Ceres::ceres opencv_imgproc opencv_imgcodecs opencv_calib3d opencv_features2d opencv_aruco)
