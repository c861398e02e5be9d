// The folder a fuzz target writes its inputs to, for the readers that take a path: one per
// process, each input overwriting the last, so a run of millions of inputs leaves no files.
#pragma once
#include <cstddef>
#include <filesystem>
#include <string_view>

namespace quilt::fuzz {

/// TMPDIR/quilt-fuzz-<pid>, created on first use and removed when the process exits. Folders
/// of earlier runs that libFuzzer killed (a crash, timeout or memory limit ends it without
/// exit handlers) are removed here too, once their process is gone.
const std::filesystem::path& temp_dir();

/// Replaces `path` with `bytes`; aborts if it cannot (a full disk would else read as an input
/// the reader rejected).
void write_file(const std::filesystem::path& path, std::string_view bytes);

}  // namespace quilt::fuzz
