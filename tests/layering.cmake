# Fails when a file under core/ or fem/ includes a Qt header or a VTK rendering/GUI header, or
# when fem/ includes OpenCV or VTK (DESIGN.md §1). Run: cmake -DSOURCE_DIR=... -P layering.cmake
set(violations "")
file(GLOB_RECURSE below_ui RELATIVE ${SOURCE_DIR}
     ${SOURCE_DIR}/core/*.h ${SOURCE_DIR}/core/*.cc ${SOURCE_DIR}/fem/*.h ${SOURCE_DIR}/fem/*.cc)
set(qt_or_render
    "#[ \t]*include[ \t]*[<\"](Q[A-Za-z]+|QVTK[A-Za-z]*|Qt[A-Za-z]*/[^>\"]*|vtk(Render|OpenGL|Interactor|GUISupport|Actor|Camera|Light|Texture|Mapper|PolyDataMapper|Prop|Widget|Glyph3DMapper|Volume)[A-Za-z0-9]*)(\\.h)?[>\"]")
foreach(f ${below_ui})
  file(STRINGS ${SOURCE_DIR}/${f} lines REGEX "#[ \t]*include")
  foreach(line ${lines})
    if(line MATCHES "${qt_or_render}")
      list(APPEND violations "${f}: ${line}  (Qt / VTK rendering belongs in ui/ or app/)")
    endif()
    if(f MATCHES "^fem/" AND line MATCHES "#[ \t]*include[ \t]*[<\"](opencv2/|opencv/|vtk|cv\\.h)")
      list(APPEND violations "${f}: ${line}  (fem/ depends on Eigen only)")
    endif()
  endforeach()
endforeach()
list(LENGTH below_ui n)
if(violations)
  string(REPLACE ";" "\n  " text "${violations}")
  message(FATAL_ERROR "layering violations:\n  ${text}")
endif()
message(STATUS "layering: ${n} files under core/ and fem/ checked, no violations")
