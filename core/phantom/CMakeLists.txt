# core/phantom: synthetic cases with ground truth (textured scene, videos, deformation truth).
add_library(resectar_phantom STATIC
  annotate_sim.cc annotate_sim.h
  calculix.cc calculix.h
  calibration_captures.cc calibration_captures.h
  fem_truth.cc fem_truth.h
  noise.cc noise.h
  phantom.cc phantom.h
  stereo_scene.cc stereo_scene.h
)
target_link_libraries(resectar_phantom PUBLIC resectar_base resectar_geometry resectar_io resectar_guide resectar_prep resectar_calib
  PRIVATE opencv_imgproc opencv_imgcodecs opencv_videoio)
