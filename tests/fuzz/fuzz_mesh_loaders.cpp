// load_tet_mesh on fuzzed files. Input: one byte choosing the reader (byte % 3: 0 Gmsh .msh,
// 1 VegaFEM .veg, 2 TetGen), then the file; for TetGen the .node text, '\0', the .ele text.
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "fuzz_temp_dir.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"
#include "quilt/engine/io/mesh_check.hpp"
#include "quilt/engine/io/mesh_io.hpp"

namespace {

// What load_tet_mesh promises of a mesh it returns; the solvers index it without checking.
bool as_promised(const quilt::TetMesh& mesh) {
  if (quilt::detail::find_bad_vertex_index(mesh) || quilt::detail::find_zero_volume_tet(mesh)) return false;
  if (!mesh.source_vertex.empty() && mesh.source_vertex.size() != static_cast<std::size_t>(mesh.vertex_count()))
    return false;
  const quilt::Mat3X& x = mesh.rest_positions;
  for (const auto& t : mesh.tets)
    if (!(quilt::signed_tet_volume(x.col(t[0]), x.col(t[1]), x.col(t[2]), x.col(t[3])) > 0.0)) return false;
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::string_view text(reinterpret_cast<const char*>(data) + 1, size - 1);
  const auto& dir = quilt::fuzz::temp_dir();
  std::filesystem::path path;
  switch (data[0] % 3) {
    case 0:
      path = dir / "in.msh";
      quilt::fuzz::write_file(path, text);
      break;
    case 1:
      path = dir / "in.veg";
      quilt::fuzz::write_file(path, text);
      break;
    default: {
      const std::size_t split = text.find('\0');
      quilt::fuzz::write_file(dir / "in.node", text.substr(0, split));
      quilt::fuzz::write_file(dir / "in.ele", split == std::string_view::npos ? "" : text.substr(split + 1));
      path = dir / "in.ele";
    }
  }
  quilt::Warnings warnings;
  auto mesh = quilt::load_tet_mesh(path.string(), warnings);
  if (mesh.ok() && !as_promised(*mesh)) std::abort();
  return 0;
}
