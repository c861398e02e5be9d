#include "tests/support/process.hpp"

#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace quilt::test {

std::string binary_dir() {
  if (const char* env = std::getenv("QUILT_BINARY_DIR")) return env;
#ifdef QUILT_TEST_BINARY_DIR
  return QUILT_TEST_BINARY_DIR;  // running the test executable directly, outside CTest
#else
  return {};
#endif
}

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

ProcResult run_program(const std::string& program, const std::string& args,
                       const std::string& scratch_dir, const std::string& env) {
  const std::string err_path = (std::filesystem::path(scratch_dir) / "stderr.txt").string();
  const std::string cmd = env + " " + shell_quote(program) + " " + args + " 2>" + shell_quote(err_path);
  ProcResult r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) r.out.append(buf, n);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.err = read_file(err_path);
  return r;
}

}  // namespace quilt::test
