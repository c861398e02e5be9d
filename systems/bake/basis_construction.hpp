// Bake stage: per-domain subspace bases (DESIGN §2 "Basis") and their sandwich terms.
//
// interface_aware (default): linear modes ψ_i of the whole body (free, or with its pins) and
// their modal derivatives Φ_ij = −K⁺ (∂K/∂ψ_i) ψ_j (Barbič & James 2005; for a free body the
// right-hand side is projected off the rigid null space and the result M-orthogonally off the
// rigid modes), scaled by λ₁/λ_i and λ₁²/(λ_iλ_j), and for a free body its static responses to
// the six spin loads (BasisSettings::spin_modes; not in the paper: without them a spinning
// 3-domain bar stretched 10% less than the full mesh), form a pool; each domain takes its rows,
// removes its six rigid components M-orthogonally (free domains), and keeps the r leading
// mass-weighted principal components. region = neighbours computes the pool per domain on its
// own elements plus the coupling layer and one ring of neighbour elements instead (for bodies
// too large for one eigensolve). free_interface: the pool from the domain's own elements only.
// linear: no derivatives.
#pragma once
#include <cstdint>
#include <deque>
#include <functional>
#include <string>
#include <vector>

#include "quilt/components/basis.hpp"
#include "quilt/components/material.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

struct DomainBasis {
  std::shared_ptr<const BasisData> basis;
  std::shared_ptr<const SandwichData> sandwich;
};

/// Progress callback: (stage text, fraction done in [0,1]).
using BakeProgress = std::function<void(const std::string&, double)>;

/// Where the whole-body pool comes from when it is not the mesh being based: method springs
/// bases its element-based domains (a split copy of the mesh) on the uncut body's modes,
/// taking each copied vertex's rows from the original vertex `vertex[k]`.
struct PoolSource {
  const TetMesh* mesh = nullptr;
  const VecX* vertex_mass = nullptr;
  const std::vector<char>* pinned = nullptr;
  const std::vector<int>* vertex = nullptr;
};

/// The pool's linear modes L for `max_modes` per domain: settings.linear_modes, raised until the
/// pool (L + L(L+1)/2 with derivatives, L without) holds max_modes vectors. Raising L only where
/// it is short leaves other bakes unchanged.
int pool_linear_modes(const BasisSettings& settings, int max_modes);

Result<std::vector<DomainBasis>> build_domain_bases(const TetMesh& mesh, const Material& material,
                                                    const VecX& vertex_mass,
                                                    const std::vector<char>& pinned,
                                                    const PartitionData& partition,
                                                    const BasisSettings& settings,
                                                    Warnings& warnings,
                                                    const BakeProgress& progress = {},
                                                    const PoolSource* pool_source = nullptr);

/// Whether a bake adds the spin responses (BasisSettings::spin_modes): asked for, a basis
/// method with a pool of derivatives, and a body without pins.
bool spin_modes_apply(const BasisSettings& settings, const std::vector<char>& pinned);

/// Sandwich terms of one domain from its basis (rows in DomainInfo::vertices order).
SandwichData compute_sandwich_terms(const MatX& U, const Mat3X& X_hat, const VecX& mass);

/// A full-space domain's basis (paper §7) over `vertices` (DomainInfo::vertices order): every
/// free vertex's three world displacements, mass-scaled, U = M^(-1/2), so UᵀMU = I like any
/// basis; pinned vertices get no columns. No sandwich terms: its anchored frame has no
/// fictitious forces. Used by the bake and by a cut, which changes the vertices and masses.
DomainBasis full_space_domain_basis(const std::vector<int>& vertices, const VecX& vertex_mass,
                                    const std::vector<char>& pinned);

/// Linear modes (+ derivatives) pool of a mesh: (3n × P) scaled columns as described above,
/// and the linear eigenvalues. With derivatives and `spin_responses`, six more columns: the
/// static responses to the spin loads (see BasisSettings::spin_modes). Exposed for tests.
struct ModePool {
  MatX Y;
  VecX eigenvalues;
  MatX linear_modes;  ///< (3n × L) M-orthonormal ψ
};
Result<ModePool> compute_mode_pool(const TetMesh& mesh, const Material& material,
                                   const VecX& vertex_mass, const std::vector<char>& pinned,
                                   int linear_modes, bool derivatives, Warnings& warnings,
                                   bool spin_responses = false);

/// While one lives on a thread, the whole-body pools build_domain_bases makes there are kept
/// and handed out again, with the warnings they gave, to later calls on the same inputs (mesh,
/// material, masses, pins, linear modes, derivatives, spin responses). The budget search holds
/// one: the pool does not depend on the partition, and each partition it tried built it again
/// (about 10 s on armadillo_101k). Scopes nest; the innermost keeps the pools. Not for long
/// lives: the armadillo's pool is 65 MB.
class WholeBodyPoolReuse {
 public:
  WholeBodyPoolReuse();
  ~WholeBodyPoolReuse();
  WholeBodyPoolReuse(const WholeBodyPoolReuse&) = delete;
  WholeBodyPoolReuse& operator=(const WholeBodyPoolReuse&) = delete;
  /// Pools handed out again so far.
  int reused() const { return reused_; }

  struct Entry {
    std::uint64_t key = 0;
    int vertices = 0, linear_modes = 0;  ///< checked beside the key
    ModePool pool;
    Warnings warnings;
  };
  /// The innermost scope on this thread, or null.
  static WholeBodyPoolReuse* current();
  const Entry* find(std::uint64_t key, int vertices, int linear_modes);
  /// Keeps `e`; the reference stays valid for the scope's life (a deque never moves its entries).
  const Entry& keep(Entry e) { return entries_.emplace_back(std::move(e)); }

 private:
  WholeBodyPoolReuse* outer_ = nullptr;
  std::deque<Entry> entries_;
  int reused_ = 0;
};

}  // namespace quilt
