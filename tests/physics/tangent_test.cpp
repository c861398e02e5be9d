// The full tangent of the unified system (issue 16) against central finite differences of the
// generalized force it linearises, block by block: elastic and coupling forces (with the
// velocity map's own change, ∂Gᵀ/∂Q f), user point forces through G, and the velocity
// Jacobian of the Coriolis, centrifugal and gyroscopic terms. The paper's symmetric matrix is
// checked to miss the geometric part by far more than the tolerance, so the test can fail.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>

#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/fictitious_forces.hpp"
#include "systems/step/state_update.hpp"
#include "systems/step/unified_assembly.hpp"
#include "tests/support/domain_scenes.hpp"

namespace quilt {
namespace {

struct Fixture {
  std::unique_ptr<World> world;
  SubspaceModel* model = nullptr;
  UnifiedSystem* sys = nullptr;
  StepForces* forces = nullptr;
  std::vector<DomainRef> domains;
  std::vector<RigidFrame> frames;
  std::vector<ReducedState> reduced;

  // The test owns the registry: every right.
  FullAccess owner() const { return FullAccess(world->registry()); }
  RigidFrame& frame(const DomainRef& d) const { return d.frame_for(owner().key<RigidFrame>()); }
  ReducedState& reduced_of(const DomainRef& d) const { return d.reduced_for(owner().key<ReducedState>()); }
  DomainForces& forces_of(const DomainRef& d) const { return d.forces_for(owner().key<DomainForces>()); }

