// FEM micro-benchmarks: the element kernel per material, full-mesh force + stiffness assembly,
// and the numeric factorization of the full-space Newton matrix for both sparse backends.
//
//   BM_ElementStiffness/<material>     compute_element(kAll) on a pool of moderately deformed
//                                      elements; items/s = elements/s.
//   BM_AssembleForcesStiffness/<mesh>  compute_forces_and_stiffness (PSD projection on) on a
//                                      perturbed configuration; items/s = tets/s.
//   BM_Factorize/<backend>/<mesh>      factorize() of A = M + h²K, h = 1/60, pinned rows and
//                                      columns replaced by identity exactly as in
//                                      systems/reference/full_space_implicit.cpp; the symbolic
//                                      analysis is done once outside the timed loop.
//
// Meshes: generated bars 2.4 × 0.8 × 0.9 m of 24×8×9 cells (10,368 tets) and 2.6 × 0.9 × 0.9 m
// of 52×18×18 cells (101,088 tets), pinned at one end like `quilt bench full` (a cube of the same
// tet count has about twice the factor fill and makes the LDLᵀ case minutes long); when the
// environment variable QUILT_BENCH_MESH names a tet mesh file, the same benchmarks run on it.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "quilt/engine/fem/box_mesh.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "quilt/engine/linalg/sparse_cholesky.hpp"

