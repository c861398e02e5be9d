# The installed package as a game sees it: `cmake --install` into a staging prefix, the prefix
# moved elsewhere (relocatable), then a separate project finds it with
# find_package(quilt CONFIG REQUIRED), builds against quilt::quilt with its own flags and runs.
set(pkg "${PROJECT_BINARY_DIR}/package-test")
set(script "${CMAKE_CURRENT_SOURCE_DIR}/package_test.cmake")
set(common -DQUILT_BINARY_DIR=${PROJECT_BINARY_DIR} -DPKG=${pkg}
           -DCONSUMER_SOURCE=${CMAKE_CURRENT_SOURCE_DIR}/consumer
           -DQUILT_SOURCE_DIR=${PROJECT_SOURCE_DIR} -DGENERATOR=${CMAKE_GENERATOR})

add_test(NAME package.install COMMAND ${CMAKE_COMMAND} ${common} -DSTEP=install -P ${script})
set_tests_properties(package.install PROPERTIES FIXTURES_SETUP quilt_package LABELS unit)

# Nothing of the build machine in the exported targets: no source or build folder, no -L.
add_test(NAME package.exports_are_relocatable COMMAND ${CMAKE_COMMAND} ${common} -DSTEP=exports -P ${script})

# The consumer with the compiler's default flags (every installed header compiled on its own
# there too), and with a different CPU target than the library's: -march=native when quilt is
# portable, the x86-64 baseline when quilt was built native.
if(QUILT_CPU_TARGET)
  set(cross_flags "-march=x86-64")
else()
  set(cross_flags "-march=native")
endif()
add_test(NAME package.consumer_default_flags
         COMMAND ${CMAKE_COMMAND} ${common} -DSTEP=consumer -DNAME=default -DFLAGS= -DHEADERS=ON -P ${script})
add_test(NAME package.consumer_other_cpu_target
         COMMAND ${CMAKE_COMMAND} ${common} -DSTEP=consumer -DNAME=cross "-DFLAGS=${cross_flags}" -DHEADERS=OFF -P ${script})
set_tests_properties(package.exports_are_relocatable package.consumer_default_flags
                     package.consumer_other_cpu_target
                     PROPERTIES FIXTURES_REQUIRED quilt_package LABELS unit)
set_tests_properties(package.consumer_default_flags package.consumer_other_cpu_target
                     PROPERTIES TIMEOUT 600 RESOURCE_LOCK quilt_package_build)