  void save() {
    frames.clear();
    reduced.clear();
    for (const DomainRef& d : domains) frames.push_back(*d.frame), reduced.push_back(*d.reduced);
  }
  void restore() {
    for (std::size_t i = 0; i < domains.size(); ++i) frame(domains[i]) = frames[i], reduced_of(domains[i]) = reduced[i];
  }
  // Every stage at the domains' current state (fictitious forces without the Euler term),
  // as one step of the pipeline evaluates them; leaves sys holding F, K̃ and J.
  void evaluate() {
    for (const DomainRef& d : domains) {
      compute_local_positions(model->assembly->rest_x, *d.info, *d.basis, d.reduced->q, forces_of(d).local_positions);
      compute_fictitious_force(*d.sandwich, d.frame->R.transpose() * d.frame->w, Vec3::Zero(), *d.reduced,
                               forces_of(d).fictitious);
    }
    evaluate_domain_elasticity(*model, domains, true, false, owner().key<DomainForces>());
    evaluate_coupling(*model, domains, true, false, *sys);
    sys->newton_iterations = 0;
    assemble_force_and_stiffness(*model, domains, *forces, Vec3::Zero(), true, *sys);
  }
  // The whole generalized force (elastic, coupling, user, inertial) at the state displaced by δ
  // (in Q's units), with the saved velocities.
  VecX force_at(const VecX& delta) {
    restore();
    advance_domains(domains, delta, 1.0, CommonMotion::None,  // the map whose derivative is hG
                    StateWrite(owner().key<RigidFrame>(), owner().key<ReducedState>()));
    for (std::size_t i = 0; i < domains.size(); ++i) {
      reduced_of(domains[i]).qd = reduced[i].qd;
      frame(domains[i]).v = frames[i].v;
      frame(domains[i]).w = frames[i].w;
    }
    evaluate();
    VecX F = sys->force;
    restore();
    return F;
  }
  // The inertial terms at the state's positions with velocities Q.
  VecX inertial_at(const VecX& Q) {
    restore();
    for (const DomainRef& d : domains) {
      reduced_of(d).qd = Q.segment(d.offset, d.r);
      if (d.nq > d.r) frame(d).v = Q.segment<3>(d.offset + d.r), frame(d).w = Q.segment<3>(d.offset + d.r + 3);
    }
    evaluate();
    VecX F = sys->explicit_force;
    restore();
    return F;
  }
  // K̃ and J at the saved state.
  void tangent(MatX& K, MatX& J) {
    inertial_at([&] {
      VecX Q(model->dimension);
      gather_velocity(domains, Q);
      return Q;
    }());
    K = sys->stiffness;
    if (sys->inertial_stiffness.size() != 0) K += sys->inertial_stiffness;
    J = sys->fictitious_jacobian;
  }
};

struct SpinState {
  double E = 2e5;
  Vec3 omega = Vec3(0.5, 3.0, 8.0);
  double pull = 2.0;  ///< N on the tip, held
  int steps = 12;
};

Fixture spun_bar(InertiaModel inertia, TangentModel tangent, const SpinState& st = {}) {
  test::BeamSpec b = test::default_beam();
  b.size = Vec3(0.6, 0.1, 0.1);
  b.cells = {12, 2, 2};
  b.cuts = {0.2, 0.4};
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.material.youngs_modulus = st.E;
  b.modes = 8;
  b.linear_modes = 6;
  b.dt = 1.0 / 60.0;
  b.settings.inertia = inertia;
  b.settings.tangent = tangent;
  Fixture f;
  std::string err;
  f.world = test::make_world(test::make_beam_scene(b), &err);
  EXPECT_TRUE(f.world) << err;
  if (!f.world) return f;
  World& w = *f.world;
  const Mat3X X0 = w.positions(0);
  const int n = static_cast<int>(X0.cols());
  const Vec3 com = X0.rowwise().mean();
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) v.segment<3>(3 * k) = Vec3(0.1, 0, 0) + st.omega.cross(X0.col(k) - com);
  EXPECT_TRUE(w.set_state(0, x, v));
  // A pull on the tip while it spins: stressed, deformed and moving domains.
  for (int s = 0; s < st.steps; ++s) {
    EXPECT_TRUE(w.apply_vertex_force(0, n - 1, Vec3(0, 0, st.pull)).ok());
    EXPECT_TRUE(w.step().ok());
  }
  Registry& reg = w.registry();
  const Entity e = w.entity(0);
  f.model = &reg.get<SubspaceModel>(e);
  f.sys = &reg.get<UnifiedSystem>(e);
  f.forces = &reg.get<StepForces>(e);
  f.forces->point = {{n - 1, Vec3(0.3, -0.2, 2.0)}, {n / 2, Vec3(0.0, 1.0, 0.5)}};
  gather_domains(reg, *f.model, *f.model->partition, f.domains);
  f.save();
  return f;
}

// max over blocks (i, j) of ‖FD − analytic‖ / max(‖analytic block‖, floor).
double worst_block_error(const Fixture& f, const MatX& fd, const MatX& analytic, double floor) {
  double worst = 0.0;
  for (const DomainRef& a : f.domains)
    for (const DomainRef& b : f.domains) {
      const auto e = (fd.block(a.offset, b.offset, a.nq, b.nq) - analytic.block(a.offset, b.offset, a.nq, b.nq)).norm();
      const double s = std::max(analytic.block(a.offset, b.offset, a.nq, b.nq).norm(), floor);
      worst = std::max(worst, e / s);
    }
  return worst;
}

void check_tangent(InertiaModel inertia, const SpinState& st = {}) {
  Fixture f = spun_bar(inertia, TangentModel::Full, st);
  ASSERT_TRUE(f.model);
  ASSERT_TRUE(f.model->full_tangent);
  const int N = f.model->dimension;
  MatX K, J;
  f.tangent(K, J);
  MatX fdK(N, N), fdJ(N, N);
  const double eps = 1e-6;
  VecX Q0(N);
  gather_velocity(f.domains, Q0);
  for (int j = 0; j < N; ++j) {
    VecX d = VecX::Zero(N);
    d[j] = eps;
    fdK.col(j) = -(f.force_at(d) - f.force_at(-d)) / (2 * eps);
    fdJ.col(j) = (f.inertial_at(Q0 + d) - f.inertial_at(Q0 - d)) / (2 * eps);
  }
  const double floor = 1e-6 * K.norm();
  const double k_err = worst_block_error(f, fdK, K, floor);
  const double j_err = worst_block_error(f, fdJ, J, 1e-6 * J.norm());
  // The symmetric (paper) matrix: the same state without the geometric terms.
  Fixture p = spun_bar(inertia, TangentModel::Symmetric, st);
  MatX Ks, Js;
  p.tangent(Ks, Js);
  const double sym_err = worst_block_error(f, fdK, Ks, floor);
  const double asym = (K - K.transpose()).norm() / K.norm();
  std::printf("%s inertia, N = %d: elastic+coupling+point-force tangent vs FD: worst block %.2e (symmetric matrix: %.2e); "
              "inertial Jacobian vs FD: worst block %.2e; ‖K − Kᵀ‖/‖K‖ = %.2e\n",
              inertia == InertiaModel::Exact ? "exact" : "paper", N, k_err, sym_err, j_err, asym);
  EXPECT_LT(k_err, 1e-7);
  EXPECT_LT(j_err, 1e-6);
  if (st.pull != 0.0) {
    EXPECT_GT(sym_err, 100 * k_err);  // the paper's matrix misses them
  }
  EXPECT_GT(asym, 1e-8);
}

TEST(Tangent, FullUnifiedJacobianMatchesFiniteDifferencesPaperInertia) { check_tangent(InertiaModel::Paper); }
TEST(Tangent, FullUnifiedJacobianMatchesFiniteDifferencesExactInertia) { check_tangent(InertiaModel::Exact); }
TEST(Tangent, FullUnifiedJacobianMatchesFiniteDifferencesStiffSpin) {
  SpinState st;
  st.E = 1e7;
  st.omega = Vec3(0, 0, 10);
  st.pull = 0.0;
  st.steps = 5;
  check_tangent(InertiaModel::Paper, st);
}

// Newton on the step's equations: with the full tangent (the Jacobian of the residual) each
// iteration squares the error; the symmetric one converges linearly.
std::vector<double> newton_history(TangentModel tangent) {
  test::BeamSpec b = test::default_beam();
  b.size = Vec3(0.6, 0.1, 0.1);
  b.cells = {12, 2, 2};
  b.cuts = {0.2, 0.4};
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.material.youngs_modulus = 1e6;
  b.modes = 8;
  b.linear_modes = 6;
  b.dt = 1.0 / 60.0;
  b.settings.tangent = tangent;
  b.settings.newton_iterations = 4;
  b.settings.newton_tolerance = 1e-300;
  b.settings.line_search = false;
  b.settings.angular_momentum = AngularMomentum::Solver;
  std::string err;
  auto w = test::make_world(test::make_beam_scene(b), &err);
  EXPECT_TRUE(w) << err;
  if (!w) return {};
  const Mat3X X0 = w->positions(0);
  const int n = static_cast<int>(X0.cols());
  const Vec3 com = X0.rowwise().mean();
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) v.segment<3>(3 * k) = Vec3(1.0, 2.0, 6.0).cross(X0.col(k) - com);
  EXPECT_TRUE(w->set_state(0, x, v));
  for (int s = 0; s < 10; ++s) EXPECT_TRUE(w->step().ok());
  return w->registry().get<UnifiedSystem>(w->entity(0)).newton_residuals;
}

