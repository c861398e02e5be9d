find_package(CLI11 REQUIRED CONFIG)
file(GLOB cli_srcs CONFIGURE_DEPENDS main.cpp commands/*.cpp)
add_executable(quilt_cli ${cli_srcs})
set_target_properties(quilt_cli PROPERTIES OUTPUT_NAME quilt
                      RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
target_link_libraries(quilt_cli PRIVATE quilt_internal CLI11::CLI11)
target_include_directories(quilt_cli PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
quilt_set_warnings(quilt_cli)

# The examples use only the public interface (quilt::quilt), as an embedding game would.
file(GLOB example_srcs CONFIGURE_DEPENDS examples/*.cpp)
foreach(src ${example_srcs})
  get_filename_component(ex ${src} NAME_WE)
  add_executable(example_${ex} ${src})
  set_target_properties(example_${ex} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/examples
                        OUTPUT_NAME ${ex})
  if(ex STREQUAL "bullet_world")
    target_link_libraries(example_${ex} PRIVATE quilt_bullet)  # the game's own Bullet world
  else()
    target_link_libraries(example_${ex} PRIVATE quilt)
  endif()
  target_compile_definitions(example_${ex} PRIVATE QUILT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  quilt_set_warnings(example_${ex})
endforeach()
install(TARGETS quilt_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
