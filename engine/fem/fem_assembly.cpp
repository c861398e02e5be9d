#include "quilt/engine/fem/fem_assembly.hpp"

#include "quilt/engine/error.hpp"
#include "quilt/engine/util/parallel.hpp"

#include <algorithm>
#include <numeric>

namespace quilt {

namespace {
// Elements below which a loop runs on one thread.
constexpr int kParallelMin = 2048;
}  // namespace

std::shared_ptr<const FemAssembly> make_fem_assembly(const TetMesh& mesh,
                                                     const Material& material) {
  auto fem = std::make_shared<FemAssembly>();
  fem->material = material;
  fem->tets = mesh.tets;
  fem->vertex_count = mesh.vertex_count();
  const int n = mesh.vertex_count();
  const int m = mesh.tet_count();
  const auto& X = mesh.rest_positions;
  fem->rest_x = Eigen::Map<const VecX>(X.data(), 3 * n);

  fem->rest.resize(m);
  for (int t = 0; t < m; ++t) {
    const auto& v = mesh.tets[t];
    fem->rest[t] = compute_tet_rest(X.col(v[0]), X.col(v[1]), X.col(v[2]), X.col(v[3]));
  }

  // Greedy colouring: each tet takes the lowest colour not used by a tet sharing a vertex.
  // Per vertex we keep a bitmask of colours already touching it (64 colours is far more than
  // tet meshes need: the count is bounded by the max vertex valence + 1).
  std::vector<std::uint64_t> used(n, 0);
  std::vector<int> colour_of(m, 0);
  int colour_count = 0;
  for (int t = 0; t < m; ++t) {
    std::uint64_t busy = 0;
    for (int v : mesh.tets[t]) busy |= used[v];
    int c = 0;
    while (c < 64 && (busy >> c) & 1u) ++c;
    QUILT_ASSERT(c < 64, "tet colouring needs more than 64 colours");
    colour_of[t] = c;
    colour_count = std::max(colour_count, c + 1);
    for (int v : mesh.tets[t]) used[v] |= (std::uint64_t{1} << c);
  }
  fem->colours.assign(colour_count, {});
  for (int t = 0; t < m; ++t) fem->colours[colour_of[t]].push_back(t);

  // Pattern: vertex adjacency (including self), expanded to 3×3 blocks.
  std::vector<std::vector<int>> adj(n);
  // Every vertex has its diagonal block, even one no tet uses: solvers index the diagonal of
  // each dof (mass, pins) and must find it.
  for (int a = 0; a < n; ++a) adj[a].push_back(a);
  for (const auto& tet : mesh.tets)
    for (int a : tet)
      for (int b : tet) adj[a].push_back(b);
  for (auto& row : adj) {
    std::sort(row.begin(), row.end());
    row.erase(std::unique(row.begin(), row.end()), row.end());
  }
  SparseMat P(3 * n, 3 * n);
  Eigen::VectorXi col_nnz(3 * n);
  for (int a = 0; a < n; ++a)
    for (int j = 0; j < 3; ++j) col_nnz[3 * a + j] = 3 * static_cast<int>(adj[a].size());
  P.reserve(col_nnz);
  for (int a = 0; a < n; ++a)
    for (int j = 0; j < 3; ++j)
      for (int b : adj[a])
        for (int i = 0; i < 3; ++i) P.insert(3 * b + i, 3 * a + j) = 0.0;
  P.makeCompressed();
  fem->pattern = std::move(P);

  // Columns 3a, 3a+1, 3a+2 share one structure, so one offset per vertex pair serves all three.
  fem->block_offset.resize(m);
  for (int t = 0; t < m; ++t) {
    const auto& tet = mesh.tets[t];
    for (int a = 0; a < 4; ++a) {
      const auto& row = adj[tet[a]];
      for (int b = 0; b < 4; ++b) {
        const int pos =
            static_cast<int>(std::lower_bound(row.begin(), row.end(), tet[b]) - row.begin());
        fem->block_offset[t][a * 4 + b] = 3 * pos;
      }
    }
  }
  return fem;
}

VecX compute_lumped_masses(const TetMesh& mesh, double density) {
  VecX m = VecX::Zero(mesh.vertex_count());
  const auto& X = mesh.rest_positions;
  for (const auto& t : mesh.tets) {
    const double w = std::abs(signed_tet_volume(X.col(t[0]), X.col(t[1]), X.col(t[2]), X.col(t[3])));
    for (int v : t) m[v] += density * w / 4.0;
  }
  return m;
}

double compute_elastic_energy(const FemAssembly& fem, const VecX& x) {
  // A fixed number of contiguous chunks, each summed in order and then added in chunk order:
  // the total does not depend on the thread count, and nothing is allocated (this runs in every
  // line-search trial).
  constexpr int kChunks = 64;
  const int m = static_cast<int>(fem.tets.size());
  std::array<double, kChunks> partial{};
  for_each_index_static(kChunks, m >= kParallelMin, [&](int c) {
    const int begin = static_cast<int>(static_cast<long>(m) * c / kChunks);
    const int end = static_cast<int>(static_cast<long>(m) * (c + 1) / kChunks);
    double sum = 0.0;
    for (int t = begin; t < end; ++t)
      sum += compute_element(fem.material, fem.rest[t], gather_element(fem.tets[t], x), kEnergy).energy;
    partial[c] = sum;
  });
  return std::accumulate(partial.begin(), partial.end(), 0.0);
}

namespace {

template <bool kWithStiffness>
AssemblyStats assemble(const FemAssembly& fem, const VecX& x, VecX& force, SparseMat* K,
                       bool project_psd) {
  force.setZero(3 * fem.vertex_count);
  unsigned flags = kForce | kEnergy;
  if constexpr (kWithStiffness) {
    flags |= kStiffness;
    if (project_psd) flags |= kProjectPsd;
    std::fill(K->valuePtr(), K->valuePtr() + K->nonZeros(), 0.0);
  }
  int clamped = 0, inverted = 0;
  double energy = 0.0;
  double* values = kWithStiffness ? K->valuePtr() : nullptr;
  const int* outer = kWithStiffness ? K->outerIndexPtr() : nullptr;
  for (const auto& colour : fem.colours) {
    const int count = static_cast<int>(colour.size());
    // One element: its force and stiffness scattered into this colour's disjoint vertices.
    // Small colours run serially: a parallel region costs more than a few hundred elements,
    // and far more when the cores are shared (threads spin at the barrier).
    auto element = [&](int i, double& energy_sum, int& clamped_sum, int& inverted_sum) {
      const int t = colour[i];
      const auto& tet = fem.tets[t];
      const Vec12 xe = gather_element(tet, x);
      const ElementResult r = compute_element(fem.material, fem.rest[t], xe, flags);
      energy_sum += r.energy;
      clamped_sum += r.clamped ? 1 : 0;
      inverted_sum += compute_deformation_gradient(fem.rest[t], xe).determinant() <= 0.0 ? 1 : 0;
      for (int a = 0; a < 4; ++a) force.segment<3>(3 * tet[a]) += r.force.segment<3>(3 * a);
      if constexpr (kWithStiffness) {
        for (int a = 0; a < 4; ++a)      // column block (vertex a)
          for (int b = 0; b < 4; ++b) {  // row block (vertex b)
            const int off = fem.block_offset[t][a * 4 + b];
            for (int j = 0; j < 3; ++j) {
              double* col = values + outer[3 * tet[a] + j] + off;
              for (int ii = 0; ii < 3; ++ii) col[ii] += r.stiffness(3 * b + ii, 3 * a + j);
            }
          }
      }
    };
    if (parallel_here(count >= kParallelMin)) {
#pragma omp parallel for schedule(static) reduction(+ : clamped, inverted, energy)
      for (int i = 0; i < count; ++i) element(i, energy, clamped, inverted);
    } else {
      // Summed from zero and then added, as a one-thread reduction would: the same bits.
      double e = 0.0;
      int c = 0, inv = 0;
      for (int i = 0; i < count; ++i) element(i, e, c, inv);
      energy += e;
      clamped += c;
      inverted += inv;
    }
  }
  return {clamped, inverted, energy};
}

}  // namespace

AssemblyStats compute_elastic_forces(const FemAssembly& fem, const VecX& x, VecX& force) {
  return assemble<false>(fem, x, force, nullptr, false);
}

AssemblyStats compute_forces_and_stiffness(const FemAssembly& fem, const VecX& x, VecX& force,
                                           SparseMat& stiffness, bool project_psd) {
  QUILT_ASSERT(stiffness.nonZeros() == fem.pattern.nonZeros(), "stiffness must copy the pattern");
  return assemble<true>(fem, x, force, &stiffness, project_psd);
}

}  // namespace quilt
