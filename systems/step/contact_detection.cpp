#include "systems/step/contact_detection.hpp"

#include <algorithm>
#include <cmath>

#include "quilt/engine/contact/rigid_world.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/sleep.hpp"

namespace quilt {

namespace {

// How far a rigid surface point can move in one step: |v| + |ω|·(the body's half-diagonal).
double fastest_rigid_motion(const RigidWorld& world, double reach) {
  double s = 0.0;
  for (int i = 0; i < world.body_count(); ++i)
    if (world.is_dynamic(i)) {
      const RigidPose p = world.pose(i);
      s = std::max(s, p.velocity.norm() + p.angular_velocity.norm() * reach);
    }
  return s;
}

}  // namespace

StepStatus ContactDetection::run(Access<reads, writes> registry, const StepContext& ctx) {
  const RigidScenery* scenery = registry.try_context<const RigidScenery>();
  StepStatus status;
  registry.view<const Body, const ContactProxies, StepForces, const FullSpaceState, const FemModel>(kAwakeOnly).each(
      [&](Entity e, const Body& body, const ContactProxies& proxies, StepForces& forces, const FullSpaceState& state,
          const FemModel& fem) {
        forces.contacts.clear();
        // The capacity reserved at creation is the promise of an allocation-free step: going
        // past it is reported below, not hidden.
        const std::size_t capacity = forces.contacts.capacity();
        if (!scenery || !scenery->world || (proxies.vertices.empty() && proxies.attached.empty())) return;
        const RigidWorld& world = *scenery->world;
        const SubspaceModel* model = registry.try_get<const SubspaceModel>(e);
        thread_local std::vector<DomainRef> domains;
        domains.clear();
        if (model) gather_domains(registry, *model, *model->partition, domains);
        const ContactSettings& cs = proxies.settings;
        const double h = ctx.h;
        const double rigid_motion = fastest_rigid_motion(world, 1.0);
        const double shell = contact_shell(proxies);
        // Per-thread scratch as large as the largest domain group (grown, never shrunk), so a
        // warm step allocates nothing here.
        thread_local Mat3X point_buffer, velocity_buffer;
        thread_local std::vector<PointContact> hits;
        thread_local std::vector<int> locals;
        for (std::size_t g = 0; g < proxies.by_domain.size(); ++g) {
          const auto& group = proxies.by_domain[g];
          if (group.empty()) continue;
          const int m = static_cast<int>(group.size());
          if (point_buffer.cols() < m) {
            point_buffer.resize(3, m);
            velocity_buffer.resize(3, m);
          }
          auto points = point_buffer.leftCols(m);
          auto velocities = velocity_buffer.leftCols(m);
          locals.assign(static_cast<std::size_t>(m), 0);
          if (hits.capacity() < 2 * static_cast<std::size_t>(m)) hits.reserve(2 * static_cast<std::size_t>(m));
          const DomainRef* d = model ? &domains[g] : nullptr;
          for (int i = 0; i < m; ++i) {
            const int v = proxies.vertices[static_cast<std::size_t>(group[i])];
            // Bodies in domains: reconstruction keeps the proxies in FullSpaceState (they are
            // among its read vertices), so the step-start positions are already there.
            if (d) {
              const int rv = model->runtime_vertex.empty() ? v : model->runtime_vertex[v];
              locals[static_cast<std::size_t>(i)] = model->partition->local_index[rv];
            }
            points.col(i) = state.x.segment<3>(3 * v);
            velocities.col(i) = state.v.segment<3>(3 * v);
          }
          // Speculative: a point that can reach a shape within this step is tested now.
          const double margin = cs.margin + shell + h * (velocities.colwise().norm().maxCoeff() + rigid_motion);
          world.query_points(points, margin, hits);
          for (const PointContact& pc : hits) {
            const int i = pc.point;
            const int v = proxies.vertices[static_cast<std::size_t>(group[i])];
            const Vec3 n = pc.normal;
            const Vec3 vrel = velocities.col(i) - pc.rigid_velocity;
            // Active when the point, moving as it does now, ends the step inside, or within a
            // thin shell outside (a hundredth of an edge): without the shell a resting point
            // would leave the set whenever its velocity points out, fall back in the next step,
            // and chatter with period two.
            if (pc.depth - h * n.dot(vrel) <= -shell) continue;
            VertexContact c;
            c.vertex = v;
            c.rigid = pc.rigid;
            c.normal = n;
            c.depth = pc.depth;
            c.x0 = points.col(i);
            c.rigid_velocity = pc.rigid_velocity;
            c.kn = cs.stiffness;
            const double mass = fem.vertex_mass[v];
            const double cn = 2.0 * cs.damping_ratio * std::sqrt(cs.stiffness * mass);
            const double mu = cs.friction * world.desc(pc.rigid).friction;
            const Vec3 vt = vrel - n * n.dot(vrel);
            // Normal load estimate: the spring's, or at least the point's share of holding itself.
            const double fn = cs.stiffness * std::max(pc.depth, 0.0);
            const double eta = mu * fn / std::max(vt.norm(), cs.friction_velocity);
            const Mat3 nn = n * n.transpose();
            c.D = cn * nn + eta * (Mat3::Identity() - nn);
            c.cn = cn;
            c.mu = mu;
            c.eta = eta;
            c.rigid_velocity_end = pc.rigid_velocity;
            // A dynamic body against a body in domains is solved with it (unified_solve), so a
            // stiff contact cannot make the explicit Bullet side unstable.
            c.coupled = d && model->scheme != CouplingScheme::TwoStep && world.is_dynamic(pc.rigid);
            c.rigid_arm = c.x0 - world.pose(pc.rigid).position;
            if (d) {
              c.domain = static_cast<int>(g);
              c.local = locals[static_cast<std::size_t>(i)];
              c.R = d->frame->R;
              c.r = c.x0 - d->frame->c;
            }
            forces.contacts.push_back(c);
          }
        }
        // Attachments: three axis springs (the contact model with n = x, y, z and d₀ = n·(a − x₀))
        // pull each attached vertex to its anchor a on the rigid body, which moves with it.
        for (const AttachedVertex& av : proxies.attached) {
          const RigidPose pose = world.pose(av.rigid);
          const Vec3 a = pose.position + pose.orientation * av.anchor_local;
          const Vec3 u = pose.velocity + pose.angular_velocity.cross(a - pose.position);
          const int v = av.vertex;
          VertexContact base;
          base.vertex = v;
          base.rigid = av.rigid;
          base.rigid_velocity = u;
          base.rigid_velocity_end = u;
          base.kn = av.stiffness;
          base.cn = 2.0 * av.damping_ratio * std::sqrt(av.stiffness * fem.vertex_mass[v]);
          base.attachment = true;
          if (model) {
            const int rv = model->runtime_vertex.empty() ? v : model->runtime_vertex[v];
            const int g = model->partition->domain_of_vertex[rv];
            const DomainRef& d = domains[static_cast<std::size_t>(g)];
            const int k = model->partition->local_index[rv];
            base.x0 = state.x.segment<3>(3 * v);
            base.domain = g;
            base.local = k;
            base.R = d.frame->R;
            base.r = base.x0 - d.frame->c;
            base.coupled = model->scheme != CouplingScheme::TwoStep && world.is_dynamic(av.rigid);
          } else {
            base.x0 = state.x.segment<3>(3 * v);
          }
          base.rigid_arm = base.x0 - pose.position;
          for (int axis = 0; axis < 3; ++axis) {
            VertexContact c = base;
            c.normal = Vec3::Unit(axis);
            c.depth = c.normal.dot(a - base.x0);
            c.D = base.cn * c.normal * c.normal.transpose();
            forces.contacts.push_back(c);
          }
        }
        if (forces.contacts.size() > capacity) {
          status.set(StepFlag::ContactCapacityExceeded);
          if (status.message.empty())
            status.message = "contact_detection: body '" + body.name + "': " + std::to_string(forces.contacts.size()) +
                             " contacts, more than the " + std::to_string(capacity) + " reserved at creation; the list grew";
        }
      });
  return status;
}

}  // namespace quilt
