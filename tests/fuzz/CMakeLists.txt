# libFuzzer targets for the readers of untrusted input (meshes, scenes, replays, bake,
# cubature and budget caches), built on their own: the top-level CMakeLists.txt comes here before its
# find_package block when QUILT_BUILD_FUZZERS is ON, so nothing else of quilt is configured.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "QUILT_BUILD_FUZZERS needs Clang for libFuzzer (found ${CMAKE_CXX_COMPILER_ID}); "
                      "configure with -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang (cmake --preset fuzz)")
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

set(QUILT_FUZZ_SECONDS 60 CACHE STRING "Seconds each fuzz target runs under ctest (-max_total_time)")

find_package(Eigen3 3.4 REQUIRED CONFIG)
find_package(toml11 REQUIRED CONFIG)
# The scene reader names linear solvers with to_string(SparseBackend), which lives beside the
# CHOLMOD-backed solver; linking that one file is simpler than moving the function.
list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
find_package(CHOLMOD REQUIRED)

# The same "quilt/engine/...", "quilt/components/..." prefix as the main build's include-core/.
set(QUILT_FUZZ_CORE_ROOT "${PROJECT_BINARY_DIR}/include-core")
file(MAKE_DIRECTORY "${QUILT_FUZZ_CORE_ROOT}/quilt")
foreach(dir engine components)
  if(NOT EXISTS "${QUILT_FUZZ_CORE_ROOT}/quilt/${dir}")
    file(CREATE_LINK "${PROJECT_SOURCE_DIR}/${dir}" "${QUILT_FUZZ_CORE_ROOT}/quilt/${dir}" SYMBOLIC)
  endif()
endforeach()

# UBSan findings must stop the run: recovered, libFuzzer would neither see nor save them.
set(QUILT_FUZZ_COMPILE_FLAGS -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                             -fno-omit-frame-pointer -g -O1)
set(QUILT_FUZZ_LINK_FLAGS -fsanitize=fuzzer,address,undefined)

# Only what the six readers reach, so that a fuzz build takes a minute, not the whole engine.
add_library(quilt_fuzz_readers STATIC
  ${PROJECT_SOURCE_DIR}/engine/io/atomic_file.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/bake_cache.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/budget_file.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/cubature_cache.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/mesh_check.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/mesh_io.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/replay_file.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/scene_toml.cpp
  ${PROJECT_SOURCE_DIR}/engine/fem/tet_kernel.cpp
  ${PROJECT_SOURCE_DIR}/engine/linalg/sparse_cholesky.cpp)
target_include_directories(quilt_fuzz_readers PUBLIC ${PROJECT_SOURCE_DIR}/include ${QUILT_FUZZ_CORE_ROOT})
# Same Eigen ABI as the library proper; asserts on, so broken invariants stop the fuzzer.
target_compile_definitions(quilt_fuzz_readers PUBLIC EIGEN_MAX_ALIGN_BYTES=64 EIGEN_MAX_STATIC_ALIGN_BYTES=64
                           QUILT_ENABLE_ASSERTS)
target_compile_options(quilt_fuzz_readers PUBLIC ${QUILT_FUZZ_COMPILE_FLAGS})
target_link_libraries(quilt_fuzz_readers PUBLIC Eigen3::Eigen PRIVATE toml11::toml11 CHOLMOD::CHOLMOD)

set(QUILT_FUZZ_TARGETS fuzz_mesh_loaders fuzz_scene fuzz_replay fuzz_bake_cache fuzz_cubature_cache fuzz_budget_file)

# Extra read-only seeds that live elsewhere in the repository, copied (or, for the mesh target,
# given its format byte) into the build tree at configure time so they track the originals.
set(seeds_generated "${CMAKE_CURRENT_BINARY_DIR}/seeds")
set(extra_seeds_fuzz_mesh_loaders "${seeds_generated}/fuzz_mesh_loaders")
set(veg "${PROJECT_SOURCE_DIR}/assets/meshes/beam3_tet/beam3_tet.veg")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${veg}")
file(READ "${veg}" veg_text)
file(WRITE "${extra_seeds_fuzz_mesh_loaders}/beam3_tet.veg" "1${veg_text}")  # '1': the .veg reader
# Only the scenes: assets/scenes also holds bakes, which would make every input up to 100 KB long.
set(extra_seeds_fuzz_scene "${seeds_generated}/fuzz_scene")
file(GLOB_RECURSE scene_assets CONFIGURE_DEPENDS RELATIVE "${PROJECT_SOURCE_DIR}/assets/scenes"
     "${PROJECT_SOURCE_DIR}/assets/scenes/*.toml")
foreach(scene IN LISTS scene_assets)
  string(REPLACE "/" "_" flat "${scene}")
  configure_file("${PROJECT_SOURCE_DIR}/assets/scenes/${scene}" "${extra_seeds_fuzz_scene}/${flat}" COPYONLY)
endforeach()

foreach(target IN LISTS QUILT_FUZZ_TARGETS)
  add_executable(${target} ${target}.cpp fuzz_temp_dir.cpp)
  target_link_libraries(${target} PRIVATE quilt_fuzz_readers)
  target_link_options(${target} PRIVATE ${QUILT_FUZZ_LINK_FLAGS})
  target_compile_definitions(${target} PRIVATE QUILT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wno-unused-parameter)

  # libFuzzer writes new inputs to the first corpus folder only: a writable one in the build
  # tree, so the seeds in the repository stay as committed.
  set(corpus "${CMAKE_CURRENT_BINARY_DIR}/corpus/${target}")
  set(artifacts "${CMAKE_CURRENT_BINARY_DIR}/artifacts/${target}")
  file(MAKE_DIRECTORY "${corpus}" "${artifacts}")
  set(seeds "${CMAKE_CURRENT_SOURCE_DIR}/corpus/${target}")
  if(DEFINED extra_seeds_${target})
    list(APPEND seeds "${extra_seeds_${target}}")
  endif()
  string(REPLACE ";" "|" seeds_arg "${seeds}")
  add_test(NAME ${target}
           COMMAND ${CMAKE_COMMAND} -DFUZZER=$<TARGET_FILE:${target}> -DSECONDS=${QUILT_FUZZ_SECONDS}
                   -DCORPUS=${corpus} "-DSEEDS=${seeds_arg}" -DARTIFACTS=${artifacts}/
                   -DLOG=${CMAKE_CURRENT_BINARY_DIR}/${target}.log
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzzer.cmake)
  math(EXPR limit "${QUILT_FUZZ_SECONDS} + 120")
  set_tests_properties(${target} PROPERTIES LABELS fuzz TIMEOUT ${limit})
endforeach()
