// Triangle-surface loading through the installed importer (quilt::io_assimp provides one) and
// OBJ writing. The core carries no importer of its own so a game that never reads surface files
// links no assimp.
#include "quilt/engine/io/surface_io.hpp"

#include <atomic>
#include <charconv>

#include "quilt/engine/io/atomic_file.hpp"

namespace quilt {
namespace {

std::atomic<SurfaceImporter> g_importer{nullptr};

void append_double(std::string& out, double v) {
  char buf[32];
  out.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);  // shortest round-trip form
}

void append_int(std::string& out, long long v) {
  char buf[24];
  out.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}

}  // namespace

void set_surface_importer(SurfaceImporter importer) { g_importer.store(importer); }

bool has_surface_importer() { return g_importer.load() != nullptr; }

Result<SurfaceMesh> load_surface_mesh(const std::string& path, Warnings& warnings) {
  const SurfaceImporter importer = g_importer.load();
  if (!importer)
    return Error{path, 0, "",
                 "cannot read triangle surface files: no importer is installed (link quilt::io_assimp "
                 "and call quilt::enable_assimp_import() once at start-up)"};
  return importer(path, warnings);
}

Status save_surface_obj(const SurfaceMesh& mesh, const std::string& path) {
  const int n = mesh.vertex_count();
  for (size_t f = 0; f < mesh.triangles.size(); ++f)
    for (int v : mesh.triangles[f])
      if (v < 0 || v >= n)
        return Error{path, 0, "",
                     "cannot save: triangle " + std::to_string(f) + " has vertex index " +
                         std::to_string(v) + " out of range"};
  std::string out;
  out.reserve(static_cast<size_t>(n) * 60 + mesh.triangles.size() * 30 + 64);
  out += "# quilt surface: ";
  append_int(out, n);
  out += " vertices, ";
  append_int(out, static_cast<long long>(mesh.triangles.size()));
  out += " triangles\n";
  for (int v = 0; v < n; ++v) {
    out += 'v';
    for (int k = 0; k < 3; ++k) out += ' ', append_double(out, mesh.positions(k, v));
    out += '\n';
  }
  for (const auto& t : mesh.triangles) {
    out += 'f';
    for (int v : t) out += ' ', append_int(out, v + 1);
    out += '\n';
  }
  return write_file_atomic(path, out);
}

}  // namespace quilt
