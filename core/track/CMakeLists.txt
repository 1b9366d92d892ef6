# core/track: tracking-by-detection of the registered organ in live video (core paper §2.4) and
# the live AR loop of a case (decode → track → Tool Access Visualisation overlay).
add_library(resectar_track STATIC
  hamming.cc hamming.h
  tracker.cc tracker.h
  roi_tracker.cc roi_tracker.h
  stereo_roi.cc stereo_roi.h
  roi_case.cc roi_case.h
  safety.cc safety.h
  safety_case.cc safety_case.h
  safety_layer.cc safety_layer.h
  stereo_live.cc stereo_live.h
  live.cc live.h
  replay.cc
  session.cc session.h
)
target_link_libraries(resectar_track PUBLIC resectar_base resectar_geometry resectar_io resectar_guide opencv_core
  PRIVATE resectar_reg resectar_recon opencv_imgproc opencv_imgcodecs opencv_videoio opencv_features2d
  opencv_calib3d opencv_video)
