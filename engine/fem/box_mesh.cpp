#include "quilt/engine/fem/box_mesh.hpp"

#include <algorithm>
#include <utility>

#include "quilt/engine/fem/tet_kernel.hpp"

namespace quilt {

TetMesh make_box_tet_mesh(const Vec3& size, int nx, int ny, int nz) {
  TetMesh mesh;
  mesh.source = "generated box";
  auto idx = [&](int i, int j, int k) { return (i * (ny + 1) + j) * (nz + 1) + k; };
  mesh.rest_positions.resize(3, (nx + 1) * (ny + 1) * (nz + 1));
  for (int i = 0; i <= nx; ++i)
    for (int j = 0; j <= ny; ++j)
      for (int k = 0; k <= nz; ++k)
        mesh.rest_positions.col(idx(i, j, k)) =
            Vec3(size.x() * i / nx, size.y() * j / ny, size.z() * k / nz);
  // Kuhn split: each permutation of the three axes walks from the cell's low corner to its
  // high corner; the six paths tile the cell. Cells with an odd index along an axis are
  // mirrored along it, so neighbours still agree on every face diagonal and the mesh is
  // symmetric under reflection through cell planes. (An unmirrored Kuhn mesh shares one
  // diagonal direction everywhere and couples bending in z with sideways bending in y: 17% of
  // the sag on a 20×2×2 cantilever, 0.5% once mirrored.)
  int perm[3] = {0, 1, 2};
  mesh.tets.reserve(6 * nx * ny * nz);
  for (int i = 0; i < nx; ++i)
    for (int j = 0; j < ny; ++j)
      for (int k = 0; k < nz; ++k) {
        const int base[3] = {i, j, k};
        std::sort(perm, perm + 3);
        do {
          int p[3] = {0, 0, 0};
          std::array<int, 4> t;
          auto corner = [&](const int* q) {
            int c[3];
            for (int a = 0; a < 3; ++a) c[a] = base[a] + ((base[a] & 1) ? 1 - q[a] : q[a]);
            return idx(c[0], c[1], c[2]);
          };
          t[0] = corner(p);
          for (int s = 0; s < 3; ++s) {
            p[perm[s]] += 1;
            t[s + 1] = corner(p);
          }
          const auto& X = mesh.rest_positions;
          if (signed_tet_volume(X.col(t[0]), X.col(t[1]), X.col(t[2]), X.col(t[3])) < 0)
            std::swap(t[1], t[2]);
          mesh.tets.push_back(t);
        } while (std::next_permutation(perm, perm + 3));
      }
  return mesh;
}

}  // namespace quilt
