// The stages that turn one [[body]] of a scene into entities of the registry, in the order
// World::create runs them. Each reads the scene's description and what the earlier stages left
// in BodyBuild, writes components of the body (and of its domains and couplings), and returns
// an Error naming the scene file and key on bad input. They allocate freely: this is load time.
#pragma once
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "quilt/components/partition.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/world.hpp"
#include "systems/step/subspace_body.hpp"

namespace quilt {

class Registry;

/// One body on its way into the registry.
struct BodyBuild {
  BodyBuild(const SceneDesc& s, const BodyDesc& d, const CreateOptions& o, Warnings& w, Registry& r)
      : scene(s), desc(d), options(o), warnings(w), registry(r) {}

  const SceneDesc& scene;
  const BodyDesc& desc;
  const CreateOptions& options;
  Warnings& warnings;
  Registry& registry;

  TetMesh mesh;                      ///< placed rest shape (moved into the registry last)
  Entity entity{};
  std::vector<int> attached_to;      ///< per vertex: its [[body.attachments]] index, or -1
  std::vector<Entity> domains;       ///< domain entities, in partition order
  std::shared_ptr<const PartitionData> partition;  ///< null for a full-space body
  SubspaceBodyInputs springs;        ///< method springs: the split mesh and its springs

  std::string key(const std::string& leaf) const { return "body." + desc.name + (leaf.empty() ? "" : "." + leaf); }
  /// Names the scene file and, unless the error has one, `leaf` under this body's key.
  Error blame(Error e, const std::string& leaf) const;
};

/// [[rigid]]: the Bullet world of the scene's rigid scenery (none when the scene has none,
/// unless `always`: then an empty one rigid bodies can be added to later).
Status build_rigid_scenery(const SceneDesc& scene, Registry& registry, Warnings& warnings, bool always);

/// Loads or generates the tet mesh and places it by [body.initial].
Status build_tet_mesh(BodyBuild& b);
/// The body entity: Body, FemModel (assembly, lumped masses, damping).
Status build_fem_model(BodyBuild& b);
/// Pins and attachment membership of the vertices (boxes in world coordinates).
Status build_pins_and_attachments(BodyBuild& b);
/// Probes (nearest vertex of each) and the full-space state at rest.
Status build_probes_and_state(BodyBuild& b);
/// Partition, bases and sandwich terms through the bake cache (or the spring split): the
/// domain and coupling entities. A full-space body without domains gets none.
Status build_partition_and_bake(BodyBuild& b);
/// The render surface: a detailed skin embedded in the tets, or the boundary faces.
Status build_render_surface(BodyBuild& b);
/// The tet mesh's boundary faces as `surf` (each surface vertex a body vertex), with the
/// vertices' domains and the coupling faces when there is a partition (over the same vertices,
/// or over the runtime copies `runtime_vertex` names: method springs, which has no coupling tets).
void fill_boundary_surface(const TetMesh& mesh, const PartitionData* partition, const std::vector<int>& runtime_vertex,
                           RenderSurface& surf);
/// The body vertices a subspace body reconstructs each step (SubspaceModel::read_vertices):
/// probes, contact proxies and attached vertices, and the render surface's unless `reconstruct`
/// is Probes; ascending.
std::vector<int> read_vertices(const Registry& registry, Entity body, int vertex_count, ReconstructMode reconstruct);
/// A body's bases as the bytes of its bake file, under that file's name, into `bakes`
/// (CreateOptions::bakes): a world built beside it with the same partition and basis reads them
/// instead of baking again. False (nothing added) when the body has no bases.
bool add_bases_bake(const Registry& registry, Entity body, std::map<std::string, std::string>& bakes);
/// Contact proxies (free boundary vertices by domain) and attached vertices, when the scene
/// has rigid scenery.
Status build_contact_proxies(BodyBuild& b);
/// The subspace model over the domains and its cubature rules (through their cache).
Status build_subspace_model(BodyBuild& b);

/// Empty when cached cubature rules, as the reader returns them, fit `model` (rule counts,
/// element indices in range, no all-zero rule, row components of non-uniform rules); else why not.
std::string cubature_data_problem(const CubatureData& data, const SubspaceModel& model);

/// Every stage above, in order, then the TetMesh; on an error the body's entities are destroyed
/// again, so the registry is as it was. World::create and World::add_body both build this way.
Status build_body(BodyBuild& b);

/// Destroys a body's entity and those of its domains and couplings.
void destroy_body_entities(Registry& registry, Entity body);

/// [body.initial] velocity and angular velocity about the free vertices' centre of mass.
void apply_initial_velocity(World& world, BodyId body, const BodyInitial& initial);

}  // namespace quilt
