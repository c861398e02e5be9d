cmake_minimum_required(VERSION 3.25)
project(quilt VERSION 0.1.0 LANGUAGES C CXX)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# --- options -------------------------------------------------------------------------------
if(PROJECT_IS_TOP_LEVEL)
  option(QUILT_BUILD_TESTS "Build the GoogleTest suites" ON)
  option(QUILT_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
  option(QUILT_BUILD_SANDBOX "Build the quilt command-line program and examples" ON)
endif()
option(QUILT_ENABLE_ASSERTS "Keep QUILT_ASSERT in release builds" OFF)
option(QUILT_WARNINGS_AS_ERRORS "Treat compiler warnings as errors" OFF)
option(QUILT_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(QUILT_BUILD_FUZZERS "Build only the libFuzzer targets for the file readers (Clang; tests/fuzz)" OFF)
# Before find_package: the readers need none of the heavy dependencies, and OpenMP with Clang
# would need libomp.
if(QUILT_BUILD_FUZZERS)
  enable_testing()
  add_subdirectory(tests/fuzz)
  return()
endif()
# Portable by default, so an installed quilt runs on any x86-64 machine; `native` (or e.g.
# x86-64-v3) for local benchmarks. The public ABI does not depend on it (EIGEN_* below).
set(QUILT_CPU_TARGET "" CACHE STRING
    "Value for -march= in Release builds (e.g. native, x86-64-v3); empty: the compiler's default")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)  # the static libraries may go into a game's shared object
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
if(QUILT_CPU_TARGET AND CMAKE_BUILD_TYPE STREQUAL "Release")
  add_compile_options(-march=${QUILT_CPU_TARGET})
endif()
if(QUILT_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
include(quilt_warnings)

# --- dependencies (Debian packages only; see README) ---------------------------------------
find_package(Eigen3 3.4 REQUIRED CONFIG)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(CHOLMOD REQUIRED)
find_package(METIS REQUIRED)
find_package(Spectra REQUIRED CONFIG)
find_package(toml11 REQUIRED CONFIG)
# Double-precision Bullet so rigid scenery and the FEM share one scalar type.
include(quiltBullet)
if(NOT TARGET quilt::bullet_float64)
  message(FATAL_ERROR "double-precision Bullet not found (Debian: libbullet-dev)")
endif()
find_package(assimp REQUIRED CONFIG)
find_package(OpenGL REQUIRED COMPONENTS EGL OpenGL)
find_package(PNG REQUIRED)  # capture frames (libpng-dev; pulls in zlib)

# --- the libraries -------------------------------------------------------------------------
# Layers (README "Layout"), each a target, so a wrong include fails to build:
#   quilt_core      engine/ + components/   (knows nothing of systems/)
#   quilt           systems/ (the pipeline's stages, the bake, the World and its builders)
#   quilt_render    engine/render + systems/output/render_capture (EGL, OpenGL, libpng)
#   quilt_io_assimp engine/io/assimp_import (triangle-surface import)
#   quilt_bullet    (interface) quilt + its double-precision Bullet, for include/quilt/bullet.hpp
# Headers are included as "quilt/engine/...", "quilt/components/...": the build tree gets that
# prefix from symbolic links under include-core/ (the core sees only engine/ and components/),
# an install from include/quilt/. systems/ headers are "systems/..." from the source root,
# visible to quilt, the sandbox and the tests, never installed.
set(QUILT_CORE_ROOT "${PROJECT_BINARY_DIR}/include-core")
file(MAKE_DIRECTORY "${QUILT_CORE_ROOT}/quilt")
foreach(dir engine components)
  if(NOT EXISTS "${QUILT_CORE_ROOT}/quilt/${dir}")
    file(CREATE_LINK "${PROJECT_SOURCE_DIR}/${dir}" "${QUILT_CORE_ROOT}/quilt/${dir}" SYMBOLIC)
  endif()
endforeach()

# Exported to every consumer: Eigen's heap and fixed-size alignment fixed at AVX-512's 64 bytes
# whatever -march the library or the game is compiled with. Left to Eigen, a library built with
# AVX-512 allocates with its own 64-byte aligned allocator and a default-flags game frees with
# std::free ("double free or corruption"), and aligned members change struct sizes (112 vs 128
# bytes for a RigidStateRecord).
set(QUILT_ABI_DEFINITIONS EIGEN_MAX_ALIGN_BYTES=64 EIGEN_MAX_STATIC_ALIGN_BYTES=64)

file(GLOB_RECURSE QUILT_CORE_SOURCES CONFIGURE_DEPENDS engine/*.cpp components/*.cpp)
list(FILTER QUILT_CORE_SOURCES EXCLUDE REGEX "/engine/render/|/engine/io/assimp_import\\.cpp$")
add_library(quilt_core STATIC ${QUILT_CORE_SOURCES})
add_library(quilt::core ALIAS quilt_core)
set_target_properties(quilt_core PROPERTIES EXPORT_NAME core)
target_include_directories(quilt_core PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<BUILD_INTERFACE:${QUILT_CORE_ROOT}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_definitions(quilt_core PUBLIC ${QUILT_ABI_DEFINITIONS})
if(QUILT_ENABLE_ASSERTS)
  target_compile_definitions(quilt_core PUBLIC QUILT_ENABLE_ASSERTS)
endif()
# Header-only dependencies the public headers never include stay out of the export.
target_link_libraries(quilt_core
  PUBLIC Eigen3::Eigen
  PRIVATE OpenMP::OpenMP_CXX CHOLMOD::CHOLMOD METIS::METIS quilt::bullet_float64
          $<BUILD_INTERFACE:Spectra::Spectra> $<BUILD_INTERFACE:toml11::toml11>)
quilt_set_warnings(quilt_core)

file(GLOB_RECURSE QUILT_SOURCES CONFIGURE_DEPENDS systems/*.cpp)
list(FILTER QUILT_SOURCES EXCLUDE REGEX "/systems/output/render_capture\\.cpp$")
add_library(quilt STATIC ${QUILT_SOURCES})
add_library(quilt::quilt ALIAS quilt)
target_include_directories(quilt PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(quilt
  PUBLIC quilt_core
  PRIVATE OpenMP::OpenMP_CXX CHOLMOD::CHOLMOD METIS::METIS quilt::bullet_float64
          $<BUILD_INTERFACE:Spectra::Spectra>)
quilt_set_warnings(quilt)

file(GLOB QUILT_RENDER_SOURCES CONFIGURE_DEPENDS engine/render/*.cpp)
add_library(quilt_render STATIC ${QUILT_RENDER_SOURCES} systems/output/render_capture.cpp)
add_library(quilt::render ALIAS quilt_render)
set_target_properties(quilt_render PROPERTIES EXPORT_NAME render)
target_include_directories(quilt_render PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(quilt_render PUBLIC quilt PRIVATE OpenMP::OpenMP_CXX OpenGL::EGL OpenGL::OpenGL PNG::PNG)
quilt_set_warnings(quilt_render)

# quilt inside a game's own Bullet world (include/quilt/bullet.hpp): the double-precision
# Bullet quilt is built on, for the game's code that shares its world with quilt.
add_library(quilt_bullet INTERFACE)
add_library(quilt::bullet ALIAS quilt_bullet)
set_target_properties(quilt_bullet PROPERTIES EXPORT_NAME bullet)
target_link_libraries(quilt_bullet INTERFACE quilt quilt::bullet_float64)

add_library(quilt_io_assimp STATIC engine/io/assimp_import.cpp)
add_library(quilt::io_assimp ALIAS quilt_io_assimp)
set_target_properties(quilt_io_assimp PROPERTIES EXPORT_NAME io_assimp)
target_link_libraries(quilt_io_assimp PUBLIC quilt_core PRIVATE assimp::assimp)
quilt_set_warnings(quilt_io_assimp)

# Everything in-tree programs need beyond the public interface: systems/ headers, Bullet and
# OpenMP (the sandbox and tests use them directly), the source folder for bundled assets.
add_library(quilt_internal INTERFACE)
target_include_directories(quilt_internal INTERFACE ${PROJECT_SOURCE_DIR})
target_compile_definitions(quilt_internal INTERFACE QUILT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(quilt_internal INTERFACE quilt quilt_render quilt_io_assimp
                      OpenMP::OpenMP_CXX quilt::bullet_float64)

# --- install: a relocatable CMake package ---------------------------------------------------
# Public headers: include/quilt/*.hpp and the engine/ and components/ headers they reach
# (tests/package checks that each compiles on its own in a consumer).
set(QUILT_PUBLIC_INTERNAL_HEADERS
  components/basis.hpp components/body.hpp components/contact.hpp components/cubature.hpp
  components/fem_model.hpp components/material.hpp components/partition.hpp
  components/pins.hpp components/render_surface.hpp components/sleep.hpp components/tet_mesh.hpp
  engine/ecs/entity.hpp engine/error.hpp engine/fem/fem_assembly.hpp
  engine/fem/modal_analysis.hpp engine/fem/static_solve.hpp engine/fem/tet_kernel.hpp
  engine/fixed_step_clock.hpp engine/io/rigid_desc.hpp engine/io/scene_desc.hpp
  engine/io/load_limits.hpp engine/io/scene_toml.hpp engine/linalg/sparse_cholesky.hpp engine/math/types.hpp
  engine/step_status.hpp)
foreach(h IN LISTS QUILT_PUBLIC_INTERNAL_HEADERS)
  get_filename_component(dir "${h}" DIRECTORY)
  install(FILES "${h}" DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}/quilt/${dir}")
endforeach()
install(DIRECTORY include/quilt DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})

set(QUILT_CMAKE_DIR "${CMAKE_INSTALL_LIBDIR}/cmake/quilt")
install(TARGETS quilt_core quilt quilt_bullet EXPORT quiltTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS quilt_render EXPORT quiltRenderTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS quilt_io_assimp EXPORT quiltAssimpTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(EXPORT quiltTargets NAMESPACE quilt:: DESTINATION ${QUILT_CMAKE_DIR})
install(EXPORT quiltRenderTargets NAMESPACE quilt:: DESTINATION ${QUILT_CMAKE_DIR})
install(EXPORT quiltAssimpTargets NAMESPACE quilt:: DESTINATION ${QUILT_CMAKE_DIR})
configure_package_config_file(cmake/quiltConfig.cmake.in "${PROJECT_BINARY_DIR}/quiltConfig.cmake"
                              INSTALL_DESTINATION ${QUILT_CMAKE_DIR})
write_basic_package_version_file("${PROJECT_BINARY_DIR}/quiltConfigVersion.cmake"
                                 COMPATIBILITY SameMinorVersion)
install(FILES "${PROJECT_BINARY_DIR}/quiltConfig.cmake" "${PROJECT_BINARY_DIR}/quiltConfigVersion.cmake"
        DESTINATION ${QUILT_CMAKE_DIR})
install(FILES cmake/FindCHOLMOD.cmake cmake/FindMETIS.cmake cmake/quiltBullet.cmake
        DESTINATION ${QUILT_CMAKE_DIR}/modules)

# --- programs, tests, benchmarks -----------------------------------------------------------
if(QUILT_BUILD_SANDBOX)
  add_subdirectory(sandbox)
endif()
if(QUILT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
