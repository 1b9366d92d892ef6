# app/: the `resectar` executable — a command table, one Run<Command>() per command.
add_executable(resectar
  cli.cc cli.h
  cmd_annotate.cc
  cmd_demo.cc
  cmd_evaluate.cc
  cmd_fem.cc
  cmd_info.cc
  cmd_phantom.cc
  cmd_prepare.cc
  cmd_reconstruct.cc
  cmd_register.cc
  cmd_track.cc
  commands.h
  main.cc
)
target_include_directories(resectar PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(resectar PRIVATE
  RESECTAR_SAMPLE_CASES_DIR="${PROJECT_SOURCE_DIR}/sample_cases")
target_link_libraries(resectar PRIVATE resectar_base resectar_io resectar_fem resectar_prep resectar_recon resectar_reg resectar_track resectar_guide resectar_phantom resectar_eval CLI11::CLI11)