TEST(Tangent, NewtonConvergesQuadraticallyWithTheFullTangent) {
  const std::vector<double> full = newton_history(TangentModel::Full), sym = newton_history(TangentModel::Symmetric);
  ASSERT_GE(full.size(), 3u);
  ASSERT_GE(sym.size(), 3u);
  std::printf("relative residual after Newton iterations 1..%zu: full", full.size());
  for (double r : full) std::printf(" %.2e", r);
  std::printf("; symmetric");
  for (double r : sym) std::printf(" %.2e", r);
  std::printf("\n");
  // Full: the error drops by orders each iteration (measured 1e-3, 7e-7, 4e-11, 2e-13).
  EXPECT_LT(full[1], 1e-2 * full[0]);
  EXPECT_LT(full[2], 1e-9);
  // Symmetric: the second iterate is no better than the first (measured 1.9e-2, 5.4e-2).
  EXPECT_GT(sym[1], 0.1 * sym[0]);
}

// Contacts in the full tangent: the linearised spring Gᵀkₙnnᵀ G and the contact force turning
// with its domain's frame (∂Gᵀ/∂Q f), against finite differences of Gᵀ f(x(Q)) at three
// penetrating vertices, one per domain, each pressed by a spring along its own normal. A step
// with contacts keeps the paper's start-linearised symmetric terms (unified_assembly), so the
// full terms are forced on here: this checks them, not the step that stands aside. Isolated as
// (with contacts) − (without) in both the analytic matrix and the differences.
TEST(Tangent, ContactTermsOfTheFullTangentMatchFiniteDifferences) {
  Fixture f = spun_bar(InertiaModel::Paper, TangentModel::Full);
  ASSERT_TRUE(f.model);
  const int N = f.model->dimension;
  const PartitionData& part = *f.model->partition;
  const Mat3X x = f.world->positions(0);
  f.forces->point.clear();
  std::vector<VertexContact> contacts;
  const Vec3 normals[3] = {Vec3(0.2, 0.1, 1.0).normalized(), Vec3(-0.5, 0.8, 0.3).normalized(), Vec3(0.0, -1.0, 0.4).normalized()};
  for (int want = 0; want < 3; ++want) {
    int v = 0;
    while (part.domain_of_vertex[v] != want) ++v;
    v += 3 * want;  // not the domain's first vertex
    while (part.domain_of_vertex[v] != want) ++v;
    VertexContact c;
    c.vertex = v;
    c.domain = want;
    c.local = part.local_index[v];
    c.normal = normals[want];
    c.depth = 4e-3;
    c.x0 = x.col(v) + Vec3(1e-3, -2e-3, 5e-4);  // off the vertex: the spring's point is not where it is now
    c.kn = 3e4 * (want + 1);
    contacts.push_back(c);
  }
  // F and K̃ of the elastic, coupling and contact terms at the state displaced by δ, the full
  // terms forced (the Newton-iteration path: explicit terms and the contact flag left alone).
  auto assemble = [&](const VecX& delta, bool with_contacts, MatX* K) {
    f.restore();
    advance_domains(f.domains, delta, 1.0, CommonMotion::None, StateWrite(f.owner().key<RigidFrame>(), f.owner().key<ReducedState>()));
    for (const DomainRef& d : f.domains)
      compute_local_positions(f.model->assembly->rest_x, *d.info, *d.basis, d.reduced->q, f.forces_of(d).local_positions);
    evaluate_domain_elasticity(*f.model, f.domains, true, false, f.owner().key<DomainForces>());
    evaluate_coupling(*f.model, f.domains, true, false, *f.sys);
    f.forces->contacts = with_contacts ? contacts : std::vector<VertexContact>{};
    f.sys->newton_iterations = 1;
    f.sys->full_step = true;
    assemble_force_and_stiffness(*f.model, f.domains, *f.forces, Vec3::Zero(), true, *f.sys);
    VecX F = f.sys->force;
    if (K) *K = f.sys->stiffness;
    f.restore();
    return F;
  };
  MatX Kw, Ko;
  assemble(VecX::Zero(N), true, &Kw);
  assemble(VecX::Zero(N), false, &Ko);
  const MatX K = Kw - Ko;
  MatX fd(N, N);
  // The contact part is a small difference of large totals: at 1e-6 round-off dominates (3.5e-7),
  // at 1e-3 truncation (3.8e-8); 1e-4 and 3e-4 both give 3.4e-9.
  const double eps = 1e-4;
  for (int j = 0; j < N; ++j) {
    VecX d = VecX::Zero(N);
    d[j] = eps;
    const VecX Fp = assemble(d, true, nullptr) - assemble(d, false, nullptr);
    const VecX Fm = assemble(-d, true, nullptr) - assemble(-d, false, nullptr);
    fd.col(j) = -(Fp - Fm) / (2 * eps);
  }
  const double err = worst_block_error(f, fd, K, 1e-6 * K.norm());
  // Without the contact force's turn with the frame (the spring alone, as a contact step has it).
  MatX spring = MatX::Zero(N, N);
  for (const VertexContact& c : contacts) {
    const DomainRef& d = f.domains[static_cast<std::size_t>(c.domain)];
    Eigen::Matrix<double, 3, Eigen::Dynamic> G = Eigen::Matrix<double, 3, Eigen::Dynamic>::Zero(3, d.nq);
    const Vec3 local = rest_local(f.model->assembly->rest_x, *d.info, c.vertex) + d.basis->U.middleRows<3>(3 * c.local) * d.reduced->q;
    velocity_map(d, c.local, local, G);
    spring.block(d.offset, d.offset, d.nq, d.nq) += G.transpose() * (c.kn * c.normal * c.normal.transpose()) * G;
  }
  const double spring_err = worst_block_error(f, fd, spring, 1e-6 * K.norm());
  std::printf("contact terms of the full tangent vs FD: worst block %.2e (the spring alone: %.2e); ‖K_contact‖ = %.3e\n",
              err, spring_err, K.norm());
  EXPECT_LT(err, 1e-7);
  EXPECT_GT(spring_err, 100 * err);  // the turning force is there and measured
}

}  // namespace
}  // namespace quilt
