find_package(GTest REQUIRED CONFIG)
include(GoogleTest)

add_library(quilt_test_support STATIC
  support/test_meshes.cpp
  support/process.cpp
  support/domain_scenes.cpp)
target_link_libraries(quilt_test_support PUBLIC quilt_internal GTest::gtest)
quilt_set_warnings(quilt_test_support)

# One executable per label; every TEST becomes its own CTest entry.
function(quilt_test_suite name label)
  file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${ARGN})
  if(NOT srcs)
    return()
  endif()
  add_executable(${name} ${srcs} support/test_main.cpp)
  target_link_libraries(${name} PRIVATE quilt_test_support)
  quilt_set_warnings(${name})
  gtest_discover_tests(${name} PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 60
                       ENVIRONMENT "QUILT_SHARED_DIR=${PROJECT_SOURCE_DIR}/../shared;QUILT_BINARY_DIR=${PROJECT_BINARY_DIR};OMP_NUM_THREADS=2;OMP_WAIT_POLICY=passive")
endfunction()

quilt_test_suite(quilt_unit_tests unit unit/*_test.cpp)
quilt_test_suite(quilt_physics_tests physics physics/*_test.cpp)

# The CLI tests run the built `quilt` program and the examples.
if(TARGET quilt_unit_tests)
  target_compile_definitions(quilt_test_support PRIVATE QUILT_TEST_BINARY_DIR="${PROJECT_BINARY_DIR}")
  if(TARGET quilt_cli)
    add_dependencies(quilt_unit_tests quilt_cli example_minimal example_game_loop example_bullet_world)
  endif()
endif()

if(QUILT_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED CONFIG)
  file(GLOB bench_srcs CONFIGURE_DEPENDS bench/*_bench.cpp)
  if(bench_srcs)
    add_executable(quilt_bench_micro ${bench_srcs})
    target_link_libraries(quilt_bench_micro PRIVATE quilt_test_support benchmark::benchmark_main)
  endif()
endif()

# Heap allocations per step, with malloc interposed in its own executable (not under the
# sanitizers, which interpose malloc themselves).
if(NOT QUILT_SANITIZE)
  add_executable(quilt_alloc_tests alloc/step_allocations_test.cpp alloc/malloc_counter.cpp support/test_main.cpp)
  target_link_libraries(quilt_alloc_tests PRIVATE quilt_test_support)
  target_compile_definitions(quilt_alloc_tests PRIVATE QUILT_BINARY_DIR="${PROJECT_BINARY_DIR}")
  target_link_options(quilt_alloc_tests PRIVATE -rdynamic)  # names in QUILT_ALLOC_TRACE's stacks
  quilt_set_warnings(quilt_alloc_tests)
  gtest_discover_tests(quilt_alloc_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60
                       ENVIRONMENT "OMP_NUM_THREADS=2;OMP_WAIT_POLICY=passive")
endif()

# The installed package, used as a game would: tests/package/CMakeLists.txt.
if(NOT QUILT_SANITIZE)
  add_subdirectory(package)
endif()
