# core/recon: keyframes, the COLMAP SfM driver, densification, stereo, point-cloud cropping.
add_library(resectar_recon STATIC
  crop.cc crop.h
  dense.cc dense.h
  direct_odometry.cc direct_odometry.h
  keyframe_ba.cc keyframe_ba.h
  keyframes.cc keyframes.h
  lesion.cc lesion.h
  port_estimate.cc port_estimate.h
  reconstruct.cc reconstruct.h
  sfm.cc sfm.h
  stereo_depth.cc stereo_depth.h
)
target_link_libraries(resectar_recon PUBLIC resectar_base resectar_io opencv_core
  PRIVATE opencv_imgproc opencv_features2d opencv_imgcodecs opencv_calib3d opencv_videoio opencv_video opencv_ximgproc Ceres::ceres)
