# Double-precision Bullet as one imported target, quilt::bullet_float64, with full library
# paths: Debian's BulletConfig-float64.cmake gives bare library names and a library folder,
# which would put `-L<build machine's folder>` into quilt's exported interface. Included by
# the build and by the installed quiltConfig.cmake, so both resolve the same libraries.
if(NOT TARGET quilt::bullet_float64)
  find_package(Bullet QUIET CONFIGS BulletConfig-float64.cmake)
  if(Bullet_FOUND OR BULLET_FOUND)
    set(_quilt_bullet_libs "")
    foreach(_lib IN LISTS BULLET_LIBRARIES)
      find_library(_quilt_bullet_${_lib} NAMES ${_lib}
                   HINTS "${BULLET_ROOT_DIR}/${BULLET_LIBRARY_DIRS}")
      if(NOT _quilt_bullet_${_lib})
        message(FATAL_ERROR "quilt: Bullet library ${_lib} not found (libbullet-dev, float64)")
      endif()
      list(APPEND _quilt_bullet_libs "${_quilt_bullet_${_lib}}")
    endforeach()
    add_library(quilt::bullet_float64 INTERFACE IMPORTED)
    set_target_properties(quilt::bullet_float64 PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${BULLET_ROOT_DIR}/${BULLET_INCLUDE_DIR}"
      INTERFACE_COMPILE_DEFINITIONS BT_USE_DOUBLE_PRECISION
      INTERFACE_LINK_LIBRARIES "${_quilt_bullet_libs}")
  endif()
endif()
