# A game's build, as small as it gets: find the installed quilt and link quilt::quilt.
cmake_minimum_required(VERSION 3.25)
project(quilt_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(quilt CONFIG REQUIRED)
add_executable(consumer consumer.cpp)
target_link_libraries(consumer PRIVATE quilt::quilt)

# Every installed header compiles on its own (self-contained: it includes what it uses).
option(CHECK_HEADERS "Compile each installed header alone" OFF)
if(CHECK_HEADERS)
  file(GLOB_RECURSE headers RELATIVE "${QUILT_PREFIX}/include" "${QUILT_PREFIX}/include/quilt/*.hpp")
  set(tus "")
  foreach(h IN LISTS headers)
    string(MAKE_C_IDENTIFIER "${h}" id)
    set(tu "${CMAKE_BINARY_DIR}/headers/${id}.cpp")
    file(WRITE "${tu}" "#include \"${h}\"\n#include \"${h}\"\n")
    list(APPEND tus "${tu}")
  endforeach()
  add_library(header_check OBJECT ${tus})
  target_link_libraries(header_check PRIVATE quilt::quilt quilt::bullet)  # quilt/bullet.hpp needs Bullet
  add_dependencies(consumer header_check)
endif()
