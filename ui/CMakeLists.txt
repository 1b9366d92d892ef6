# ui/: Qt 5 widgets and VTK views of the workstation (DESIGN.md §1). Calls core/pipeline on worker
# threads; the only target besides app/ that links Qt and VTK's rendering.
add_library(resectar_ui STATIC
  annotate_editor.cc annotate_editor.h
  calibration_dialog.cc calibration_dialog.h
  convergence_plot.cc convergence_plot.h
  gui.cc gui.h
  live_page.cc live_page.h
  main_window.cc main_window.h
  new_case_dialog.cc new_case_dialog.h
  options_form.cc options_form.h
  ports_views.cc
  prepare_views.cc
  reconstruct_views.cc
  register_views.cc
  replay_page.cc replay_page.h
  roi_views.cc
  safety_views.cc
  stage_page.cc stage_page.h
  step_views.h
  view3d.cc view3d.h
)
target_include_directories(resectar_ui PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(resectar_ui
  PUBLIC resectar_pipeline resectar_track resectar_guide resectar_base Qt5::Widgets
  PRIVATE VTK::GUISupportQt VTK::RenderingOpenGL2 VTK::InteractionStyle VTK::InteractionWidgets
          VTK::RenderingAnnotation VTK::RenderingFreeType VTK::IOGeometry VTK::IOPLY)
# VTK's object factories (the OpenGL2 render window, FreeType text) register in the executable.
vtk_module_autoinit(TARGETS resectar_ui MODULES VTK::RenderingOpenGL2 VTK::InteractionStyle VTK::RenderingFreeType
                    VTK::RenderingAnnotation VTK::InteractionWidgets)
