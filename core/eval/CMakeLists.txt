# core/eval: metrics against ground truth, study statistics.
add_library(resectar_eval STATIC
  evaluate.cc evaluate.h
  metrics.cc metrics.h
  safety_truth.cc safety_truth.h
  study.cc study.h
  surgeon.cc surgeon.h
)
target_link_libraries(resectar_eval PUBLIC resectar_base resectar_geometry resectar_io resectar_recon resectar_reg resectar_track resectar_guide
  PRIVATE opencv_imgproc opencv_imgcodecs opencv_calib3d)
