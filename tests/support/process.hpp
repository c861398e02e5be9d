// Running the built programs (quilt, examples) from tests: paths, shell quoting, capture.
#pragma once
#include <string>

namespace quilt::test {

/// The build folder holding `quilt` (QUILT_BINARY_DIR under CTest, else the configured one).
std::string binary_dir();

/// `s` single-quoted for /bin/sh.
std::string shell_quote(const std::string& s);

/// Whole file as a string ("" if missing).
std::string read_file(const std::string& path);

struct ProcResult {
  int code = -1;  ///< exit status; -1 if killed by a signal
  std::string out, err;
};

/// Runs `env program args` through the shell (args already quoted as needed), capturing stdout
/// and stderr; stderr goes through `scratch_dir`/stderr.txt.
ProcResult run_program(const std::string& program, const std::string& args,
                       const std::string& scratch_dir, const std::string& env = "");

}  // namespace quilt::test
