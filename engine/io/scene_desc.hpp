// SceneDesc: a parsed, validated scene file (plain data; the World is built from it).
// The TOML schema is documented key by key in assets/README.md.
#pragma once
#include <array>
#include <cstdint>
#include <memory>
#include <map>
#include <string>
#include <vector>

#include "quilt/components/basis.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/cubature.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/material.hpp"
#include "quilt/components/sleep.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/io/rigid_desc.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

struct MeshSource {
  std::string path;                    ///< resolved file path; empty when generated or given
  /// The mesh itself, made by the caller (World::add_body, a SceneDesc built in code): rest
  /// positions in metres, tets as 0-based vertex indices. Checked and repaired as a file is.
  std::shared_ptr<const TetMesh> tets;
  bool generated_box = false;          ///< mesh = { box = [..], cells = [..] }
  Vec3 box_size = Vec3::Ones();        ///< m
  std::array<int, 3> box_cells = {1, 1, 1};
  Vec3 box_origin = Vec3::Zero();      ///< m, where the box's low corner sits
  /// The file is a triangle surface (.obj .ply .stl .off .gltf .glb ...): tetrahedralized at
  /// load by the tetgen program with these settings, the result cached in the bake folder.
  bool surface = false;
  double max_radius_edge = 1.5;        ///< tetgen -q radius-edge bound; ≥ 1
  double min_dihedral_deg = 0.0;       ///< tetgen -q dihedral bound, degrees; 0 = tetgen's default
  double max_volume = 0.0;             ///< tetgen -a, m³; 0 = unbounded
};

/// File extensions read as triangle surfaces (assimp) rather than tet meshes.
bool is_surface_mesh_path(const std::string& path);

/// `[body.initial]`: where the body starts. The rest shape is scaled and rotated about the
/// mesh's origin, then translated, before pins, probes and domains are applied,
/// so those are given in world coordinates. The initial velocity is rigid: v + ω × (x − c).
struct BodyInitial {
  double scale = 1.0;                    ///< uniform scale of the mesh file's coordinates
  Vec3 translation = Vec3::Zero();       ///< m
  Vec3 rotation_deg = Vec3::Zero();      ///< XYZ Euler angles, degrees: R = Rz·Ry·Rx
  Vec3 velocity = Vec3::Zero();          ///< m/s, of the centre of mass
  Vec3 angular_velocity = Vec3::Zero();  ///< rad/s, about the centre of mass
};

struct PinDesc {
  Vec3 box_min = Vec3::Zero();  ///< m; every vertex inside [min, max] is pinned
  Vec3 box_max = Vec3::Zero();
};

/// `[[body.attachments]]`: the vertices inside a box follow a rigid body, held by stiff
/// springs to the points of the rigid body they started at (two-way for a dynamic body).
struct AttachmentDesc {
  Vec3 box_min = Vec3::Zero(), box_max = Vec3::Zero();  ///< m, world (after [body.initial])
  std::string rigid;            ///< name of a [[rigid]] entry
  double stiffness = 0.0;       ///< N/m per vertex; 0 = automatic (1000·E·l̄)
  double damping_ratio = 1.0;
};

/// `[body.budget]`: the bake chooses the model (per-domain modes, 0 = rigid; Newton iterations;
/// cubature tolerance) that meets `error` at least cost, measured against a full-space run of
/// the budget protocol (systems/world/budget_search.hpp). `error` = 0: no budget.
/// What the budget search measures candidates against (systems/world/budget_search.hpp).
enum class BudgetReferenceKind {
  Full,       ///< a full-space run of the protocol (Newton to tolerance every step)
  Estimated,  ///< the finest reduced model's run plus its linearised full-space correction
};

/// What the budget's runs simulate (systems/world/budget_search.hpp).
enum class BudgetProtocolKind {
  Loads,  ///< from rest, the scene's gravity plus smooth random loads (a body a game will push)
  Scene,  ///< the body alone from its scene start ([body.initial] velocities too), gravity only
};

struct BudgetDesc {
  double error = 0.0;        ///< RMS vertex distance / rest bounding-box diagonal   error
  double max_ms = 0.0;       ///< ms/step the choice should not exceed (0: no limit)   max_ms
  int max_modes = 40;        ///< most modes per domain the search may give              max_modes
  /// Steps of the protocol's full-space reference; 0: one second of simulated time (at
  /// least 24 steps), or with protocol = "scene" the scene's `steps`.               reference_steps
  int reference_steps = 0;
  /// `protocol = "loads" | "scene"` (default loads): what the error is measured on. "scene"
  /// budgets the scene as written (no rigid bodies, contacts, events or user forces), and
  /// chooses less where the scene asks less of the body than the loads would.     protocol
  BudgetProtocolKind protocol = BudgetProtocolKind::Loads;
  /// The reference (`reference = "full" | "estimated"`, default estimated; budget_search.hpp). reference
  BudgetReferenceKind reference = BudgetReferenceKind::Estimated;
  /// [body.domains] count = "auto", candidates = [...]: METIS domain counts the search tries
  /// (the cheapest that meets `error` wins). Empty: the body's own partition.
  std::vector<int> domain_counts;
  /// Try one domain too (no coupling: the cheapest model whenever it meets the target; on the
  /// paper's hammock at 1e-2 it costs a third of the five domains').             single_domain
  bool single_domain = true;
  /// Detail levels (World::set_level): errors finest first; level 0's is `error`. Each coarser
  /// level is chosen with no domain above the next finer level's count (so its basis is a
  /// leading subset of it) on the finest level's partition.               levels
  std::vector<double> levels;
  /// The automatic policy (World::set_detail_point): level k from distance level_distances[k − 1]
  /// of the body's centre to the point (one fewer than levels; empty: no policy).   level_distances
  std::vector<double> level_distances;
  /// A switch to a coarser level waits while the modes it drops hold more than this share of
  /// the body's elastic energy (their elastic and kinetic energy).      level_energy_share
  double level_energy_share = 0.01;
  bool given() const { return error > 0.0; }
};

