// Setting up a body simulated in domains (methods subspace, multidomain, twostep, springs):
// its domain entities' runtime components (RigidFrame, ReducedState, DomainForces), the
// SubspaceModel layout and the UnifiedSystem; and moving a full-space state into domain
// coordinates (World::set_state).
#pragma once
#include <memory>
#include <vector>

#include "quilt/components/body.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

struct SubspaceBodyInputs {
  BodyMethod method = BodyMethod::Multidomain;
  std::shared_ptr<const FemAssembly> assembly;     ///< the domains' mesh (split copy for springs)
  std::shared_ptr<const PartitionData> partition;  ///< over `assembly`'s vertices
  VecX vertex_mass;                                ///< over `assembly`'s vertices
  std::vector<int> runtime_vertex;                 ///< body vertex → assembly vertex (springs)
  std::vector<int> body_vertex;                    ///< assembly vertex → body vertex (springs)
  std::vector<std::array<int, 2>> spring_pairs;    ///< assembly vertex pairs (springs)
  double spring_stiffness = 0.0;
  std::vector<Entity> domains;                     ///< entities with Domain, Basis, SandwichTerms
  std::vector<int> read_vertices;                  ///< body vertices reconstructed each step
  int newton_iterations = 0;                       ///< the body's own count; 0: the settings'
};

/// Emplaces SubspaceModel and UnifiedSystem on `body` and the runtime components on each
/// domain entity; the state starts at rest in the rest shape.
void make_subspace_body(Registry& registry, Entity body, const SubspaceBodyInputs& in,
                        const WorldSettings& settings);

/// Sets every domain's state from full-space positions and velocities (3n, body vertex ids):
/// c and v from the mass-weighted means, R the best-fit rotation of the domain's vertices,
/// q the M-orthogonal projection of the local displacement on U, ω from the angular momentum
/// about c, q̇ the projection of the remaining velocity.
void project_state_to_domains(Registry& registry, Entity body, const VecX& x, const VecX& v);

}  // namespace quilt
