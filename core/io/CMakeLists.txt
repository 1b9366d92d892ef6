# core/io: meshes, label volumes, point clouds, tetrahedral meshes, calibration, COLMAP models,
# video, the case manifest and file descriptions. VTK is used only for its IO modules, and only
# in vtk_io.cc.
add_library(resectar_io STATIC
  calibration.cc calibration.h
  annotations.cc annotations.h
  case_manifest.cc case_manifest.h
  colmap_model.cc colmap_model.h
  describe.cc describe.h
  image_io.cc image_io.h
  label_volume.cc label_volume.h
  label_volume_codec.cc label_volume_codec.h
  metaimage.cc
  nifti.cc
  nrrd.cc
  mesh_io.cc mesh_io.h
  parse_util.cc parse_util.h
  ply.cc ply.h
  pose_csv.cc pose_csv.h
  tissue_motion.cc tissue_motion.h
  ports.cc ports.h
  point_cloud.cc point_cloud.h
  tet_mesh_io.cc tet_mesh_io.h
  video.cc video.h
  vtk_io.cc vtk_io.h
)
target_link_libraries(resectar_io
  PUBLIC resectar_base resectar_geometry Eigen3::Eigen opencv_core
  PRIVATE opencv_videoio opencv_imgcodecs ZLIB::ZLIB VTK::CommonCore VTK::CommonDataModel VTK::IOXML VTK::IOLegacy)
