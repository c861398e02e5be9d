// Surface → tet mesh through the TetGen program (Debian's 1.5.0 build). TetGen runs as a child
// process, not a linked library, because on bad input it aborts (it throws an uncaught int)
// rather than returning an error; a crash in a child is just an exit status here.
#include "quilt/engine/io/tetrahedralize.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <vector>

#include <Eigen/Geometry>  // cross()

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "quilt/engine/util/hash.hpp"

extern char** environ;

namespace quilt {
namespace {

namespace fs = std::filesystem;

// Bump when the command line or the post-processing changes what a given input produces, so
// old cache files are no longer hit.
constexpr std::string_view kCacheFormat = "quilt-tetrahedralize-1";
// Guard against a max_volume that would run tetgen for hours and exhaust memory.
constexpr double kMaxEstimatedTets = 2e7;

std::string number(double v) {
  char buf[32];
  return std::string(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);  // tetgen reads e±
}

std::string hex(std::uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

Error fail(const SurfaceMesh& s, std::string message) {
  return Error{s.source, 0, "", std::move(message)};
}

std::optional<Error> check_settings(const SurfaceMesh& s, const TetrahedralizeSettings& t) {
  const double q = t.max_radius_edge, a = t.min_dihedral_deg, v = t.max_volume;
  if (!std::isfinite(q) || (q != 0 && q <= 1.0))
    return fail(s, "tetrahedralize: max_radius_edge must be 0 (off) or above 1, got " + number(q));
  if (!std::isfinite(a) || a < 0 || a >= 70)
    return fail(s, "tetrahedralize: min_dihedral_deg must be in [0, 70), got " + number(a));
  if (a > 0 && q == 0)
    return fail(s,
                "tetrahedralize: min_dihedral_deg needs quality refinement (max_radius_edge > 1)");
  if (!std::isfinite(v) || v < 0)
    return fail(s, "tetrahedralize: max_volume must be 0 (off) or positive, got " + number(v));
  if (t.program.empty()) return fail(s, "tetrahedralize: no tetgen program given");
  return std::nullopt;
}

/// Volume enclosed by a closed, consistently wound surface (divergence theorem); its sign
/// follows the winding.
double enclosed_volume(const SurfaceMesh& s) {
  double v = 0;
  for (const auto& t : s.triangles)
    v += s.positions.col(t[0]).dot(s.positions.col(t[1]).cross(s.positions.col(t[2])));
  return v / 6.0;
}

std::optional<Error> check_surface(const SurfaceMesh& s) {
  const int n = s.vertex_count();
  if (s.triangles.empty()) return fail(s, "tetrahedralize: the surface has no triangles");
  if (!s.positions.allFinite()) return fail(s, "tetrahedralize: a vertex position is not finite");
  std::vector<std::pair<int, int>> edges;
  edges.reserve(3 * s.triangles.size());
  for (size_t f = 0; f < s.triangles.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int a = s.triangles[f][static_cast<size_t>(k)];
      const int b = s.triangles[f][static_cast<size_t>((k + 1) % 3)];
      if (a < 0 || a >= n)
        return fail(s, "tetrahedralize: triangle " + std::to_string(f) + " has vertex index " +
                           std::to_string(a) + " out of range");
      edges.emplace_back(std::min(a, b), std::max(a, b));
    }
  // An edge used by one triangle is a hole's rim: such a surface encloses nothing, and TetGen
  // would silently produce no tets.
  std::sort(edges.begin(), edges.end());
  size_t open = 0;
  std::pair<int, int> first_open{-1, -1};
  for (size_t i = 0; i < edges.size();) {
    size_t j = i;
    while (j < edges.size() && edges[j] == edges[i]) ++j;
    if (j - i == 1 && open++ == 0) first_open = edges[i];
    i = j;
  }
  if (open > 0)
    return fail(s, "tetrahedralize: the surface is not closed: " + std::to_string(open) +
                       " edges belong to only one triangle (the first joins vertices " +
                       std::to_string(first_open.first) + " and " +
                       std::to_string(first_open.second) + ")");
  return std::nullopt;
}

/// TetGen .smesh: 0-based nodes inline, one triangular facet per surface triangle, no holes
/// or regions. Shortest round-trip decimals, so TetGen sees the exact input coordinates.
std::string smesh_text(const SurfaceMesh& s) {
  std::string out;
  out.reserve(static_cast<size_t>(s.vertex_count()) * 64 + s.triangles.size() * 32 + 64);
  out += std::to_string(s.vertex_count()) + " 3 0 0\n";
  for (int v = 0; v < s.vertex_count(); ++v) {
    out += std::to_string(v);
    for (int k = 0; k < 3; ++k) out += ' ', out += number(s.positions(k, v));
    out += '\n';
  }
  out += std::to_string(s.triangles.size()) + " 0\n";
  for (const auto& t : s.triangles)
    out += "3 " + std::to_string(t[0]) + ' ' + std::to_string(t[1]) + ' ' + std::to_string(t[2]) +
           '\n';
  out += "0\n0\n";
  return out;
}

/// A fresh folder under the system temp dir, removed with everything in it on destruction.
struct TempDir {
  fs::path path;
  TempDir() {
    std::error_code ec;
    fs::path base = fs::temp_directory_path(ec);
    if (ec) base = "/tmp";
    std::string templ = (base / "quilt-tetgen-XXXXXX").string();
    if (::mkdtemp(templ.data())) path = templ;
  }
  ~TempDir() {
    std::error_code ec;
    if (!path.empty()) fs::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
};

struct ProgramRun {
  int spawn_error = 0;  ///< errno from posix_spawnp (ENOENT: not installed), 0 if it ran
  int exit_code = -1;   ///< exit status if it exited
  int signal = 0;       ///< signal that killed it, 0 if it exited
  bool ok() const { return spawn_error == 0 && signal == 0 && exit_code == 0; }
};

/// Runs `argv` (argv[0] looked up on PATH) in `dir` without a shell, stdin from /dev/null,
/// stdout and stderr to `log`, and waits for it.
ProgramRun run_program(const std::vector<std::string>& args, const fs::path& dir,
                       const fs::path& log) {
  ProgramRun run;
  // Opened here, not in the child, so a spawn error can only be about the program itself.
  const int null_fd = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
  const int log_fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (null_fd < 0 || log_fd < 0) {
    run.spawn_error = errno;
    if (null_fd >= 0) ::close(null_fd);
    if (log_fd >= 0) ::close(log_fd);
    return run;
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, null_fd, 0);
  posix_spawn_file_actions_adddup2(&actions, log_fd, 1);
  posix_spawn_file_actions_adddup2(&actions, log_fd, 2);
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 29))
  // When TetGen aborts, a core file (if enabled) lands in the temp dir, not the caller's cwd.
  posix_spawn_file_actions_addchdir_np(&actions, dir.c_str());
#endif
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  run.spawn_error = posix_spawnp(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  ::close(null_fd);
  ::close(log_fd);
  if (run.spawn_error != 0) return run;
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) {
      run.spawn_error = errno;
      return run;
    }
  }
  if (WIFSIGNALED(status)) run.signal = WTERMSIG(status);
  if (WIFEXITED(status)) run.exit_code = WEXITSTATUS(status);
  return run;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// The last `max_lines` non-empty lines of a log, indented, for an error message.
std::string tail_lines(const std::string& text, size_t max_lines) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (line.find_first_not_of(" \t\r") != std::string::npos) lines.push_back(line);
  std::string out;
  for (size_t i = lines.size() > max_lines ? lines.size() - max_lines : 0; i < lines.size(); ++i)
    out += "\n  " + lines[i].substr(0, 200);
  return out.empty() ? "\n  (empty)" : out;
}

std::string describe_failure(const ProgramRun& run) {
  if (run.signal != 0) {
    const char* name = strsignal(run.signal);
    return "tetgen was killed by signal " + std::to_string(run.signal) + " (" +
           (name ? name : "?") + ")";
  }
  if (run.exit_code != 0) return "tetgen exited with status " + std::to_string(run.exit_code);
  return "tetgen wrote no tetrahedra";
}

/// `path` replaced by `name` in every message, since the temporary files are gone by the time
/// anyone reads them.
void rename_in(std::string& s, const std::string& path, const std::string& name) {
  for (size_t at = s.find(path); at != std::string::npos; at = s.find(path, at + name.size()))
    s.replace(at, path.size(), name);
}

std::uint64_t cache_key(const SurfaceMesh& s, const TetrahedralizeSettings& t) {
  Hasher h;
  h.string(kCacheFormat).matrix(s.positions).vector(s.triangles);
  h.value(t.max_radius_edge)
      .value(t.min_dihedral_deg)
      .value(t.max_volume)
      .value(t.preserve_surface);
  return h.digest();
}

}  // namespace

