# app/: the `resectar` executable — a command table, one option binding + one core/pipeline call
# per command.
add_executable(resectar
  cli.cc cli.h
  cmd_annotate.cc
  cmd_calibrate.cc
  cmd_demo.cc
  cmd_evaluate.cc
  cmd_fem.cc
  cmd_gui.cc
  cmd_info.cc
  cmd_new_case.cc
  cmd_ports.cc
  cmd_study.cc
  cmd_phantom.cc
  cmd_prepare.cc
  cmd_reconstruct.cc
  cmd_localize.cc
  cmd_register.cc
  cmd_stereo.cc
  cmd_track.cc
  commands.h
  main.cc
  option_cli.cc option_cli.h
)
target_include_directories(resectar PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar PRIVATE resectar_ui resectar_pipeline resectar_base resectar_io CLI11::CLI11)
