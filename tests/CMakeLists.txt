# Unit tests mirror the source tree; tests/app runs the executable; tests/bench are benchmarks.
find_package(GTest REQUIRED)
include(GoogleTest)

set(RESECTAR_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH
    "public test data (tests skip when it is absent)")

add_executable(resectar_unit_tests
  core/base/base_test.cc
  core/base/option_set_test.cc
  core/base/staged_dir_test.cc
  core/calib/calib_test.cc
  core/geometry/rasterizer_test.cc
  core/geometry/shading_test.cc
  core/geometry/surface_repair_test.cc
  core/geometry/tri_mesh_test.cc
  core/io/mesh_io_test.cc
  core/io/label_volume_test.cc
  core/io/other_io_test.cc
  core/eval/metrics_test.cc
  core/eval/study_test.cc
  core/eval/surgeon_test.cc
  core/guide/overlay_test.cc
  core/guide/rings_test.cc
  core/io/annotations_test.cc
  core/recon/dense_test.cc
  core/recon/direct_odometry_test.cc
  core/recon/keyframe_ba_test.cc
  core/recon/lesion_test.cc
  core/reg/init_test.cc
  core/reg/model_test.cc
  core/reg/gauss_newton_test.cc
  core/reg/normal_equations_test.cc
  core/reg/support_test.cc
  core/reg/terms_test.cc
  core/reg/register_test.cc
  core/track/hamming_test.cc
  core/track/live_test.cc
  core/track/session_test.cc
  core/track/tracker_test.cc
  core/track/roi_tracker_test.cc
  core/track/stereo_roi_test.cc
  core/track/roi_case_test.cc
  core/track/safety_test.cc
  core/recon/port_estimate_test.cc
  core/recon/reconstruct_test.cc
  core/recon/stereo_depth_test.cc
  core/io/case_manifest_test.cc
  core/phantom/calculix_test.cc
  core/phantom/phantom_test.cc
  core/pipeline/new_case_test.cc
  core/pipeline/stage_test.cc
  core/prep/prepare_test.cc
  fem/getfem_test.cc
  fem/grid_model_test.cc
  fem/stvk_test.cc
  test_util.cc test_util.h
  ucl_frame.cc ucl_frame.h
)
target_include_directories(resectar_unit_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(resectar_unit_tests PRIVATE
  RESECTAR_SHARED_DATA_DIR="${RESECTAR_SHARED_DATA_DIR}"
  RESECTAR_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
  RESECTAR_TEST_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(resectar_unit_tests PRIVATE resectar_pipeline resectar_calib resectar_track resectar_reg resectar_eval resectar_phantom resectar_recon resectar_guide resectar_prep resectar_fem resectar_io resectar_geometry resectar_base
  opencv_videoio opencv_imgproc opencv_imgcodecs opencv_calib3d opencv_shape opencv_rgbd VTK::IOImage VTK::CommonCore Ceres::ceres GTest::gtest GTest::gtest_main)
# The timeout only guards against hangs: the end-to-end tests (phantom + COLMAP) take 60–140 s
# alone (120 s timed out once under load; the stereo odometry test, 140 s alone, reached 400 s
# beside two heavy tests).
gtest_discover_tests(resectar_unit_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)

# Layering (DESIGN.md §1): no Qt or VTK rendering below ui/, no OpenCV or VTK in fem/.
add_test(NAME layering
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/layering.cmake)
# The check itself must catch a violation (a fixture tree with Qt in core/ and OpenCV in fem/).
add_test(NAME layering_catches_violations
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/data/layering_violation
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering.cmake)
set_tests_properties(layering_catches_violations PROPERTIES WILL_FAIL TRUE)
# ... and a wrong arrow in the module graph alone (base including reg, fem including core).
add_test(NAME layering_catches_wrong_arrows
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/data/layering_wrong_arrow
          -P ${CMAKE_CURRENT_SOURCE_DIR}/layering.cmake)
set_tests_properties(layering_catches_wrong_arrows PROPERTIES WILL_FAIL TRUE)

# A FEM phantom's truth deformation coloured by displacement magnitude, for looking at (not a test).
add_executable(resectar_render_truth tools/render_truth.cc)
target_include_directories(resectar_render_truth PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_render_truth PRIVATE resectar_base nlohmann_json::nlohmann_json VTK::IOXML VTK::FiltersCore
  VTK::RenderingOpenGL2 VTK::RenderingAnnotation VTK::RenderingFreeType VTK::IOImage)
vtk_module_autoinit(TARGETS resectar_render_truth MODULES VTK::RenderingOpenGL2 VTK::RenderingFreeType)

# The executable: help, usage errors, info on every format, the bad-input corpus, demo.
add_executable(resectar_make_test_files tools/make_test_files.cc)
target_include_directories(resectar_make_test_files PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_make_test_files PRIVATE resectar_phantom resectar_io opencv_videoio opencv_imgproc opencv_imgcodecs)
add_test(NAME cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/cli_test.sh $<TARGET_FILE:resectar>
          ${PROJECT_SOURCE_DIR} $<TARGET_FILE:resectar_make_test_files>)
# Three demos and the kill tests; the heaviest tests below take both cores (PROCESSORS 2: under
# ctest -j2 they run alone) — side by side with each other they once took 3–5× as long (cli past
# 900 s, ccx past the phantom's own 600 s limit).
set_tests_properties(cli PROPERTIES TIMEOUT 1800 PROCESSORS 2)
add_test(NAME bad_input_corpus
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/bad_input_test.sh $<TARGET_FILE:resectar>
          ${CMAKE_CURRENT_SOURCE_DIR}/data/bad)
set_tests_properties(bad_input_corpus PROPERTIES TIMEOUT 300)

# The README's first command, verbatim, from the repository root (relative --out).
add_test(NAME readme_demo_command
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/readme_test.sh ${PROJECT_SOURCE_DIR} $<TARGET_FILE:resectar>)
set_tests_properties(readme_demo_command PROPERTIES TIMEOUT 900 FIXTURES_SETUP demo_case)

# A phantom that once failed its own consistency check (seed 5), and a wrong truth pose that must.
add_test(NAME phantom_seed5_consistency
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/phantom_consistency_test.sh $<TARGET_FILE:resectar>)
set_tests_properties(phantom_seed5_consistency PROPERTIES TIMEOUT 900 PROCESSORS 2)

# The bundled sample case is the default phantom's small files: regenerate them, compare bytes.
add_test(NAME sample_case_reproducible
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/sample_case_test.sh
          $<TARGET_FILE:resectar> ${PROJECT_SOURCE_DIR}/sample_cases/kidney)
set_tests_properties(sample_case_reproducible PROPERTIES TIMEOUT 1500 PROCESSORS 2)

# The workstation under Xvfb (DESIGN.md §6): QtTest, label gui.
add_executable(resectar_gui_tests ui/gui_test.cc)
set_target_properties(resectar_gui_tests PROPERTIES AUTOMOC ON)
target_include_directories(resectar_gui_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_gui_tests PRIVATE resectar_ui resectar_pipeline resectar_track resectar_guide resectar_io Qt5::Widgets Qt5::Test opencv_core opencv_imgcodecs)
add_test(NAME gui COMMAND xvfb-run -a -s "-screen 0 1920x1080x24" $<TARGET_FILE:resectar_gui_tests>)
set_tests_properties(gui PROPERTIES LABELS gui TIMEOUT 600)
# The Annotate step's drawing tools on the demo case's keyframes (issue 15).
add_executable(resectar_annotate_gui_tests ui/annotate_gui_test.cc)
set_target_properties(resectar_annotate_gui_tests PROPERTIES AUTOMOC ON)
target_include_directories(resectar_annotate_gui_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_annotate_gui_tests PRIVATE resectar_ui resectar_io Qt5::Widgets Qt5::Test VTK::GUISupportQt)
add_test(NAME gui_annotate COMMAND xvfb-run -a -s "-screen 0 1920x1080x24" $<TARGET_FILE:resectar_annotate_gui_tests>)
set_tests_properties(gui_annotate PROPERTIES LABELS gui TIMEOUT 600 FIXTURES_REQUIRED demo_case
                     ENVIRONMENT "RESECTAR_DEMO_CASE=${PROJECT_SOURCE_DIR}/resectar-demo;RESECTAR_SHAFTS_SCRIPT=${CMAKE_CURRENT_SOURCE_DIR}/app/make_shafts.py")

# Session recording, a killed recording, and replay against what was shown (issue 10).
add_test(NAME session_replay
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/session_test.sh $<TARGET_FILE:resectar> ${PROJECT_SOURCE_DIR}/resectar-demo)
set_tests_properties(session_replay PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED demo_case)

# The study's statistics from a study file (issue 10).
add_test(NAME study
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/study_test.sh $<TARGET_FILE:resectar> ${PROJECT_SOURCE_DIR}/sample_cases/kidney)
set_tests_properties(study PROPERTIES TIMEOUT 120)

# The simulated study on one kidney, end to end (issue 10).
add_test(NAME simulate_study
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/simulate_study_test.sh $<TARGET_FILE:resectar>)
set_tests_properties(simulate_study PROPERTIES TIMEOUT 1200 PROCESSORS 2)

# Ports from tool shafts on the registered demo case, against its true ports (issue 15).
add_test(NAME ports_from_shafts
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/app/ports_test.sh $<TARGET_FILE:resectar> ${PROJECT_SOURCE_DIR}/resectar-demo)
set_tests_properties(ports_from_shafts PROPERTIES TIMEOUT 300 FIXTURES_REQUIRED demo_case)
# On copies of the README demo's case (a fixture: after readme_demo_command): Register, Accept
# and Redo, cancels, Run all, the Live AR view and fps, and one screenshot per step (written to
# build/screenshots; docs/ holds copies for the README).
add_test(NAME gui_live COMMAND xvfb-run -a -s "-screen 0 1920x1080x24" $<TARGET_FILE:resectar_gui_tests>
         LiveShowsTheOverlayRenderersPixels LiveShowsTheStereoLayers NoOverlayWhenUnsure RegisterThroughTheGuiGivesTheCliRegistration
         CancelDuringReconstructKeepsTheReconstruction RunAllOnTheDemoCase CheckImageLayersToggle LiveFpsAgainstHeadless
         ScreenshotsOfEveryStep)
set_tests_properties(gui_live PROPERTIES LABELS gui TIMEOUT 900 FIXTURES_REQUIRED demo_case
                     ENVIRONMENT "RESECTAR_DEMO_CASE=${PROJECT_SOURCE_DIR}/resectar-demo;RESECTAR_SCREENSHOT_DIR=${CMAKE_BINARY_DIR}/screenshots")

add_subdirectory(bench)
