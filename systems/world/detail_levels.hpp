// Detail levels (issue 18): a body with [body.budget] levels = [e₀, e₁, ...] is built at the
// finest level (its budget e₀) and, for each coarser level, a budget of its own error chosen
// on the finest level's partition with no domain above the next finer level's count — so every
// coarser basis is a leading subset of the finer ones (the search's truncations nest) — with
// its own cubature rules and Newton count. All levels are laid out at load (DetailLevels);
// a switch swaps them in and maps the state:
//   q_b = P_bᵀ P_a q_a, q̇ likewise, P_k = U₀ᵀ M U_k,
// exact going to a finer level (the coarser span lies in the finer one) and the M-orthogonal
// projection going to a coarser one (the body's state closest in the energy norm, frames
// free to shift) — which waits while it would change the body's exact energy by more than
// DetailLevels::defer_share of its elastic and kinetic energy.
//
// reads/writes at a switch: DetailLevels, SubspaceModel, UnifiedSystem, Basis, SandwichTerms,
// DomainForces, ReducedState, FullSpaceState (the read vertices, reconstructed again). Never
// runs inside a step: World calls it before a step's snapshot, from set_level, restore and
// the scene's level events.
#pragma once
#include <memory>
#include <optional>

#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/world.hpp"

namespace quilt {

struct BudgetReference;

/// For a body just built at its finest level (with its BudgetReport): resolves and lays out
/// every coarser level of desc.budget.levels. The coarser levels' searches are cached beside
/// the finest one's, each under its own key.
/// `reference`: the finest level's budget reference, which every level's search reuses.
Status add_detail_levels(const SceneDesc& scene, const BodyDesc& desc, const CreateOptions& options, Warnings& warnings,
                         Registry& registry, Entity body, std::shared_ptr<const BudgetReference>* reference = nullptr);

/// The jump of the body's exact energy (elastic, kinetic, gravitational) a switch to `level`
/// would make now, |E_after − E_before| (J), and its elastic plus kinetic energy now, which the
/// share is measured against.
struct LevelSwitchEnergy {
  double jump = 0.0, motion = 0.0;
};
LevelSwitchEnergy level_switch_energy(const Registry& registry, Entity body, int level, const Vec3& gravity);

/// Switches the body to `level` now when it is finer, or coarser and the energy it drops is
/// within defer_share of its elastic and kinetic energy, or `force` (a restored state names its level);
/// otherwise records the request (tried again at each step's start) and returns false.
/// Requesting the current level cancels a waiting request.
Result<bool> request_detail_level(Registry& registry, Entity body, int level, const Vec3& gravity, bool force);

/// Before a step: each waiting request is tried again, and with a detail point, each body with
/// level_distances is asked for the level its centre's distance gives (a level is left only
/// 10% past its distance, so a body on a boundary does not flicker). Returns the switches made
/// and the requests still waiting.
struct LevelUpdate {
  int switched = 0, deferred = 0;
};
LevelUpdate update_detail_levels(Registry& registry, const std::vector<Entity>& bodies, const std::optional<Vec3>& point,
                                 const Vec3& gravity);

}  // namespace quilt
