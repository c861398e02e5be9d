// Writing output files so that a failure never leaves a half-written file: write PATH.tmp,
// then rename over PATH.
#pragma once
#include <string>

#include "quilt/engine/error.hpp"

namespace quilt {

Status write_file_atomic(const std::string& path, const std::string& contents);

}  // namespace quilt
