#include "quilt/engine/fem/fem_assembly.hpp"

#include "quilt/engine/error.hpp"
#include "quilt/engine/util/parallel.hpp"

#include <algorithm>
#include <array>
#include <cstdint>
#include <numeric>

namespace quilt {

namespace {
// Elements below which a loop runs on one thread.
constexpr int kParallelMin = 2048;
// A colour's tets below which it is assembled on one thread. With the ranges taking the
// interior tets the colours are smaller: armadillo_101k's 44 hold 2,116 tets down to 4, and at
// 2,048 most ran on one thread (one domain at 40 modes, exact forces: domain_elasticity 78–80
// ms/step; 67–71 at 1,024, 66–67 at 512).
constexpr int kParallelColourMin = 512;
// A step team of more threads runs the colours through the OpenMP-free serial path.
constexpr int kMaxTeamChunks = 64;
// Tets per assembly range (FemAssembly::ranges). On armadillo_101k, ranges of 1,580 tets kept
// 24% of the tets inside one range, ranges of 8,431 (12) 55%.
constexpr int kRangeTets = 8192;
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

  // The assembly order. Mesh files need not number anything near its neighbours
  // (armadillo_101k: a tet's vertices span a median of 7,613 of its 20,275 indices), and a
  // colour's tets share no vertex by construction, so assembling colour by colour found each
  // vertex's columns of K evicted since its last tet. Along a Morton curve of the centroids a
  // vertex's tets come close together.
  std::vector<int> order(m);
  std::iota(order.begin(), order.end(), 0);
  if (m > 0) {
    const Vec3 lo = X.rowwise().minCoeff(), hi = X.rowwise().maxCoeff();
    const Vec3 scale = (1023.0 / (hi - lo).cwiseMax(1e-300).array()).matrix();
    std::vector<std::uint32_t> code(m);
    auto spread = [](std::uint32_t x) {  // 10 bits to every third of 30
      x &= 0x3ff;
      x = (x | (x << 16)) & 0x030000ff;
      x = (x | (x << 8)) & 0x0300f00f;
      x = (x | (x << 4)) & 0x030c30c3;
      x = (x | (x << 2)) & 0x09249249;
      return x;
    };
    // In [0, 1023] whatever the coordinates (a non-finite one, which load checks reject, to 0).
    auto cell = [](double q) { return static_cast<std::uint32_t>(q >= 0.0 ? (q <= 1023.0 ? q : 1023.0) : 0.0); };
    for (int t = 0; t < m; ++t) {
      const auto& v = mesh.tets[t];
      const Vec3 c = 0.25 * (X.col(v[0]) + X.col(v[1]) + X.col(v[2]) + X.col(v[3]));
      const Vec3 q = (c - lo).cwiseProduct(scale);
      code[t] = spread(cell(q.x())) | (spread(cell(q.y())) << 1) | (spread(cell(q.z())) << 2);
    }
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return code[a] < code[b]; });
  }
  // Ranges of at least kRangeTets tets (a fixed count, whatever the thread count); a tet whose
  // vertices only its own range touches goes in it. Below two ranges every tet is coloured.
  const int range_count = m >= 2 * kRangeTets ? std::min(m / kRangeTets, FemAssembly::kMaxRanges) : 0;
  std::vector<int> range_of(m, -1), first(n, range_count), last(n, -1);
  for (int i = 0; range_count > 0 && i < m; ++i) {
    const int t = order[i], k = static_cast<int>(static_cast<long>(i) * range_count / m);
    range_of[t] = k;
    for (int v : mesh.tets[t]) first[v] = std::min(first[v], k), last[v] = std::max(last[v], k);
  }
  fem->ranges.assign(range_count, {});
  std::vector<int> rest_of;  // the tets left to colour, in curve order
  for (int t : order) {
    bool inside = range_count > 0;
    for (int v : mesh.tets[t]) inside = inside && first[v] == range_of[t] && last[v] == range_of[t];
    if (inside) fem->ranges[range_of[t]].push_back(t);
    else rest_of.push_back(t);
  }
  // Greedy colouring of the rest: each tet takes the lowest colour not used by a tet sharing a
  // vertex. Per vertex we keep a bitmask of colours already touching it. The count is bounded
  // by the tets around a vertex's neighbours, and depends on the order: a shuffled 40 × 12 × 12
  // box took 60 in curve order, armadillo_101k 44; 128 are kept room for.
  constexpr int kMaxColours = 128;
  std::vector<std::array<std::uint64_t, 2>> used(n, {0, 0});
  std::vector<int> colour_of(m, 0);
  int colour_count = 0;
  for (int t : rest_of) {
    std::array<std::uint64_t, 2> busy{0, 0};
    for (int v : mesh.tets[t]) busy[0] |= used[v][0], busy[1] |= used[v][1];
    int c = 0;
    while (c < kMaxColours && (busy[c / 64] >> (c % 64)) & 1u) ++c;
    QUILT_ASSERT(c < kMaxColours, "tet colouring needs more than 128 colours");
    colour_of[t] = c;
    colour_count = std::max(colour_count, c + 1);
    for (int v : mesh.tets[t]) used[v][c / 64] |= (std::uint64_t{1} << (c % 64));
  }
  fem->colours.assign(colour_count, {});
  for (int t : rest_of) fem->colours[colour_of[t]].push_back(t);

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
  // One element: its force and stiffness scattered into vertices no concurrent element has.
  auto element = [&](int t, double& energy_sum, int& clamped_sum, int& inverted_sum) {
      const auto& tet = fem.tets[t];
      const Vec12 xe = gather_element(tet, x);
      const ElementResult r = compute_element(fem.material, fem.rest[t], xe, flags);
      energy_sum += r.energy;
      clamped_sum += r.clamped ? 1 : 0;
      inverted_sum += r.inverted ? 1 : 0;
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
  // The ranges' own tets, each range in order, their sums added in range order.
  const int ranges = static_cast<int>(fem.ranges.size());
  std::array<double, FemAssembly::kMaxRanges> range_energy{};
  std::array<int, FemAssembly::kMaxRanges> range_clamped{}, range_inverted{};
  for_each_index_static(ranges, ranges > 1, [&](int k) {  // (ranges exist only on large meshes)
    for (int t : fem.ranges[k]) element(t, range_energy[k], range_clamped[k], range_inverted[k]);
  });
  for (int k = 0; k < ranges; ++k) energy += range_energy[k], clamped += range_clamped[k], inverted += range_inverted[k];
  for (const auto& colour : fem.colours) {
    const int count = static_cast<int>(colour.size());
    // Small colours run serially: a parallel region costs more than a few hundred elements,
    // and far more when the cores are shared (threads spin at the barrier).
    StepTeam* team = StepTeam::current();
    if (team && !StepTeam::in_loop() && count >= kParallelColourMin && team->threads() <= kMaxTeamChunks) {
      // Inside a step's team (no region of its own can open there): one static chunk per
      // thread, each summed from zero, the partial sums then added in chunk order.
      const int T = team->threads();
      std::array<double, kMaxTeamChunks> e{};
      std::array<int, kMaxTeamChunks> c{}, inv{};
      for_each_index_static(T, true, [&](int k) {
        const IndexRange r = static_chunk(count, T, k);
        for (int i = r.begin; i < r.end; ++i) element(colour[i], e[k], c[k], inv[k]);
      });
      for (int k = 0; k < T; ++k) energy += e[k], clamped += c[k], inverted += inv[k];
    } else if (parallel_here(count >= kParallelColourMin)) {
#pragma omp parallel for schedule(static) reduction(+ : clamped, inverted, energy)
      for (int i = 0; i < count; ++i) element(colour[i], energy, clamped, inverted);
    } else {
      // Summed from zero and then added, as a one-thread reduction would: the same bits.
      double e = 0.0;
      int c = 0, inv = 0;
      for (int i = 0; i < count; ++i) element(colour[i], e, c, inv);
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
