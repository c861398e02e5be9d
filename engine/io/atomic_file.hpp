// Writing output files so that nothing is lost: a failure never leaves a half-written file,
// and never replaces a good one. Contents go to a temporary file beside the target, renamed
// over it only once complete, and only onto a regular file (a device or FIFO such as
// /dev/stdout is written in place: renaming onto it would replace the node itself).
#pragma once
#include <string>

#include "quilt/engine/error.hpp"

namespace quilt {

/// PATH.tmp.<pid>: the temporary file beside `path` that this process writes.
std::string temporary_path_for(const std::string& path);

/// Empty when `path` may be written (absent, a regular file, or a device/FIFO written in
/// place); else why not (a directory, a dangling parent...).
std::string output_path_problem(const std::string& path);

/// Whether `path` exists and is not a regular file (written in place, never renamed onto).
bool is_special_file(const std::string& path);

/// Writes `contents` to `path` through temporary_path_for(path) and a rename (regular files),
/// or in place (devices, FIFOs). On error `path` is as it was.
Status write_file_atomic(const std::string& path, const std::string& contents);

/// Where a run that failed writes what it had produced for `path`: "DIR/NAME.failed.EXT"
/// ("trace.csv" → "trace.failed.csv"), so that the good output of an earlier run survives.
std::string failed_output_path(const std::string& path);

}  // namespace quilt
