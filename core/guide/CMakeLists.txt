# core/guide: Tool Access Visualisation rings and the AR overlay compositing (core paper §2.5).
add_library(resectar_guide STATIC
  rings.cc rings.h
  overlay.cc overlay.h
)
target_link_libraries(resectar_guide PUBLIC resectar_base resectar_geometry resectar_io opencv_core
  PRIVATE opencv_imgproc opencv_calib3d)
