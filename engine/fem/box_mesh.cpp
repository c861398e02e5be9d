#include "engine/fem/box_mesh.hpp"

#include <algorithm>
#include <utility>

#include "engine/fem/tet_kernel.hpp"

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
  // high corner; the six paths give six tets that tile the cell and match across faces.
  int perm[3] = {0, 1, 2};
  mesh.tets.reserve(6 * nx * ny * nz);
  for (int i = 0; i < nx; ++i)
    for (int j = 0; j < ny; ++j)
      for (int k = 0; k < nz; ++k) {
        std::sort(perm, perm + 3);
        do {
          int p[3] = {0, 0, 0};
          std::array<int, 4> t;
          t[0] = idx(i, j, k);
          for (int s = 0; s < 3; ++s) {
            p[perm[s]] += 1;
            t[s + 1] = idx(i + p[0], j + p[1], k + p[2]);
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