namespace quilt {
namespace {

constexpr double kStep = 1.0 / 60.0;
constexpr double kDensity = 1000.0;

Material make_material(MaterialModel model, double youngs = 1e6) {
  Material m;
  m.model = model;
  m.youngs_modulus = youngs;
  m.poisson_ratio = 0.3;
  m.density = kDensity;
  return m;
}

// ---------------------------------------------------------------------------------------------
// Element kernel

// A random F = I + G, |G_ij| <= 0.3, kept with det F in [0.6, 1.6]: stretched, sheared and
// compressed elements (the PSD projection is active on some of them).
Mat3 random_moderate_F(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  for (;;) {
    Mat3 F = Mat3::Identity();
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) F(i, j) += u(rng);
    const double J = F.determinant();
    if (J >= 0.6 && J <= 1.6) return F;
  }
}

struct ElementPool {
  std::vector<TetRest> rest;
  std::vector<Vec12> x;
};

// 256 elements (distinct rest shapes and deformations) so that no single input is cached or
// constant-folded; the loop cycles over them.
const ElementPool& element_pool() {
  static const ElementPool pool = [] {
    ElementPool p;
    std::mt19937 rng(12345);
    std::uniform_real_distribution<double> jitter(-0.15, 0.15);
    const double h = 0.01;  // 1 cm edge
    for (int e = 0; e < 256; ++e) {
      Vec3 X[4] = {Vec3(0, 0, 0), Vec3(h, 0, 0), Vec3(0, h, 0), Vec3(0, 0, h)};
      for (int a = 1; a < 4; ++a)
        for (int c = 0; c < 3; ++c) X[a][c] += h * jitter(rng);
      if (signed_tet_volume(X[0], X[1], X[2], X[3]) < 0) std::swap(X[1], X[2]);
      p.rest.push_back(compute_tet_rest(X[0], X[1], X[2], X[3]));
      const Mat3 F = random_moderate_F(rng);
      const Vec3 t(0.1, -0.2, 0.3);
      Vec12 xe;
      for (int a = 0; a < 4; ++a) xe.segment<3>(3 * a) = F * X[a] + t;
      p.x.push_back(xe);
    }
    return p;
  }();
  return pool;
}

void BM_ElementStiffness(benchmark::State& state, MaterialModel model) {
  const Material m = make_material(model);
  const ElementPool& pool = element_pool();
  const std::size_t n = pool.rest.size();
  std::size_t i = 0;
  int projected = 0;
  for (auto _ : state) {
    ElementResult r = compute_element(m, pool.rest[i], pool.x[i], kAll);
    projected += r.projected;
    benchmark::DoNotOptimize(r);
    if (++i == n) i = 0;
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
  state.counters["projected_frac"] =
      static_cast<double>(projected) / static_cast<double>(state.iterations());
}

BENCHMARK_CAPTURE(BM_ElementStiffness, stvk, MaterialModel::StVK)
    ->Unit(benchmark::kNanosecond)->MinTime(0.2);
BENCHMARK_CAPTURE(BM_ElementStiffness, corotational, MaterialModel::Corotational)
    ->Unit(benchmark::kNanosecond)->MinTime(0.2);
BENCHMARK_CAPTURE(BM_ElementStiffness, neohookean, MaterialModel::NeoHookean)
    ->Unit(benchmark::kNanosecond)->MinTime(0.2);

// ---------------------------------------------------------------------------------------------
// Mesh cases (built lazily, once per process)

struct MeshCase {
  TetMesh mesh;
  std::shared_ptr<const FemAssembly> fem;
  VecX x;          ///< perturbed configuration (3n)
  VecX force;
  SparseMat K;     ///< stiffness at x (PSD-projected)
  SparseMat A;     ///< M + h²K with pinned rows/columns replaced by identity
  int pinned_vertices = 0;
};

std::unique_ptr<MeshCase> build_case(TetMesh mesh) {
  auto c = std::make_unique<MeshCase>();
  c->mesh = std::move(mesh);
  const Mat3X& X = c->mesh.rest_positions;
  const Vec3 lo = X.rowwise().minCoeff(), hi = X.rowwise().maxCoeff();
  int axis = 0;
  (hi - lo).maxCoeff(&axis);
  const double L = (hi - lo)[axis];
  // Same scaling as `quilt bench full`: gravity strain ρgL/E = 5 %.
  c->fem = make_fem_assembly(c->mesh, make_material(MaterialModel::StVK, 20.0 * kDensity * 9.81 * L));
  const int n = c->mesh.vertex_count();

  // Rest positions plus a smooth bend along the long axis and a small random jitter.
  std::mt19937 rng(777);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double jitter = 1e-3 * L;
  c->x = c->fem->rest_x;
  for (int k = 0; k < n; ++k) {
    const double s = (X(axis, k) - lo[axis]) / L;
    c->x[3 * k + (axis + 1) % 3] -= 0.05 * L * s * s;
    for (int d = 0; d < 3; ++d) c->x[3 * k + d] += jitter * u(rng);
  }
  c->force.setZero(3 * n);
  c->K = c->fem->pattern;
  compute_forces_and_stiffness(*c->fem, c->x, c->force, c->K, /*project_psd=*/true);

  // Pins: the lowest 5 % of the long axis (as `quilt bench full`).
  std::vector<char> pinned(n, 0);
  for (int k = 0; k < n; ++k)
    if (X(axis, k) <= lo[axis] + 0.05 * L) {
      pinned[k] = 1;
      ++c->pinned_vertices;
    }

  // A = M + h²K, pinned rows and columns replaced by identity (full_space_implicit.cpp).
  const VecX mass = compute_lumped_masses(c->mesh, kDensity);
  c->A = c->fem->pattern;
  const double* kv = c->K.valuePtr();
  double* a = c->A.valuePtr();
  const int dofs = 3 * n;
  for (int col = 0; col < dofs; ++col)
    for (int p = c->A.outerIndexPtr()[col]; p < c->A.outerIndexPtr()[col + 1]; ++p) {
      const int row = c->A.innerIndexPtr()[p];
      double v = kStep * kStep * kv[p];
      if (row == col) v += mass[row / 3];
      if (pinned[row / 3] || pinned[col / 3]) v = row == col ? 1.0 : 0.0;
      a[p] = v;
    }
  return c;
}

const MeshCase* get_case(const std::string& name) {
  static std::map<std::string, std::unique_ptr<MeshCase>> cache;
  auto it = cache.find(name);
  if (it != cache.end()) return it->second.get();
  std::unique_ptr<MeshCase> c;
  if (name == "box10k") {
    c = build_case(make_box_tet_mesh(Vec3(2.4, 0.8, 0.9), 24, 8, 9));
  } else if (name == "box100k") {
    c = build_case(make_box_tet_mesh(Vec3(2.6, 0.9, 0.9), 52, 18, 18));
  } else if (name == "env") {
    const char* path = std::getenv("QUILT_BENCH_MESH");
    if (!path) return nullptr;
    Warnings w;
    auto mesh = load_tet_mesh(path, w);
    if (!mesh.ok()) {
      std::fprintf(stderr, "QUILT_BENCH_MESH: %s\n", mesh.error().to_string().c_str());
      return nullptr;
    }
    c = build_case(std::move(mesh.value()));
  } else {
    return nullptr;
  }
  return cache.emplace(name, std::move(c)).first->second.get();
}

void add_mesh_counters(benchmark::State& state, const MeshCase& c) {
  state.counters["tets"] = c.mesh.tet_count();
  state.counters["dofs"] = 3.0 * c.mesh.vertex_count();
}

// ---------------------------------------------------------------------------------------------
// Assembly

void BM_AssembleForcesStiffness(benchmark::State& state, const std::string& mesh_name) {
  const MeshCase* c = get_case(mesh_name);
  if (!c) {
    state.SkipWithError("mesh unavailable");
    return;
  }
  VecX force(c->x.size());
  SparseMat K = c->fem->pattern;
  AssemblyStats st;
  for (auto _ : state) {
    st = compute_forces_and_stiffness(*c->fem, c->x, force, K, /*project_psd=*/true);
    benchmark::DoNotOptimize(force.data());
    benchmark::DoNotOptimize(K.valuePtr());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * c->mesh.tet_count());
  add_mesh_counters(state, *c);
  state.counters["K_nnz"] = static_cast<double>(K.nonZeros());
  state.counters["clamped"] = st.clamped_elements;
}

// ---------------------------------------------------------------------------------------------
// Factorization

void BM_Factorize(benchmark::State& state, SparseBackend backend, const std::string& mesh_name) {
  const MeshCase* c = get_case(mesh_name);
  if (!c) {
    state.SkipWithError("mesh unavailable");
    return;
  }
  SparseCholesky solver(backend);
  solver.analyze(c->A);  // symbolic analysis once, outside the timed loop
  bool ok = true;
  for (auto _ : state) {
    ok = solver.factorize(c->A) && ok;
    benchmark::ClobberMemory();
  }
  if (!ok) {
    state.SkipWithError("factorize() failed: A not SPD");
    return;
  }
  add_mesh_counters(state, *c);
  state.counters["A_nnz"] = static_cast<double>(c->A.nonZeros());
  state.counters["factor_nnz"] = static_cast<double>(solver.factor_nonzeros());
  state.counters["pinned_verts"] = c->pinned_vertices;
}

// ---------------------------------------------------------------------------------------------
// Registration: the two boxes always, the QUILT_BENCH_MESH file when the variable is set.

void register_mesh_benchmarks(const std::string& label, const std::string& mesh_name) {
  benchmark::RegisterBenchmark(("BM_AssembleForcesStiffness/" + label).c_str(),
                               [mesh_name](benchmark::State& s) {
                                 BM_AssembleForcesStiffness(s, mesh_name);
                               })
      ->Unit(benchmark::kMillisecond)->MinTime(0.3);
  for (SparseBackend b : {SparseBackend::Cholmod, SparseBackend::SimplicialLdlt}) {
    benchmark::RegisterBenchmark(
        ("BM_Factorize/" + std::string(to_string(b)) + "/" + label).c_str(),
        [b, mesh_name](benchmark::State& s) { BM_Factorize(s, b, mesh_name); })
        ->Unit(benchmark::kMillisecond)->MinTime(0.3);
  }
}

[[maybe_unused]] const bool registered = [] {
  register_mesh_benchmarks("box_10k", "box10k");
  register_mesh_benchmarks("box_101k", "box100k");
  if (const char* path = std::getenv("QUILT_BENCH_MESH"); path && *path)
    register_mesh_benchmarks("env", "env");
  return true;
}();

}  // namespace
}  // namespace quilt
