# core/pipeline: the stage layer shared by app/ and ui/ (DESIGN.md §1): one Run<Stage>() per
# stage, its report, the demo. Depends on every core module below it; nothing of Qt or VTK
# rendering.
add_library(resectar_pipeline STATIC
  annotate.cc
  calibrate_stage.cc calibrate_stage.h
  demo.cc
  fem_inspect.cc
  new_case.cc new_case.h
  ports_stage.cc ports_stage.h
  readiness.cc readiness.h
  simulate_study.cc simulate_study.h
  stage.cc stage.h
  stages.cc stages.h
  stereo_stage.cc stereo_stage.h
  study_stage.cc study_stage.h
)
target_link_libraries(resectar_pipeline
  PUBLIC resectar_base resectar_io resectar_calib resectar_prep resectar_recon resectar_reg resectar_track resectar_phantom resectar_eval
  PRIVATE resectar_fem opencv_imgproc opencv_imgcodecs opencv_calib3d)
target_compile_definitions(resectar_pipeline PRIVATE
  RESECTAR_SAMPLE_CASES_DIR="${PROJECT_SOURCE_DIR}/sample_cases")