struct ProbeDesc {
  std::string name;
  Vec3 point = Vec3::Zero();    ///< m; tracks the vertex nearest this rest point
};

struct BodyDesc {
  std::string name;
  MeshSource mesh;
  BodyMethod method = BodyMethod::Full;
  Material material;
  RayleighDamping damping;
  std::vector<PinDesc> pins;
  std::vector<AttachmentDesc> attachments;
  std::vector<ProbeDesc> probes;
  bool has_domains = false;        ///< [body.domains] present: the body is baked into domains
  PartitionSettings partition;     ///< [body.domains]
  BasisSettings basis;             ///< [body] modes, [body.basis]
  double spring_stiffness = 0.0;   ///< [body.coupling] spring_stiffness, N/m (method springs)
  CubatureSettingsDesc cubature;   ///< [body.cubature]
  BodyInitial initial;             ///< [body.initial]
  ContactSettings contact;         ///< [body.contact] (used when the scene has [[rigid]])
  bool contact_enabled = true;     ///< [body.contact] enabled
  /// [body.sleep]: `enabled` unset (sleep_auto) means on for a body in a scene with rigid
  /// bodies (contact), off otherwise.
  SleepSettings sleep;
  bool sleep_auto = true;
  BudgetDesc budget;               ///< [body.budget]
  /// [body] newton_iterations: this body's Newton iterations per step (subspace methods);
  /// 0 = [solver] newton_iterations. A budget sets it when the single step is the floor.
  int newton_iterations = 0;
  std::string render_surface;      ///< [body] surface: detailed triangle mesh embedded in the tets
};

/// `[camera]`: absent → the capture frames the whole motion.
struct CameraDesc {
  bool given = false;
  Vec3 position = Vec3(2.0, -3.0, 1.5);  ///< m
  Vec3 target = Vec3::Zero();            ///< m
  Vec3 up = Vec3::UnitZ();
  double fov_deg = 35.0;                 ///< vertical field of view
};

/// `[light]`: the key light. Without `direction` it sits above left of the camera and
/// follows it.
struct LightDesc {
  bool has_direction = false;
  Vec3 direction = Vec3(0.3, -0.5, 1.0);  ///< world space, towards the light (normalised)
  double ambient = 0.22;                  ///< ambient strength relative to the key light
};

/// `[capture]`: defaults of `quilt capture` (its command-line options win).
struct CaptureDesc {
  int width = 640, height = 360;  ///< pixels
  double fps = 30.0;              ///< frames per simulated second
  int msaa = 4;                   ///< samples; 1 = none
  bool domain_colours = false;    ///< colour each domain (paper Fig. 4a)
  bool highlight_coupling = false;  ///< draw faces of coupling elements in yellow
  bool ground = true;
  bool has_ground_z = false;
  double ground_z = 0.0;          ///< m; default: lowest point reached
};

/// [[events]]: something that happens to the world at a time (World::step applies it at the
/// start of the first step that begins at or after `time`).
enum class SceneEventAction { Cut, Level };
struct SceneEvent {
  double time = 0.0;                  ///< s
  SceneEventAction action = SceneEventAction::Cut;
  std::string body;                   ///< the body's name
  Vec3 point = Vec3::Zero();          ///< cut: a point of the plane, world coordinates, m
  Vec3 normal = Vec3::UnitX();        ///< cut: the plane's normal
  double radius = 0.0;                ///< cut: the disc's radius, m (0: the whole plane)
  int level = 0;                      ///< level: the detail level to switch to (World::set_level)
};

struct SceneDesc {
  std::string path;             ///< scene file (for messages)
  WorldSettings settings;
  std::string bake_dir;         ///< where bake caches live ([simulation] bake_dir, relative to the scene)
  std::vector<BodyDesc> bodies;
  std::vector<RigidDesc> rigids;  ///< [[rigid]]
  std::vector<SceneEvent> events;  ///< [[events]], in time order (stable for equal times)
  CameraDesc camera;
  LightDesc light;
  CaptureDesc capture;
  std::uint64_t source_hash = 0;  ///< hash of the scene text and overrides (replays check it)
  std::vector<std::string> overrides;  ///< the --set strings it was parsed with
  /// Line of each dotted key read from the file ("body.beam.domains" → 23; −1: set by an
  /// override), so that errors found later, when the world is built, still point at it.
  std::map<std::string, int> key_lines;
};

}  // namespace quilt
