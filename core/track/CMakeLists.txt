# core/track: tracking-by-detection of the registered organ in live video (core paper §2.4).
add_library(resectar_track STATIC
  tracker.cc tracker.h
)
target_link_libraries(resectar_track PUBLIC resectar_base resectar_geometry resectar_io opencv_core
  PRIVATE opencv_imgproc opencv_features2d opencv_flann opencv_calib3d)
