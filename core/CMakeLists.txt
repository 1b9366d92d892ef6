# core/: every algorithm, headless. No Qt and no VTK rendering here (tests/layering checks).
add_subdirectory(base)
add_subdirectory(geometry)
add_subdirectory(io)
add_subdirectory(prep)
add_subdirectory(guide)
add_subdirectory(recon)
add_subdirectory(phantom)
add_subdirectory(eval)
