# core/guide: Tool Access Visualisation rings (later: transparent blending, overlay compositing).
add_library(resectar_guide STATIC
  rings.cc rings.h
)
target_link_libraries(resectar_guide PUBLIC resectar_base resectar_geometry
  PRIVATE opencv_imgproc)
