#include "systems/bake/basis_construction.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <set>

#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/fem/modal_analysis.hpp"
#include "quilt/engine/linalg/sparse_cholesky.hpp"
#include "quilt/engine/util/hash.hpp"

namespace quilt {
namespace {

constexpr double kShift = 1e-4;  // free-body regularisation of K, relative to λ₁ (see below)

// Rigid modes of a vertex set about its mass centre, M-orthonormal (3n × 6).
MatX rigid_modes(const Mat3X& X, const VecX& mass) {
  const int n = static_cast<int>(X.cols());
  const Vec3 com = (X * mass) / mass.sum();
  MatX P = MatX::Zero(3 * n, 6);
  for (int k = 0; k < n; ++k) {
    const Vec3 r = X.col(k) - com;
    for (int a = 0; a < 3; ++a) {
      P(3 * k + a, a) = 1.0;
      P.block<3, 1>(3 * k, 3 + a) = Vec3::Unit(a).cross(r);
    }
  }
  // Gram–Schmidt in the M inner product (translations and rotations about the centre are
  // already M-orthogonal; rotations among themselves only when the inertia is diagonal).
  const VecX m3 = mass.replicate(1, 3).transpose().reshaped();
  for (int c = 0; c < 6; ++c) {
    for (int d = 0; d < c; ++d) P.col(c) -= P.col(d) * (P.col(d).cwiseProduct(m3).dot(P.col(c)));
    P.col(c) /= std::sqrt(P.col(c).cwiseProduct(m3).dot(P.col(c)));
  }
  return P;
}

VecX dof_masses(const VecX& mass) { return mass.replicate(1, 3).transpose().reshaped(); }

// A mesh made of some tets of `mesh`, with its vertices renumbered in ascending global order.
struct SubMesh {
  TetMesh mesh;
  std::vector<int> global;   // local → global vertex
  std::vector<int> local;    // global → local, −1 if absent
};

SubMesh make_submesh(const TetMesh& mesh, const std::vector<int>& tets) {
  SubMesh s;
  std::set<int> verts;
  for (int t : tets)
    for (int v : mesh.tets[t]) verts.insert(v);
  s.global.assign(verts.begin(), verts.end());
  s.local.assign(mesh.vertex_count(), -1);
  for (std::size_t i = 0; i < s.global.size(); ++i) s.local[s.global[i]] = static_cast<int>(i);
  s.mesh.rest_positions.resize(3, static_cast<Eigen::Index>(s.global.size()));
  for (std::size_t i = 0; i < s.global.size(); ++i) s.mesh.rest_positions.col(i) = mesh.rest_positions.col(s.global[i]);
  for (int t : tets) {
    std::array<int, 4> e;
    for (int a = 0; a < 4; ++a) e[a] = s.local[mesh.tets[t][a]];
    s.mesh.tets.push_back(e);
  }
  s.mesh.source = mesh.source;
  return s;
}


// 6 × (free pieces − 1) for a free mesh, 6 × (pieces without a pinned vertex) when pinned.
int count_extra_rigid_modes(const TetMesh& mesh, const std::vector<char>& pinned) {
  const int n = mesh.vertex_count();
  std::vector<int> parent(n);
  for (int i = 0; i < n; ++i) parent[i] = i;
  auto find = [&](int a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  };
  for (const auto& t : mesh.tets)
    for (int a = 1; a < 4; ++a) parent[find(t[a])] = find(t[0]);
  std::vector<char> is_root_used(n, 0), root_pinned(n, 0);
  for (const auto& t : mesh.tets) is_root_used[find(t[0])] = 1;
  bool any_pin = false;
  for (int v = 0; v < n; ++v)
    if (!pinned.empty() && pinned[v]) root_pinned[find(v)] = 1, any_pin = true;
  int pieces = 0, free_pieces = 0;
  for (int v = 0; v < n; ++v)
    if (is_root_used[v]) {
      ++pieces;
      free_pieces += root_pinned[v] ? 0 : 1;
    }
  return any_pin ? 6 * free_pieces : 6 * std::max(0, pieces - 1);
}

}  // namespace

SandwichData compute_sandwich_terms(const MatX& U, const Mat3X& X_hat, const VecX& mass) {
  const int n = static_cast<int>(X_hat.cols());
  const int r = static_cast<int>(U.cols());
  SandwichData sw;
  for (int a = 0; a < 3; ++a) {
    sw.s[a] = VecX::Zero(r);
    sw.S[a] = MatX::Zero(r, r);
    for (int b = 0; b < 3; ++b) {
      sw.t[a][b] = VecX::Zero(r);
      sw.T[a][b] = MatX::Zero(r, r);
    }
  }
  for (int k = 0; k < n; ++k) {
    const auto Uk = U.middleRows<3>(3 * k);  // 3 × r
    const Vec3 x = X_hat.col(k);
    const double m = mass[k];
    for (int a = 0; a < 3; ++a) {
      const Mat3 Ea = skew(Vec3::Unit(a));
      sw.s[a].noalias() += m * Uk.transpose() * (Ea * x);
      sw.S[a].noalias() += m * Uk.transpose() * (Ea * Uk);
      for (int b = 0; b < 3; ++b) {
        const Mat3 Eab = Ea * skew(Vec3::Unit(b));
        sw.t[a][b].noalias() += m * Uk.transpose() * (Eab * x);
        sw.T[a][b].noalias() += m * Uk.transpose() * (Eab * Uk);
      }
    }
  }
  return sw;
}

namespace {
thread_local WholeBodyPoolReuse* innermost_pool_reuse = nullptr;
}  // namespace

WholeBodyPoolReuse::WholeBodyPoolReuse() : outer_(innermost_pool_reuse) { innermost_pool_reuse = this; }
WholeBodyPoolReuse::~WholeBodyPoolReuse() { innermost_pool_reuse = outer_; }
WholeBodyPoolReuse* WholeBodyPoolReuse::current() { return innermost_pool_reuse; }

const WholeBodyPoolReuse::Entry* WholeBodyPoolReuse::find(std::uint64_t key, int vertices, int linear_modes) {
  for (const Entry& e : entries_)
    if (e.key == key && e.vertices == vertices && e.linear_modes == linear_modes) return ++reused_, &e;
  return nullptr;
}

Result<ModePool> compute_mode_pool(const TetMesh& mesh, const Material& material,
                                   const VecX& vertex_mass, const std::vector<char>& pinned,
                                   int linear_modes, bool derivatives, Warnings& warnings,
                                   bool spin_responses) {
  const int n = mesh.vertex_count();
  const auto fem = make_fem_assembly(mesh, material);
  // A mesh in several pieces (a domain's own elements can be) has six more zero modes per free
  // piece beyond the first: relative rigid motions, not deformation. Ask for that many more
  // modes and drop them; they would also make λ₁ = 0 and the scaling λ₁/λ_i meaningless.
  const int extra_zero = count_extra_rigid_modes(mesh, pinned);
  auto modal = compute_modes(*fem, vertex_mass, pinned, linear_modes + extra_zero, warnings);
  if (!modal.ok()) return modal.error();
  ModePool pool;
  MatX null_modes;  // the dropped zero modes (M-orthonormal)
  if (extra_zero > 0) {
    warnings.push_back("the mesh is in several pieces: " + std::to_string(extra_zero) +
                       " relative rigid modes are left out of the basis");
    null_modes = modal->modes.leftCols(extra_zero);
  }
  pool.eigenvalues = modal->eigenvalues.tail(linear_modes);
  pool.linear_modes = modal->modes.rightCols(linear_modes);
  const int L = static_cast<int>(pool.eigenvalues.size());
  const double lambda1 = pool.eigenvalues[0];
  const int spin_columns = derivatives && spin_responses ? 6 : 0;
  const int P = (derivatives ? L + L * (L + 1) / 2 : L) + spin_columns;
  pool.Y.resize(3 * n, P);
  for (int i = 0; i < L; ++i) pool.Y.col(i) = pool.linear_modes.col(i) * (lambda1 / pool.eigenvalues[i]);
  if (!derivatives) return pool;

  const bool free_body =
      std::none_of(pinned.begin(), pinned.end(), [](char c) { return c != 0; });
  const VecX m3 = dof_masses(vertex_mass);
  VecX f;
  SparseMat K0 = fem->pattern;
  compute_forces_and_stiffness(*fem, fem->rest_x, f, K0, /*project_psd=*/false);

  // Solver for K Φ = b. Free: K + σM with σ = 1e-4 λ₁, then one step of iterative refinement
  // against K itself, which leaves the elastic components off by (σ/λ)² ≤ 1e-8; the null-space
  // components are projected out. (σ = 1e-6 λ₁ without refinement failed to factor on a domain
  // of armadillo_4k in four pieces: 24 near-zero pivots at 1e-12 of the largest.) Pinned: K with
  // pinned rows and columns replaced by identity.
  SparseMat A = K0;
  std::vector<char> pinned_dof(3 * n, 0);
  if (!free_body)
    for (int k = 0; k < n; ++k)
      if (pinned[k]) pinned_dof[3 * k] = pinned_dof[3 * k + 1] = pinned_dof[3 * k + 2] = 1;
  for (int c = 0; c < A.outerSize(); ++c)
    for (SparseMat::InnerIterator it(A, c); it; ++it) {
      if (free_body) {
        if (it.row() == c) it.valueRef() += kShift * lambda1 * m3[c];
      } else if (pinned_dof[it.row()] || pinned_dof[c]) {
        it.valueRef() = it.row() == c ? 1.0 : 0.0;
      }
    }
  SparseCholesky solver(SparseBackend::Auto);
  if (!solver.factorize(A)) return Error{mesh.source, 0, "", "modal derivatives: stiffness could not be factored"};
  MatX Pr;
  if (free_body) Pr = rigid_modes(mesh.rest_positions, vertex_mass);

  // A load with no component on the null space (free: the rigid modes; pinned: no pinned rows).
  auto rhs = [&](VecX b) {
    if (free_body) b -= (m3.asDiagonal() * Pr) * (Pr.transpose() * b);
    else
      for (int d = 0; d < 3 * n; ++d)
        if (pinned_dof[d]) b[d] = 0.0;
    if (null_modes.cols() > 0) b -= (m3.asDiagonal() * null_modes) * (null_modes.transpose() * b);
    return b;
  };
  auto project = [&](VecX& x) {
    if (free_body) x -= Pr * (Pr.transpose() * m3.cwiseProduct(x));
    if (null_modes.cols() > 0) x -= null_modes * (null_modes.transpose() * m3.cwiseProduct(x));
  };
  auto solve = [&](const VecX& b) {
    VecX x = solver.solve(b);
    project(x);
    if (free_body) {
      VecX r = b - K0 * x;
      r -= (m3.asDiagonal() * Pr) * (Pr.transpose() * r);
      if (null_modes.cols() > 0) r -= (m3.asDiagonal() * null_modes) * (null_modes.transpose() * r);
      x += solver.solve(r);
      project(x);
    }
    return x;
  };

  // ∂K/∂ψ_i by central differences of the stiffness, step so the largest vertex moves 1e-5 of
  // the mesh diagonal (error O(ε²) against round-off O(u/ε)).
  const double diag = (mesh.rest_positions.rowwise().maxCoeff() - mesh.rest_positions.rowwise().minCoeff()).norm();
  SparseMat Kp = fem->pattern, Km = fem->pattern;
  int col = L;
  for (int i = 0; i < L; ++i) {
    const VecX& psi = pool.linear_modes.col(i);
    const double eps = 1e-5 * diag / psi.cwiseAbs().maxCoeff();
    compute_forces_and_stiffness(*fem, fem->rest_x + eps * psi, f, Kp, false);
    compute_forces_and_stiffness(*fem, fem->rest_x - eps * psi, f, Km, false);
    for (int j = i; j < L; ++j) {
      const VecX& psj = pool.linear_modes.col(j);
      const VecX b = rhs(-(Kp * psj - Km * psj) / (2.0 * eps));
      pool.Y.col(col++) = solve(b) * (lambda1 * lambda1 / (pool.eigenvalues[i] * pool.eigenvalues[j]));
    }
  }
  if (spin_columns == 0) return pool;

  // Spin responses: K⁺ m_k A x_k for the six symmetric A (the centrifugal load of a spin ω
  // about n is ω² m_k (I − nnᵀ) x_k, and every symmetric A is a sum of such). A thrown body's
  // stretch is its response to these loads; it is mostly axial and therefore high in the
  // spectrum, where 20 modes and their derivatives leave it short (a 3-domain bar at 40 rad/s
  // stretched 12% less than the full mesh). One common scale, so the largest has the M-norm of
  // the first linear mode: the PCA ranks them by size against the modes and among themselves.
  const Vec3 c = mesh.rest_positions * vertex_mass / vertex_mass.sum();
  const int first = col;
  double largest = 0.0;
  for (int a = 0; a < 3; ++a)
    for (int b = a; b < 3; ++b) {
      Mat3 A = Mat3::Zero();
      A(a, b) = A(b, a) = 1.0;
      VecX load(3 * n);
      for (int k = 0; k < n; ++k) load.segment<3>(3 * k) = vertex_mass[k] * (A * (mesh.rest_positions.col(k) - c));
      load = rhs(load);
      const VecX x = solve(load);
      largest = std::max(largest, std::sqrt(x.dot(m3.cwiseProduct(x))));
      pool.Y.col(col++) = x;
    }
  if (largest > 0.0) pool.Y.middleCols(first, spin_columns) /= largest;
  return pool;
}

DomainBasis full_space_domain_basis(const std::vector<int>& vertices, const VecX& vertex_mass,
                                    const std::vector<char>& pinned) {
  const int nd = static_cast<int>(vertices.size());
  int free_dofs = 0;
  for (int v : vertices) free_dofs += !pinned.empty() && pinned[v] ? 0 : 3;
  auto basis = std::make_shared<BasisData>();
  basis->U = MatX::Zero(3 * nd, free_dofs);
  for (int k = 0, j = 0; k < nd; ++k)
    if (pinned.empty() || !pinned[vertices[k]])
      for (int a = 0; a < 3; ++a) basis->U(3 * k + a, j++) = 1.0 / std::sqrt(vertex_mass[vertices[k]]);
  DomainBasis out;
  out.basis = std::move(basis);
  out.sandwich = std::make_shared<SandwichData>(compute_sandwich_terms(MatX::Zero(3 * nd, 0), Mat3X::Zero(3, nd), VecX::Zero(nd)));
  return out;
}

bool spin_modes_apply(const BasisSettings& settings, const std::vector<char>& pinned) {
  // Free bodies only: a pinned body turns about its pins, whose centrifugal load also has a
  // uniform part ω²M(I − nnᵀ)(c − p) that these six responses do not hold.
  return settings.spin_modes &&
         (settings.method == BasisMethod::InterfaceAware || settings.method == BasisMethod::FreeInterface) &&
         std::none_of(pinned.begin(), pinned.end(), [](char c) { return c != 0; });
}

int pool_linear_modes(const BasisSettings& settings, int max_modes) {
  const bool derivatives = settings.method != BasisMethod::Linear;
  int L = settings.linear_modes;
  while ((derivatives ? L + L * (L + 1) / 2 : L) < max_modes) ++L;
  return L;
}

Result<std::vector<DomainBasis>> build_domain_bases(const TetMesh& mesh, const Material& material,
                                                    const VecX& vertex_mass,
                                                    const std::vector<char>& pinned,
                                                    const PartitionData& partition,
                                                    const BasisSettings& settings,
                                                    Warnings& warnings,
                                                    const BakeProgress& progress,
                                                    const PoolSource* pool_source) {
  const int d_count = partition.domain_count();
  for (const auto& [dom, m] : settings.domain_modes)
    if (dom >= d_count)
      return Error{"", 0, "basis.domain", "mode override for domain " + std::to_string(dom) +
                                              ", but the partition has " + std::to_string(d_count) + " domains"};
  const bool derivatives = settings.method != BasisMethod::Linear;
  auto report = [&](const std::string& what, double frac) {
    if (progress) progress(what, frac);
  };
  auto modes_of = [&](int d) {
    int r = settings.modes;
    for (const auto& [dom, m] : settings.domain_modes)
      if (dom == d) r = m;
    return r;
  };
  // The pool must hold the largest per-domain count.
  int max_modes = settings.modes;
  for (const auto& [dom, m] : settings.domain_modes) max_modes = std::max(max_modes, m);
  const int linear_modes =
      settings.method == BasisMethod::Complete ? settings.linear_modes : pool_linear_modes(settings, max_modes);
  const std::vector<char> no_pins(mesh.vertex_count(), 0);
  const std::vector<char>& pins = pinned.empty() ? no_pins : pinned;
  const bool spin = spin_modes_apply(settings, pins);

  // The whole-body pool, shared by every domain (interface-aware, whole region, and linear).
  // Read through a pointer: the pool a reuse scope keeps is not copied (65 MB on armadillo_101k).
  ModePool own_pool;
  const ModePool* whole = &own_pool;
  const bool use_whole = settings.method == BasisMethod::Linear ||
                         (settings.method == BasisMethod::InterfaceAware && settings.region == BasisRegion::Whole);
  if (use_whole) {
    report("whole-body modes and derivatives", 0.0);
    WholeBodyPoolReuse* reuse = pool_source ? nullptr : WholeBodyPoolReuse::current();
    std::uint64_t key = 0;
    if (reuse) {
      Hasher h;
      h.matrix(mesh.rest_positions).vector(mesh.tets).value(static_cast<int>(material.model));
      h.value(material.youngs_modulus).value(material.poisson_ratio).value(material.density);
      h.matrix(vertex_mass).vector(pins).value(linear_modes).value(derivatives).value(spin);
      key = h.digest();
    }
    if (const WholeBodyPoolReuse::Entry* kept = reuse ? reuse->find(key, mesh.vertex_count(), linear_modes) : nullptr) {
      whole = &kept->pool;
      warnings.insert(warnings.end(), kept->warnings.begin(), kept->warnings.end());
    } else {
      Warnings made;
      auto pool = pool_source
                      ? compute_mode_pool(*pool_source->mesh, material, *pool_source->vertex_mass,
                                          *pool_source->pinned, linear_modes, derivatives, made, spin)
                      : compute_mode_pool(mesh, material, vertex_mass, pins, linear_modes, derivatives, made, spin);
      warnings.insert(warnings.end(), made.begin(), made.end());
      if (!pool.ok()) return pool.error();
      own_pool = std::move(pool.value());
      if (reuse) whole = &reuse->keep({key, mesh.vertex_count(), linear_modes, std::move(own_pool), std::move(made)}).pool;
    }
  }

  std::vector<DomainBasis> out(d_count);
  for (int d = 0; d < d_count; ++d) {
    const DomainInfo& dom = partition.domains[d];
    const int nd = static_cast<int>(dom.vertices.size());
    const std::string name = "domain " + std::to_string(d);
    report(name, static_cast<double>(d) / d_count);

    // Local rest coordinates and masses.
    Mat3X X_hat(3, nd);
    VecX m(nd);
    for (int k = 0; k < nd; ++k) {
      X_hat.col(k) = mesh.rest_positions.col(dom.vertices[k]) - dom.rest_com;
      m[k] = vertex_mass[dom.vertices[k]];
    }
    if (dom.full_space) {
      // No rigid projection (its frame stays at rest) and no PCA: the mode overrides do not apply.
      out[d] = full_space_domain_basis(dom.vertices, vertex_mass, pins);
      continue;
    }
    if (modes_of(d) == 0) {
      // A rigid domain: no deformation columns; its frame's rigid motion is all it has.
      auto basis = std::make_shared<BasisData>();
      basis->U = MatX::Zero(3 * nd, 0);
      out[d].sandwich = std::make_shared<SandwichData>(compute_sandwich_terms(basis->U, X_hat, m));
      out[d].basis = std::move(basis);
      continue;
    }

    // Pool rows for this domain's vertices (zero for vertices outside the pool's mesh).
    MatX Yd;
    if (settings.method == BasisMethod::Complete) {
      // Every motion of the domain (pinned vertices held): the PCA below keeps all of it.
      Yd = MatX::Identity(3 * nd, 3 * nd);
      for (int k = 0; k < nd; ++k)
        if (pins[dom.vertices[k]]) Yd.middleCols<3>(3 * k).setZero();
    } else if (use_whole) {
      Yd.resize(3 * nd, whole->Y.cols());
      for (int k = 0; k < nd; ++k) {
        const int v = pool_source ? (*pool_source->vertex)[dom.vertices[k]] : dom.vertices[k];
        Yd.middleRows<3>(3 * k) = whole->Y.middleRows<3>(3 * v);
      }
    } else {
      std::vector<int> tets = dom.elements;
      if (settings.method == BasisMethod::InterfaceAware) {
        // Own elements + the coupling layer + one ring of neighbour elements.
        std::vector<char> near(mesh.vertex_count(), 0);
        for (int v : dom.vertices) near[v] = 1;
        for (int t : partition.coupling_elements) {
          bool touches = false;
          for (int v : mesh.tets[t]) touches = touches || partition.domain_of_vertex[v] == d;
          if (touches)
            for (int v : mesh.tets[t]) near[v] = 1;
        }
        tets.clear();
        for (int t = 0; t < mesh.tet_count(); ++t) {
          bool touches = false;
          for (int v : mesh.tets[t]) touches = touches || near[v];
          if (touches) tets.push_back(t);
        }
      }
      SubMesh sub = make_submesh(mesh, tets);
      VecX sub_mass(sub.global.size());
      std::vector<char> sub_pins(sub.global.size(), 0);
      for (std::size_t i = 0; i < sub.global.size(); ++i) {
        sub_mass[i] = vertex_mass[sub.global[i]];
        sub_pins[i] = pins[sub.global[i]];
      }
      Warnings w;
      auto pool = compute_mode_pool(sub.mesh, material, sub_mass, sub_pins, linear_modes, derivatives, w, spin);
      for (auto& s : w) warnings.push_back(name + ": " + s);
      if (!pool.ok()) {
        Error e = pool.error();
        e.message = name + ": " + e.message;
        return e;
      }
      Yd = MatX::Zero(3 * nd, pool->Y.cols());
      int orphans = 0;
      for (int k = 0; k < nd; ++k) {
        const int l = sub.local[dom.vertices[k]];
        if (l < 0) ++orphans;
        else Yd.middleRows<3>(3 * k) = pool->Y.middleRows<3>(3 * l);
      }
      if (orphans > 0)
        warnings.push_back(name + ": " + std::to_string(orphans) +
                           " vertices belong to no own element; they follow the frame rigidly");
    }

    const VecX m3 = dof_masses(m);
    const VecX w = m3.cwiseSqrt();
    MatX Pr;
    if (!dom.anchored) {
      Pr = rigid_modes(X_hat, m);
      Yd -= Pr * (Pr.transpose() * (m3.asDiagonal() * Yd));
    }

    // Mass-weighted PCA.
    Eigen::BDCSVD<MatX> svd(w.asDiagonal() * Yd, Eigen::ComputeThinU);
    const VecX sv = svd.singularValues();
    int r = std::min<int>(modes_of(d), static_cast<int>(sv.size()));
    if (settings.method != BasisMethod::Complete && modes_of(d) > sv.size())
      warnings.push_back(name + ": " + std::to_string(modes_of(d)) + " modes requested but the pool holds " +
                         std::to_string(sv.size()) + " vectors; using " + std::to_string(r) +
                         " (raise linear_modes: L linear modes give L + L(L+1)/2 with derivatives)");
    int rank = 0;
    while (rank < sv.size() && sv[rank] > 1e-10 * sv[0]) ++rank;
    if (settings.method == BasisMethod::Complete) r = rank;
    if (rank < r) {
      warnings.push_back(name + ": the pool has rank " + std::to_string(rank) + " < " +
                         std::to_string(r) + " requested modes; using " + std::to_string(rank) +
                         " (raise linear_modes)");
      r = rank;
    }
    if (r < 1) return Error{mesh.source, 0, "", name + ": no deformation modes could be built"};
    MatX U = w.cwiseInverse().asDiagonal() * svd.matrixU().leftCols(r);
    if (!dom.anchored) U -= Pr * (Pr.transpose() * (m3.asDiagonal() * U));
    // Re-orthonormalise in the M inner product (the projection above perturbs it at round-off).
    Eigen::HouseholderQR<MatX> qr(w.asDiagonal() * U);
    U = w.cwiseInverse().asDiagonal() * (qr.householderQ() * MatX::Identity(3 * nd, r));

    auto basis = std::make_shared<BasisData>();
    basis->pool_singular_values = sv.head(std::min<Eigen::Index>(sv.size(), r + 1)) / sv[0];
    {
      // Frequencies of the reduced domain on its own elements.
      SubMesh own = make_submesh(mesh, dom.elements);
      const auto fem = make_fem_assembly(own.mesh, material);
      VecX f;
      SparseMat K = fem->pattern;
      compute_forces_and_stiffness(*fem, fem->rest_x, f, K, false);
      MatX Uo = MatX::Zero(3 * own.mesh.vertex_count(), r);
      for (int k = 0; k < nd; ++k) {
        const int l = own.local[dom.vertices[k]];
        if (l >= 0) Uo.middleRows<3>(3 * l) = U.middleRows<3>(3 * k);
      }
      const MatX Kr = Uo.transpose() * (K * Uo);
      Eigen::SelfAdjointEigenSolver<MatX> eig(0.5 * (Kr + Kr.transpose()));
      basis->frequencies_hz = eig.eigenvalues().cwiseMax(0.0).cwiseSqrt() / (2.0 * std::numbers::pi);
    }
    basis->U = std::move(U);
    out[d].sandwich = std::make_shared<SandwichData>(compute_sandwich_terms(basis->U, X_hat, m));
    out[d].basis = std::move(basis);
  }
  report("done", 1.0);
  return out;
}

}  // namespace quilt
