// Contact between deformable bodies and Bullet rigid bodies (DESIGN §1 stage 3): the body's
// contact proxies and settings, this step's vertex contacts, and the Bullet world as a
// registry context. Plain data.
#pragma once
#include <memory>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

class RigidWorld;

/// `[body.contact]`, resolved per body at load.
struct ContactSettings {
  double stiffness = 0.0;          ///< N/m per contact vertex (kₙ); 0 = automatic, 100·E·l̄ (l̄: mean boundary edge)
  double damping_ratio = 0.5;      ///< ζ of each vertex's normal spring: cₙ = 2ζ√(kₙ m_k)
  double friction = 0.5;           ///< Coulomb μ of the body; the pair's μ is μ_body·μ_rigid
  double friction_velocity = 1e-3; ///< m/s: below this slip speed friction is viscous (sticking)
  double margin = 0.0;             ///< m: points this far outside a shape are still reported
};

/// A vertex held by a spring to a point fixed in a rigid body ([[body.attachments]]).
struct AttachedVertex {
  int vertex = 0;
  int rigid = 0;
  Vec3 anchor_local = Vec3::Zero();  ///< the point in the rigid body's frame
  double stiffness = 0.0;            ///< N/m
  double damping_ratio = 1.0;
};

/// The vertices tested against rigid shapes (the tet mesh's boundary), with their domains.
struct ContactProxies {
  std::vector<int> vertices;  ///< body vertex ids
  std::vector<std::vector<int>> by_domain;  ///< proxy indices per domain (one list for full space)
  ContactSettings settings;   ///< with stiffness resolved (never 0)
  double mean_edge = 0.0;     ///< m, mean boundary edge length (the automatic stiffness's l̄)
  std::vector<AttachedVertex> attached;
};

/// One vertex inside (or within the margin of) a rigid shape at the step start. The step
/// applies, implicitly, f = kₙ(d₀ − n·(x − x₀)) n + D (v_rigid − v): a normal spring on the
/// linearized surface and the damping D = cₙ n nᵀ + η (I − n nᵀ), whose tangential part is
/// regularized Coulomb friction, η = μ f_n / max(|v_t|, v_stick), first with the spring's
/// step-start load f_n = kₙ d₀ and slip v_t, then once more with the solved ones (unified_solve).
struct VertexContact {
  int vertex = 0;     ///< body vertex id
  int rigid = 0;      ///< RigidWorld body index
  Vec3 normal = Vec3::UnitZ();  ///< out of the rigid shape
  double depth = 0.0;           ///< d₀ > 0: penetration at the step start, m
  Vec3 x0 = Vec3::Zero();       ///< vertex position at the step start
  Vec3 rigid_velocity = Vec3::Zero();
  double kn = 0.0;              ///< N/m
  double cn = 0.0;              ///< N·s/m, normal damping
  double mu = 0.0;              ///< Coulomb coefficient of the pair
  double eta = 0.0;             ///< N·s/m, tangential (friction) damping
  Mat3 D = Mat3::Zero();        ///< N·s/m, cₙ n nᵀ + η (I − n nᵀ)
  // Step-start kinematics of a vertex in a domain (domain < 0: full space): v = G_k Q with
  // G_k = [R U_k, I, −[r]×], r = R x̃_k.
  int domain = -1;
  int local = 0;                ///< index of the vertex in its domain
  Mat3 R = Mat3::Identity();
  Vec3 r = Vec3::Zero();
  Vec3 force = Vec3::Zero();    ///< the force the step applied (end of step), N
  /// Dynamic rigid bodies in contact with a subspace body are unknowns of its step (see
  /// unified_solve): u' = v'_r + ω'_r × (x₀ − c_r) is the solved end velocity of the rigid
  /// material at the contact; otherwise it stays `rigid_velocity`.
  bool coupled = false;
  bool attachment = false;  ///< one axis of an attachment spring: never dropped, no friction
  Vec3 rigid_arm = Vec3::Zero();  ///< x₀ − c_r
  Vec3 rigid_velocity_end = Vec3::Zero();
};

/// Registry context: the scene's Bullet world (absent when the scene has no [[rigid]]).
struct RigidScenery {
  std::shared_ptr<RigidWorld> world;
  double contact_impulse = 0.0;  ///< |Σ impulses| applied to rigid bodies last step, N·s (diagnostic)
};

}  // namespace quilt
