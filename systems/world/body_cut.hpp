// Cutting a body inside a full-space domain (paper §7, Fig. 9c; issue 17): the faces a plane
// (or a disc of it) crosses between the domain's own tets are separated and each vertex on them
// is split into one copy per group of its tets still joined through faces, so the mesh parts
// along existing faces. A subspace domain cannot be cut (its basis spans motions of the uncut
// mesh); the cut is refused when it would have to part a subspace-domain tet.
#pragma once
#include <string>
#include <vector>

#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/math/types.hpp"
#include "quilt/world.hpp"

namespace quilt {

class Registry;

/// Applies the cut to the body's components in place: TetMesh, FemModel (assembly, lumped
/// masses), Pins, FullSpaceState, StepForces, Partition, the cut domain's Basis, the
/// SubspaceModel and UnifiedSystem (rebuilt over the new vertices, every other domain's state
/// kept as it was), RenderSurface (boundary surfaces gain the cut faces) and ContactProxies.
/// Copies take their original's position and velocity, so the body's mass, momentum and
/// angular momentum are those before the cut. `radius` 0: the whole plane. On an error the
/// body is unchanged; a cut that separates nothing changes nothing and says so in `warning`.
Result<CutResult> cut_body(Registry& registry, Entity body, const Vec3& point, const Vec3& normal, double radius);

}  // namespace quilt
