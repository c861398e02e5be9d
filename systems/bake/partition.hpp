// Bake stage: vertex partition into domains (paper §4.1). Scene key [body.domains].
#pragma once
#include <string>
#include <vector>

#include "quilt/components/partition.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

/// Splits the vertices, classifies tets, builds interfaces, masses, rest centres and inertias.
/// `vertex_mass` (n) are the lumped masses; `pinned` (n flags, may be empty) marks anchored
/// domains. Errors name the domain: an empty domain, a domain with fewer than 4 vertices or no
/// own elements. A domain in several disconnected pieces is a warning. Plane/box cells that
/// contain no vertex are dropped (not an error) and the remaining ids are renumbered densely.
Result<PartitionData> compute_partition(const TetMesh& mesh, const VecX& vertex_mass,
                                        const std::vector<char>& pinned,
                                        const PartitionSettings& settings, Warnings& warnings);

/// Writes an ASCII PLY of the mesh's boundary surface with each vertex coloured by its domain
/// (open it in MeshLab or ParaView to see the partition). Atomic write.
Status export_partition_ply(const TetMesh& mesh, const PartitionData& partition,
                            const std::string& path);

}  // namespace quilt