Result<TetMesh> tetrahedralize_surface(const SurfaceMesh& surface,
                                       const TetrahedralizeSettings& settings,
                                       const std::string& cache_dir, Warnings& warnings,
                                       bool* cache_hit) {
  if (cache_hit) *cache_hit = false;
  if (auto e = check_settings(surface, settings)) return *e;
  if (auto e = check_surface(surface)) return *e;
  const std::string name = surface.source.empty() ? "surface" : surface.source;
  if (settings.max_volume > 0) {
    const double estimate = std::abs(enclosed_volume(surface)) / settings.max_volume;
    if (estimate > kMaxEstimatedTets)
      return fail(surface, "tetrahedralize: max_volume " + number(settings.max_volume) +
                               " would make about " + number(std::round(estimate)) +
                               " tets (over " + number(kMaxEstimatedTets) + ")");
  }

  // ---- cache lookup ----
  std::string cache_path;
  if (!cache_dir.empty()) {
    cache_path = (fs::path(cache_dir) / (hex(cache_key(surface, settings)) + ".tet.msh")).string();
    std::error_code ec;
    if (fs::exists(cache_path, ec)) {
      Warnings w;
      auto cached = load_tet_mesh(cache_path, w);
      if (cached.ok()) {
        warnings.insert(warnings.end(), w.begin(), w.end());
        cached->source = surface.source;
        if (cache_hit) *cache_hit = true;
        return cached;
      }
      warnings.push_back(cache_path + ": unreadable cache file, tetrahedralizing again (" +
                         cached.error().to_string() + ")");
    }
  }

  // ---- run tetgen ----
  TempDir work;
  if (work.path.empty())
    return fail(surface, std::string("tetrahedralize: cannot create a temporary folder: ") +
                             std::strerror(errno));
  const fs::path input = work.path / "surface.smesh";
  if (Status s = write_file_atomic(input.string(), smesh_text(surface)); !s.ok())
    return fail(surface, "tetrahedralize: cannot write tetgen's input: " + s.error().to_string());

  // -p: mesh the surface (a PLC); -q: quality bound; -a: volume bound; -Y: keep the surface
  // triangles; -z: 0-based output; -Q: quiet.
  std::string switches = "-p";
  if (settings.max_radius_edge > 0) {
    switches += "q" + number(settings.max_radius_edge);
    if (settings.min_dihedral_deg > 0) switches += "/" + number(settings.min_dihedral_deg);
  }
  if (settings.max_volume > 0) switches += "a" + number(settings.max_volume);
  if (settings.preserve_surface) switches += "Y";
  switches += "zQ";
  std::string program = settings.program;
  if (program.find('/') != std::string::npos) {  // relative to our cwd, not the work dir
    std::error_code abs_ec;
    const fs::path abs = fs::absolute(program, abs_ec);
    if (!abs_ec) program = abs.string();
  }

  const fs::path log = work.path / "tetgen.log";
  const ProgramRun run = run_program({program, switches, input.string()}, work.path, log);
  if (run.spawn_error == ENOENT)
    return fail(surface,
                (settings.program == "tetgen" ? std::string("tetgen")
                                              : "tetgen program '" + settings.program + "'") +
                    " not found; install it (Debian: apt-get install tetgen)");
  if (run.spawn_error != 0)
    return fail(surface, "cannot run " + settings.program + ": " + std::strerror(run.spawn_error));

  const fs::path ele = work.path / "surface.1.ele";
  std::error_code ec;
  if (!run.ok() || !fs::exists(ele, ec)) {
    std::string message = "tetgen could not tetrahedralize the surface: " + describe_failure(run);
    std::string log_text = read_text(log);
    rename_in(log_text, input.string(), name);
    message += "; tetgen log (last lines):" + tail_lines(log_text, 12);
    // Quiet TetGen 1.5 dies without saying why; its -d pass names self-intersections, the
    // usual cause.
    const fs::path diag_log = work.path / "tetgen-d.log";
    const ProgramRun diag = run_program({program, "-dz", input.string()}, work.path, diag_log);
    if (diag.spawn_error == 0) {
      std::string found;
      std::istringstream in(read_text(diag_log));
      int pairs = 0;
      for (std::string line; std::getline(in, line);) {
        if (line.rfind("!!", 0) == 0) found += "\n  " + line.substr(0, 200);  // "!! Found N ..."
        if (line.find(" intersects ") == std::string::npos || pairs++ >= 3) continue;
        // "Facet #i intersects facet #j at triangles:" and, on the next line, their vertices.
        std::string vertices;
        std::getline(in, vertices);
        const size_t at = vertices.find_first_not_of(' ');
        found += "\n  " + line.substr(line.find_first_not_of(' '), 200) + ' ' +
                 (at == std::string::npos ? std::string() : vertices.substr(at, 200));
      }
      if (!found.empty()) message += "\ntetgen -d (self-intersection check) says:" + found;
    }
    return fail(surface, message);
  }

  Warnings w;
  auto loaded = load_tet_mesh(ele.string(), w);
  if (!loaded.ok()) {
    std::string why = loaded.error().to_string();
    rename_in(why, work.path.string(), "tetgen output");
    return fail(surface, "tetrahedralize: cannot read tetgen's output: " + why);
  }
  const std::string output_name = name + " (tetgen output)";
  for (std::string& s : w) {
    rename_in(s, ele.string(), output_name);
    rename_in(s, (work.path / "surface.1.node").string(), output_name);
    rename_in(s, work.path.string(), output_name);
    warnings.push_back(std::move(s));
  }
  TetMesh mesh = std::move(loaded).value();
  mesh.source = surface.source;

  if (!cache_path.empty()) {
    std::error_code dir_ec;
    fs::create_directories(cache_dir, dir_ec);  // failure shows up as the save's error
    if (Status s = save_tet_mesh_msh(mesh, cache_path); !s.ok())
      warnings.push_back("cannot write tet mesh cache: " + s.error().to_string());
  }
  return mesh;
}

}  // namespace quilt
