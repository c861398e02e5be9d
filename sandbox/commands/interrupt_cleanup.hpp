// SIGINT/SIGTERM while an output is being written: the temporary file beside it is removed
// (the target itself is only ever replaced by a complete file, so it is as it was), then the
// signal takes its default course. Paths are held in fixed storage: a signal handler may
// neither allocate nor lock.
#pragma once
#include <string>

namespace quilt::cli {

/// Installs the handlers (once; main() calls it).
void install_interrupt_cleanup();

/// Removes `path` if the program is interrupted before forget_temporary(path). At most 8 at
/// once; longer paths than 4 KiB are not tracked.
void track_temporary(const std::string& path);
void forget_temporary(const std::string& path);

}  // namespace quilt::cli
