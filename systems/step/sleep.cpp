#include "systems/step/sleep.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "quilt/components/contact.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/engine/contact/rigid_world.hpp"
#include "systems/step/contact_detection.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/unified_assembly.hpp"

namespace quilt {

namespace {

// Sleeping and waking change Bullet's own sleep flags: RigidScenery is written.
template <class A>
RigidWorld* rigid_world(A registry) {
  RigidScenery* rs = registry.template try_context<RigidScenery>();
  return rs && rs->world ? rs->world.get() : nullptr;
}

template <class A>
void set_tags(A registry, Entity body, bool asleep) {
  auto apply = [&](Entity e) {
    if (asleep) registry.template emplace<Asleep>(e);
    else registry.template remove<Asleep>(e);
  };
  apply(body);
  if (const SubspaceModel* model = registry.template try_get<const SubspaceModel>(body))
    for (Entity d : model->domains) apply(d);
}

// Kinetic energy per kilogram of a rigid body's motion, J/kg.
double rigid_specific_energy(const RigidWorld& world, int i) {
  if (!world.is_dynamic(i)) return 0.0;
  const RigidPose p = world.pose(i);
  const double m = world.mass(i);
  return 0.5 * p.velocity.squaredNorm() + 0.5 * p.angular_velocity.dot(world.world_inertia(i) * p.angular_velocity) / m;
}

// Kinetic energy per kilogram of a body at the step end, J/kg: ½ QᵀM̃Q over its domains (M̃
// as the step assembled it), or ½ Σ m v² in full space.
template <class A>
double body_specific_energy(A registry, Entity e, const FemModel& fem) {
  if (!(fem.total_mass > 0.0)) return 0.0;
  if (const SubspaceModel* model = registry.template try_get<const SubspaceModel>(e)) {
    const UnifiedSystem* sys = registry.template try_get<const UnifiedSystem>(e);
    if (!sys || sys->mass.rows() != model->dimension) return 0.0;
    thread_local std::vector<DomainRef> domains;  // per-thread scratch: a warm step allocates nothing
    thread_local VecX Q, MQ;
    gather_domains(registry, *model, *model->partition, domains);
    Q.resize(model->dimension);
    MQ.resize(model->dimension);
    gather_velocity(domains, Q);
    MQ.noalias() = sys->mass * Q;
    return 0.5 * Q.dot(MQ) / fem.total_mass;
  }
  const FullSpaceState& s = registry.template get<const FullSpaceState>(e);
  double k = 0.0;
  for (Eigen::Index i = 0; i < fem.vertex_mass.size(); ++i) k += fem.vertex_mass[i] * s.v.segment<3>(3 * i).squaredNorm();
  return 0.5 * k / fem.total_mass;
}

void zero_velocities(SleepAccess registry, Entity e) {
  if (const SubspaceModel* model = registry.try_get<const SubspaceModel>(e))
    for (Entity d : model->domains) {
      RigidFrame& fr = registry.get<RigidFrame>(d);
      fr.v.setZero();
      fr.w.setZero();
      fr.w_local_prev.setZero();
      registry.get<ReducedState>(d).qd.setZero();
    }
  registry.get<FullSpaceState>(e).v.setZero();
}

bool overlaps(const Vec3& alo, const Vec3& ahi, const Vec3& blo, const Vec3& bhi) {
  return (alo.array() <= bhi.array()).all() && (blo.array() <= ahi.array()).all();
}

}  // namespace

bool wake_body(WakeAccess registry, Entity body) {
  SleepState* s = registry.try_get<SleepState>(body);
  if (!s) return false;
  s->quiet_time = 0.0;
  if (!registry.has<Asleep>(body)) return false;
  set_tags(registry, body, false);
  if (RigidWorld* world = rigid_world(registry))
    for (int i : s->island) world->set_asleep(i, false);
  s->island.clear();
  return true;
}

void sleep_body(SleepAccess registry, Entity body) {
  SleepState* s = registry.try_get<SleepState>(body);
  if (!s || registry.has<Asleep>(body)) return;
  zero_velocities(registry, body);
  s->island.clear();
  RigidWorld* world = rigid_world(registry);
  if (const StepForces* f = registry.try_get<const StepForces>(body); f && world)
    for (const VertexContact& c : f->contacts)
      if (world->alive(c.rigid) && world->is_dynamic(c.rigid)) s->island.push_back(c.rigid);
  std::sort(s->island.begin(), s->island.end());
  s->island.erase(std::unique(s->island.begin(), s->island.end()), s->island.end());
  if (world)
    for (int i : s->island) world->set_asleep(i, true);
  // The contact vertices' bounds, grown by the contact margin (the shell the detection uses).
  s->lo = Vec3::Ones();  // empty (lo > hi) and finite, as replays want it, until proxies fill it
  s->hi = -Vec3::Ones();
  if (const ContactProxies* p = registry.try_get<const ContactProxies>(body); p && !p->vertices.empty()) {
    s->lo = Vec3::Constant(std::numeric_limits<double>::infinity());
    s->hi = -s->lo;
    const FullSpaceState& st = registry.get<const FullSpaceState>(body);
    for (int v : p->vertices) {
      s->lo = s->lo.cwiseMin(st.x.segment<3>(3 * v));
      s->hi = s->hi.cwiseMax(st.x.segment<3>(3 * v));
    }
    const double grow = p->settings.margin + contact_shell(*p);
    s->lo.array() -= grow;
    s->hi.array() += grow;
  }
  set_tags(registry, body, true);
}

void restore_sleep(SleepAccess registry, Entity body, const std::vector<int>& island, const Vec3& lo, const Vec3& hi) {
  SleepState* s = registry.try_get<SleepState>(body);
  if (!s) return;
  s->island = island;
  s->lo = lo;
  s->hi = hi;
  if (RigidWorld* world = rigid_world(registry))
    for (int i : s->island) world->set_asleep(i, true);
  if (!registry.has<Asleep>(body)) set_tags(registry, body, true);
}

int wake_bodies_at_rigid(WakeAccess registry, int rigid) {
  RigidWorld* world = rigid_world(registry);
  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  if (world && world->alive(rigid)) world->bounds(rigid, lo, hi);
  thread_local std::vector<Entity> woken;
  woken.clear();
  registry.view<const SleepState, const Asleep>().each([&](Entity e, const SleepState& s, const Asleep&) {
    const bool member = std::binary_search(s.island.begin(), s.island.end(), rigid);
    if (member || overlaps(lo, hi, s.lo, s.hi)) woken.push_back(e);
  });
  for (Entity e : woken) wake_body(registry, e);
  return static_cast<int>(woken.size());
}

StepStatus SleepWake::run(Access<reads, writes> registry, const StepContext& ctx) {
  RigidWorld* world = rigid_world(registry);
  if (!world) return {};
  thread_local std::vector<Entity> woken;
  woken.clear();
  registry.view<const SleepState, const Asleep>().each([&](Entity e, const SleepState& s, const Asleep&) {
    // Bullet woke an island member: another rigid body hit it.
    for (int i : s.island)
      if (world->alive(i) && !world->asleep(i)) {
        woken.push_back(e);
        return;
      }
    for (int i = 0; i < world->body_count(); ++i) {
      if (!world->alive(i) || std::binary_search(s.island.begin(), s.island.end(), i)) continue;
      const bool kinematic = world->is_kinematic(i);
      if (!kinematic && !world->is_dynamic(i)) continue;  // static scenery never wakes anyone
      if (world->asleep(i)) continue;  // in another body's island
      const RigidPose p = world->pose(i);
      const bool moving = kinematic ? (p.velocity.squaredNorm() + p.angular_velocity.squaredNorm() > 0.0)
                                    : rigid_specific_energy(*world, i) > s.settings.energy;
      if (!moving) continue;
      // Where it can reach within this step: its bounds grown by its speed (the contact
      // detection's speculative margin), so a contact this step finds is never missed.
      Vec3 lo, hi;
      world->bounds(i, lo, hi);
      const double reach = ctx.h * (p.velocity.norm() + p.angular_velocity.norm() * 0.5 * (hi - lo).norm());
      if (std::isfinite(reach)) lo.array() -= reach, hi.array() += reach;
      if (overlaps(lo, hi, s.lo, s.hi)) {
        woken.push_back(e);
        return;
      }
      // Or it reaches a rigid body resting on it (a box dropped onto the sleeping box): Bullet
      // would wake that one only during its own step, after this body's step has run.
      for (int j : s.island) {
        Vec3 jlo, jhi;
        world->bounds(j, jlo, jhi);
        if (overlaps(lo, hi, jlo, jhi)) {
          woken.push_back(e);
          return;
        }
      }
    }
  });
  for (Entity e : woken) wake_body(registry, e);
  return {};
}

StepStatus SleepUpdate::run(Access<reads, writes> registry, const StepContext& ctx) {
  RigidWorld* world = rigid_world(registry);
  thread_local std::vector<Entity> sleepy;
  sleepy.clear();
  registry.view<const Body, SleepState, const FemModel>(kAwakeOnly).each([&](Entity e, const Body&, SleepState& s,
                                                                            const FemModel& fem) {
    // An awake body pressing on a rigid body that sleeps in another body's island wakes it
    // (Bullet ignores forces on sleeping bodies); SleepWake then wakes that island's body.
    if (world)
      if (const StepForces* f = registry.try_get<const StepForces>(e))
        for (const VertexContact& c : f->contacts)
          if (world->asleep(c.rigid) && c.force.squaredNorm() > 0.0) world->set_asleep(c.rigid, false);
    if (!s.settings.enabled) return;
    bool still = body_specific_energy(registry, e, fem) < s.settings.energy;
    if (still && world)
      if (const StepForces* f = registry.try_get<const StepForces>(e))
        for (const VertexContact& c : f->contacts)
          if (world->alive(c.rigid) && rigid_specific_energy(*world, c.rigid) >= s.settings.energy) still = false;
    s.quiet_time = still ? s.quiet_time + ctx.h : 0.0;
    if (still && s.quiet_time >= s.settings.time) sleepy.push_back(e);
  });
  for (Entity e : sleepy) sleep_body(registry, e);
  return {};
}

}  // namespace quilt
