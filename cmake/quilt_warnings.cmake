# Warning flags for quilt's own targets (not for dependencies).
function(quilt_set_warnings target)
  # -Wmaybe-uninitialized fires inside Eigen's AVX-512 kernels once inlined into our code.
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wno-unused-parameter
                         -Wno-maybe-uninitialized)
  if(QUILT_WARNINGS_AS_ERRORS)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
