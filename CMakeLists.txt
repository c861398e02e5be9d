cmake_minimum_required(VERSION 3.25)
project(quilt VERSION 0.1.0 LANGUAGES C CXX)

# --- options -------------------------------------------------------------------------------
if(PROJECT_IS_TOP_LEVEL)
  option(QUILT_BUILD_TESTS "Build the GoogleTest suites" ON)
  option(QUILT_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
  option(QUILT_BUILD_SANDBOX "Build the quilt command-line program and examples" ON)
endif()
option(QUILT_ENABLE_ASSERTS "Keep QUILT_ASSERT in release builds" OFF)
option(QUILT_WARNINGS_AS_ERRORS "Treat compiler warnings as errors" OFF)
option(QUILT_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
set(QUILT_CPU_TARGET "native" CACHE STRING
    "Value for -march= in Release builds (e.g. native, x86-64-v3, x86-64); empty for none")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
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
find_package(Bullet REQUIRED CONFIGS BulletConfig-float64.cmake)
find_package(assimp REQUIRED CONFIG)
find_package(OpenGL REQUIRED COMPONENTS EGL OpenGL)
find_package(PNG REQUIRED)  # capture frames (libpng-dev; pulls in zlib)

# --- the library ---------------------------------------------------------------------------
# Sources are globbed per top-level folder so the tree (DESIGN §1) is the build description:
# a new stage is a new file in its folder.
file(GLOB_RECURSE QUILT_SOURCES CONFIGURE_DEPENDS
     engine/*.cpp components/*.cpp systems/*.cpp)
add_library(quilt ${QUILT_SOURCES})
add_library(quilt::quilt ALIAS quilt)
target_include_directories(quilt PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_include_directories(quilt SYSTEM PUBLIC ${BULLET_ROOT_DIR}/${BULLET_INCLUDE_DIR})
target_compile_definitions(quilt PUBLIC BT_USE_DOUBLE_PRECISION
                           QUILT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(QUILT_ENABLE_ASSERTS)
  target_compile_definitions(quilt PUBLIC QUILT_ENABLE_ASSERTS)
endif()
target_link_libraries(quilt
  PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX
  PRIVATE CHOLMOD::CHOLMOD METIS::METIS Spectra::Spectra toml11::toml11 assimp::assimp
          ${BULLET_LIBRARIES} OpenGL::EGL OpenGL::OpenGL PNG::PNG)
target_link_directories(quilt PUBLIC ${BULLET_ROOT_DIR}/${BULLET_LIBRARY_DIRS})
quilt_set_warnings(quilt)

install(TARGETS quilt EXPORT quiltTargets ARCHIVE DESTINATION lib LIBRARY DESTINATION lib)
install(DIRECTORY include/quilt DESTINATION include)
install(EXPORT quiltTargets NAMESPACE quilt:: DESTINATION lib/cmake/quilt)

# --- programs, tests, benchmarks -----------------------------------------------------------
if(QUILT_BUILD_SANDBOX)
  add_subdirectory(sandbox)
endif()
if(QUILT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
