# ui/: Qt 5 widgets and VTK views of the workstation (DESIGN.md §1). Calls core/pipeline on worker
# threads; the only target besides app/ that links Qt and VTK's rendering.
add_library(resectar_ui STATIC
  gui.cc gui.h
  live_page.cc live_page.h
  main_window.cc main_window.h
  options_form.cc options_form.h
  stage_page.cc stage_page.h
)
target_include_directories(resectar_ui PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_ui
  PUBLIC resectar_pipeline resectar_track resectar_guide resectar_base Qt5::Widgets
  PRIVATE VTK::GUISupportQt VTK::RenderingOpenGL2 VTK::InteractionStyle)
