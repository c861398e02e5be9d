// DetailLevels: the nested models of a body with [body.budget] levels (issue 18), on the body
// entity. Level 0 is the finest; each coarser level has no domain above the next finer level's
// mode count, its own cubature rules and Newton count. The active level's layout lives in the
// body's and its domains' usual components (SubspaceModel, UnifiedSystem, Basis, SandwichTerms,
// DomainForces); every other level's is parked here, built at load, so a switch swaps them in
// without building anything (systems/world/detail_levels.hpp).
#pragma once
#include <vector>

#include "quilt/components/basis.hpp"
#include "quilt/components/budget.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

struct DetailLevel {
  BudgetReport choice;              ///< what this level's budget chose and predicts
  std::string bases_file, cubature_file;  ///< its own bake caches (BakeFiles::levels)
  /// Per domain, P = U₀ᵀ M U_k (r₀ × r_k): this level's basis in the finest one's coordinates
  /// (a leading block of the identity when the bases nest, as the bake makes them).
  std::vector<MatX> in_finest;
  /// Parked while another level is active (empty while this one is).
  SubspaceModel model;
  UnifiedSystem system;
  std::vector<Basis> basis;
  std::vector<SandwichTerms> sandwich;
  std::vector<DomainForces> forces;
};

struct DetailLevels {
  std::vector<DetailLevel> levels;  ///< finest first
  int current = 0;
  int requested = -1;               ///< a coarser level waiting for its dropped modes to calm (−1: none)
  /// Per domain, K̂₀ = U₀ᵀ K(rest) U₀ over its own elements (r₀ × r₀): the energy norm of a
  /// switch made before the body's first step (no K̃ yet).
  std::vector<MatX> rest_stiffness;
  /// A switch to a coarser level waits while it would change the body's exact energy (elastic,
  /// kinetic, gravitational) by more than this share of its elastic and kinetic energy.
  double defer_share = 0.01;
  /// J: held energy below this is round-off (the kinetic energy of the body moving 1e-6 of its
  /// size per step), never a reason to wait.
  double rest_floor = 0.0;
  std::vector<double> distances;    ///< [body.budget] level_distances (empty: no automatic policy)
};

}  // namespace quilt
