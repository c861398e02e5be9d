// quilt bench peer --out DIR [--steps N] [--youngs E]
// quilt against a peer engine on the same clamped beam: Bullet 3.24's own soft bodies (Debian's
// double-precision build, the -float64 libraries quilt already links). The beam is 1 × 0.1 × 0.1 m,
// 20 × 4 × 4 cells (1,920 tets of engine/fem/box_mesh), stable Neo-Hookean E = 1e6 Pa (or --youngs),
// ν = 0.3, ρ = 1000, gravity, clamped at x = 0, h = 1/90 s, 180 steps (2 s) unless --steps. Bullet
// gets exactly quilt's tet mesh and lumped vertex masses (clamped vertices mass 0), so every vertex
// corresponds one to one. Rows of DIR/peer.csv (method,config,ms_per_step,rms_error_over_diagonal,
// peak_tip,...):
//  - quilt full (the reference: Newton to tolerance), subspace (20 modes), multidomain (2 × 20);
//  - Bullet btDeformableMultiBodyDynamicsWorld with btDeformableNeoHookeanForce (the same stable
//    Neo-Hookean energy as quilt's when given quilt's Lamé-matched μ', λ'; damping 0 like quilt):
//    its default mode (elastic forces explicit, only damping implicit) at one step per h and with
//    32 substeps, and its Newton mode (setImplicit) with the default KKT solve and with the
//    projected CG (setUseProjection, which also turns on Bullet's strain limiting), ± line search;
//    and btDeformableLinearElasticityForce (corotated linear: a different material);
//  - Bullet btSoftBody in btSoftRigidDynamicsWorld: position-based links on every tet edge — not a
//    FEM: no Young's modulus, its stiffness is kLST × position iterations — over a small grid.
// Error = RMS over the run of the vertex position error against quilt full, divided by the rest
// bounding-box diagonal; peak_tip = the largest tip displacement. DIR/peer.png charts error
// against ms/step (log-log, labelled). ms/step = median over the run on this machine (quilt on its
// OpenMP threads, Bullet on one). A peer run that diverges is reported in the table, not an error.
// Typical run time on 2 shared cores: about 1.5 minutes (Bullet's Newton modes, 5 × up to 300 CG
// iterations per step, take most of it); --steps 20: about 10 s. Exit codes: 0 ok, 2 bad
// options, 3 a simulation could not be set up, 4 an output could not be written.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include <BulletCollision/BroadphaseCollision/btDbvtBroadphase.h>
#include <BulletCollision/CollisionDispatch/btCollisionDispatcher.h>
#include <BulletDynamics/ConstraintSolver/btSequentialImpulseConstraintSolver.h>
#include <BulletSoftBody/btDeformableBodySolver.h>
#include <BulletSoftBody/btDeformableGravityForce.h>
#include <BulletSoftBody/btDeformableLinearElasticityForce.h>
#include <BulletSoftBody/btDeformableMultiBodyConstraintSolver.h>
#include <BulletSoftBody/btDeformableMultiBodyDynamicsWorld.h>
#include <BulletSoftBody/btDeformableNeoHookeanForce.h>
#include <BulletSoftBody/btSoftBody.h>
#include <BulletSoftBody/btSoftBodyRigidBodyCollisionConfiguration.h>
#include <BulletSoftBody/btSoftRigidDynamicsWorld.h>

#include "commands/bench_output.hpp"
#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/util/profile.hpp"

namespace quilt::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

const double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string fmt_double(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", v);
  return buf;
}

struct PeerOpts {
  std::string out, steps_text, youngs_text;
  int steps = 180;
  double youngs = 1e6;
};

struct Beam {
  Vec3 size = Vec3(1.0, 0.1, 0.1);
  std::array<int, 3> cells = {20, 4, 4};
  double youngs = 1e6, poisson = 0.3, density = 1000.0;
  double dt = 1.0 / 90.0;
  Vec3 gravity = Vec3(0.0, 0.0, -9.81);
};

/// One simulated trajectory: vertex positions after every step (3n each), ms per step.
struct Run {
  std::string method, config;
  std::vector<VecX> x;
  std::vector<double> ms;
  bool diverged = false;
  int diverged_step = -1;
  std::string note;
  std::string label;  ///< short name on the chart
  // filled by compare()
  double ms_per_step = kNaN, rms_error = kNaN, peak_tip = kNaN, final_tip_z = kNaN;
};

struct SetupError {
  std::string message;
};

SceneDesc quilt_scene(const Beam& b, BodyMethod method) {
  SceneDesc s;
  s.path = std::string("peer_") + std::string(to_string(method)) + ".toml";
  s.settings.dt = b.dt;
  s.settings.gravity = b.gravity;
  s.settings.reconstruct = ReconstructMode::All;  // every vertex is compared
  BodyDesc d;
  d.name = "beam";
  d.mesh.generated_box = true;
  d.mesh.box_size = b.size;
  d.mesh.box_cells = b.cells;
  d.method = method;
  d.material.model = MaterialModel::NeoHookean;
  d.material.youngs_modulus = b.youngs;
  d.material.poisson_ratio = b.poisson;
  d.material.density = b.density;
  if (method == BodyMethod::Multidomain) {
    d.has_domains = true;
    d.partition.method = PartitionMethod::Planes;
    d.partition.planes.push_back(Eigen::Vector4d(1.0, 0.0, 0.0, 0.5 * b.size.x()));
  }
  d.basis.modes = 20;
  d.pins.push_back({Vec3(-1e-6, -1.0, -1.0), Vec3(1e-6, 1.0, 1.0)});
  d.probes.push_back({"tip", Vec3(b.size.x(), b.size.y() / 2, b.size.z() / 2)});
  s.bodies.push_back(d);
  return s;
}

std::unique_ptr<World> build_quilt(const Beam& b, BodyMethod method) {
  Warnings w;
  auto r = World::create(quilt_scene(b, method), w);
  for (const auto& s : w) std::fprintf(stderr, "warning: %s\n", s.c_str());
  if (!r.ok()) throw SetupError{"quilt " + std::string(to_string(method)) + ": " + r.error().to_string()};
  return std::move(r.value());
}

bool sane(const VecX& x, const VecX& rest, double L) {
  if (!x.allFinite()) return false;
  return (x - rest).cwiseAbs().maxCoeff() < 10.0 * L;
}

Run run_quilt(const Beam& b, BodyMethod method, const std::string& config, int steps, const VecX& rest) {
  Run r;
  r.method = "quilt " + std::string(to_string(method));
  r.config = config;
  auto world = build_quilt(b, method);
  for (int s = 0; s < steps; ++s) {
    const auto t0 = Clock::now();
    const StepStatus st = world->step();
    r.ms.push_back(ms_since(t0));
    if (st.failed()) {
      r.diverged = true, r.diverged_step = s, r.note = st.message;
      break;
    }
    const Mat3X x = world->positions(0);
    r.x.push_back(Eigen::Map<const VecX>(x.data(), x.size()));
    if (!sane(r.x.back(), rest, b.size.x())) {
      r.diverged = true, r.diverged_step = s, r.note = "left the 10 L box";
      break;
    }
  }
  return r;
}

// --- Bullet ----------------------------------------------------------------------------------

btVector3 bt(const Vec3& v) { return btVector3(v.x(), v.y(), v.z()); }

/// The beam as a Bullet soft body: quilt's vertices, lumped masses (0 = clamped) and tets.
btSoftBody* make_soft_body(btSoftBodyWorldInfo& info, const TetMesh& mesh, const VecX& mass,
                           const std::vector<char>& pinned) {
  const int n = mesh.vertex_count();
  std::vector<btVector3> x(static_cast<std::size_t>(n));
  std::vector<btScalar> m(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) {
    x[static_cast<std::size_t>(k)] = bt(mesh.rest_positions.col(k));
    m[static_cast<std::size_t>(k)] = pinned[static_cast<std::size_t>(k)] ? 0.0 : mass[k];
  }
  auto* psb = new btSoftBody(&info, n, x.data(), m.data());
  for (int k = 0; k < n; ++k) psb->m_nodes[k].index = k;
  for (const auto& t : mesh.tets) psb->appendTetra(t[0], t[1], t[2], t[3]);
  psb->m_sleepingThreshold = 0;
  psb->setActivationState(DISABLE_DEACTIVATION);
  return psb;
}

void read_nodes(const btSoftBody& psb, VecX& out) {
  out.resize(3 * psb.m_nodes.size());
  for (int k = 0; k < psb.m_nodes.size(); ++k) {
    const btVector3& p = psb.m_nodes[k].m_x;
    out.segment<3>(3 * k) = Vec3(p.x(), p.y(), p.z());
  }
}

/// The unique edges of the tets (the links of a volumetric btSoftBody).
std::vector<std::array<int, 2>> tet_edges(const TetMesh& mesh) {
  std::set<std::pair<int, int>> e;
  for (const auto& t : mesh.tets)
    for (int i = 0; i < 4; ++i)
      for (int j = i + 1; j < 4; ++j) e.insert({std::min(t[i], t[j]), std::max(t[i], t[j])});
  std::vector<std::array<int, 2>> out;
  for (const auto& [a, b] : e) out.push_back({a, b});
  return out;
}

/// Boundary triangles (faces used by one tet), outward; btSoftBody's volume is taken over them.
std::vector<std::array<int, 3>> boundary_faces(const TetMesh& mesh) {
  std::map<std::array<int, 3>, std::pair<int, std::array<int, 3>>> faces;
  for (const auto& t : mesh.tets) {
    const std::array<std::array<int, 3>, 4> f = {{{t[1], t[2], t[3]}, {t[0], t[3], t[2]}, {t[0], t[1], t[3]}, {t[0], t[2], t[1]}}};
    for (const auto& tri : f) {
      std::array<int, 3> key = tri;
      std::sort(key.begin(), key.end());
      auto& slot = faces[key];
      ++slot.first;
      slot.second = tri;
    }
  }
  std::vector<std::array<int, 3>> out;
  for (const auto& [k, v] : faces)
    if (v.first == 1) out.push_back(v.second);
  return out;
}

struct BulletInput {
  const TetMesh* mesh = nullptr;
  VecX mass;
  std::vector<char> pinned;
  VecX rest;
  Beam beam;
  int steps = 0;
};

/// Steps a Bullet world, recording node positions; stops when the nodes leave the sane box.
template <class StepFn>
void bullet_loop(Run& r, const BulletInput& in, btSoftBody& psb, StepFn&& step) {
  VecX x;
  for (int s = 0; s < in.steps; ++s) {
    const auto t0 = Clock::now();
    step();
    r.ms.push_back(ms_since(t0));
    read_nodes(psb, x);
    r.x.push_back(x);
    if (!sane(x, in.rest, in.beam.size.x())) {
      r.diverged = true, r.diverged_step = s;
      r.note = x.allFinite() ? "diverged: a node left the 10 L box" : "diverged: non-finite node positions";
      r.x.pop_back();
      break;
    }
  }
}

enum class DeformableModel { NeoHookean, LinearElasticity };

struct DeformableConfig {
  DeformableModel model = DeformableModel::NeoHookean;
  bool implicit = false;    ///< world->setImplicit: Newton on backward Euler (else elastic forces explicit)
  bool projection = false;  ///< world->setUseProjection: CG with projected constraints (+ Bullet's strain limiting)
  bool line_search = false;
  int substeps = 1;         ///< internal steps per h
  int newton = 5;           ///< Bullet's default cap
  double newton_tolerance = 1e-4;  ///< Bullet's default (absolute residual norm)
  double damping = 0.0;     ///< Bullet's Neo-Hookean damping factor (its default 0.05); quilt: none
  std::string label;
  std::string short_label;
};

/// Bullet's deformable body solver with its protected Newton settings reachable.
struct TunableDeformableSolver : btDeformableBodySolver {
  void set_newton(int iterations, double tolerance) {
    m_maxNewtonIterations = iterations;
    m_newtonTolerance = tolerance;
  }
};

Run run_bullet_deformable(const BulletInput& in, const DeformableConfig& c) {
  Run r;
  r.method = c.model == DeformableModel::NeoHookean ? "bullet deformable neohookean" : "bullet deformable corotated-linear";
  r.config = c.label;
  r.label = c.short_label;
  auto collision = std::make_unique<btSoftBodyRigidBodyCollisionConfiguration>();
  auto dispatcher = std::make_unique<btCollisionDispatcher>(collision.get());
  auto broadphase = std::make_unique<btDbvtBroadphase>();
  auto body_solver = std::make_unique<TunableDeformableSolver>();
  body_solver->set_newton(c.newton, c.newton_tolerance);
  auto solver = std::make_unique<btDeformableMultiBodyConstraintSolver>();
  solver->setDeformableSolver(body_solver.get());
  auto world = std::make_unique<btDeformableMultiBodyDynamicsWorld>(dispatcher.get(), broadphase.get(), solver.get(),
                                                                    collision.get(), body_solver.get());
  const btVector3 g = bt(in.beam.gravity);
  world->setGravity(g);
  btSoftBodyWorldInfo& info = world->getWorldInfo();
  info.m_gravity = g;
  info.m_sparsesdf.setDefaultVoxelsz(0.25);
  info.m_sparsesdf.Reset();
  world->setImplicit(c.implicit);
  world->setLineSearch(c.line_search);
  world->setUseProjection(c.projection);
  btSoftBody* psb = make_soft_body(info, *in.mesh, in.mass, in.pinned);
  psb->initializeDmInverse();
  psb->m_tetraScratches.resize(psb->m_tetras.size());
  psb->m_tetraScratchesTn.resize(psb->m_tetras.size());
  psb->m_cfg.collisions = 0;  // no contact in this scene
  psb->m_cfg.drag = 0;
  world->addSoftBody(psb);
  auto gravity = std::make_unique<btDeformableGravityForce>(g);
  world->addForce(psb, gravity.get());
  // quilt's stable Neo-Hookean uses Smith et al.'s Lamé matching (μ' = 4/3 μ, λ' = λ + 5/6 μ);
  // Bullet's force takes μ', λ' as given, so hand it the matched pair: the same energy.
  Material mat;
  mat.youngs_modulus = in.beam.youngs, mat.poisson_ratio = in.beam.poisson;
  std::unique_ptr<btDeformableLagrangianForce> elastic;
  if (c.model == DeformableModel::NeoHookean)
    elastic = std::make_unique<btDeformableNeoHookeanForce>(4.0 / 3.0 * mat.mu(), mat.lambda() + 5.0 / 6.0 * mat.mu(),
                                                            c.damping);
  else
    elastic = std::make_unique<btDeformableLinearElasticityForce>(mat.mu(), mat.lambda(), c.damping, c.damping);
  world->addForce(psb, elastic.get());
  const double h = in.beam.dt;
  bullet_loop(r, in, *psb, [&] {
    if (c.substeps <= 1)
      world->stepSimulation(h, 0);
    else
      world->stepSimulation(h, c.substeps, h / c.substeps);
  });
  world->removeSoftBody(psb);
  delete psb;
  world.reset();
  return r;
}

struct LinkConfig {
  double kLST = 1.0;
  int piterations = 10;
  double kVC = 0.0;  ///< volume conservation (0: off)
};

Run run_bullet_softbody(const BulletInput& in, const LinkConfig& c) {
  Run r;
  r.method = "bullet softbody links";
  char cfg[96];
  std::snprintf(cfg, sizeof cfg, "kLST=%g piter=%d%s", c.kLST, c.piterations,
                c.kVC > 0 ? (" kVC=" + std::to_string(static_cast<int>(c.kVC))).c_str() : "");
  r.config = cfg;
  char lab[64];
  std::snprintf(lab, sizeof lab, "bt links k=%g it=%d%s", c.kLST, c.piterations, c.kVC > 0 ? " +vol" : "");
  r.label = lab;
  auto collision = std::make_unique<btSoftBodyRigidBodyCollisionConfiguration>();
  auto dispatcher = std::make_unique<btCollisionDispatcher>(collision.get());
  auto broadphase = std::make_unique<btDbvtBroadphase>();
  auto solver = std::make_unique<btSequentialImpulseConstraintSolver>();
  auto world = std::make_unique<btSoftRigidDynamicsWorld>(dispatcher.get(), broadphase.get(), solver.get(), collision.get());
  const btVector3 g = bt(in.beam.gravity);
  world->setGravity(g);
  btSoftBodyWorldInfo& info = world->getWorldInfo();
  info.m_gravity = g;
  info.air_density = 0;
  info.m_broadphase = broadphase.get();
  info.m_dispatcher = dispatcher.get();
  info.m_sparsesdf.Initialize();
  btSoftBody* psb = make_soft_body(info, *in.mesh, in.mass, in.pinned);
  btSoftBody::Material* pm = psb->m_materials[0];
  pm->m_kLST = c.kLST;
  pm->m_kAST = c.kLST;
  pm->m_kVST = c.kLST;
  for (const auto& e : tet_edges(*in.mesh)) psb->appendLink(e[0], e[1], pm, false);
  if (c.kVC > 0) {
    for (const auto& f : boundary_faces(*in.mesh)) psb->appendFace(f[0], f[1], f[2], pm);
    psb->m_cfg.kVC = c.kVC;
    psb->setPose(true, false);
  }
  psb->m_cfg.piterations = c.piterations;
  psb->m_cfg.kDP = 0;
  psb->m_cfg.kDG = 0;
  psb->m_cfg.kLF = 0;
  psb->m_cfg.collisions = 0;
  world->addSoftBody(psb);
  const double h = in.beam.dt;
  bullet_loop(r, in, *psb, [&] { world->stepSimulation(h, 0); });
  world->removeSoftBody(psb);
  delete psb;
  world.reset();
  return r;
}

// --- comparison and output -------------------------------------------------------------------

void compare(Run& r, const Run& ref, const VecX& rest, int tip, double diagonal) {
  r.ms_per_step = median(r.ms);
  const std::size_t n = std::min(r.x.size(), ref.x.size());
  double sum = 0;
  std::size_t count = 0;
  r.peak_tip = 0;
  for (std::size_t s = 0; s < n; ++s) {
    const VecX d = r.x[s] - ref.x[s];
    sum += d.squaredNorm();
    count += static_cast<std::size_t>(d.size() / 3);
  }
  for (const VecX& x : r.x) r.peak_tip = std::max(r.peak_tip, (x.segment<3>(3 * tip) - rest.segment<3>(3 * tip)).norm());
  if (count > 0) r.rms_error = std::sqrt(sum / static_cast<double>(count)) / diagonal;
  if (!r.x.empty()) r.final_tip_z = r.x.back()[3 * tip + 2];
}


/// The 1-minute load average (timings on shared cores depend on it), or "?".
std::string load_average() {
  std::FILE* f = std::fopen("/proc/loadavg", "r");
  double l = -1;
  if (f) {
    if (std::fscanf(f, "%lf", &l) != 1) l = -1;
    std::fclose(f);
  }
  return l < 0 ? "?" : fmt_double(l);
}


int run_peer(const PeerOpts& o) {
  const auto t_all = Clock::now();
  std::error_code ec;
  fs::create_directories(o.out, ec);
  if (ec || !fs::is_directory(o.out)) {
    std::fprintf(stderr, "error: bench peer: cannot create --out directory '%s': %s\n", o.out.c_str(),
                 ec ? ec.message().c_str() : "not a directory");
    return 2;
  }
  Beam beam;
  beam.youngs = o.youngs;
  std::printf("quilt bench peer: clamped beam 1 x 0.1 x 0.1 m, %d x %d x %d cells, stable Neo-Hookean E = %.3g Pa, "
              "nu = %.2f, rho = %.0f, gravity, h = 1/90 s, %d steps\n\n",
              beam.cells[0], beam.cells[1], beam.cells[2], beam.youngs, beam.poisson, beam.density, o.steps);
  std::fflush(stdout);

  // The reference, and the mesh, masses and clamp Bullet is given.
  auto ref_world = build_quilt(beam, BodyMethod::Full);
  BulletInput in;
  in.beam = beam;
  in.steps = o.steps;
  in.mesh = &ref_world->registry().get<TetMesh>(ref_world->entity(0));
  in.mass = ref_world->registry().get<FemModel>(ref_world->entity(0)).vertex_mass;
  {
    const Mat3X X = ref_world->positions(0);
    in.rest = Eigen::Map<const VecX>(X.data(), X.size());
    in.pinned.assign(static_cast<std::size_t>(X.cols()), 0);
    for (Eigen::Index k = 0; k < X.cols(); ++k) in.pinned[static_cast<std::size_t>(k)] = X(0, k) <= 1e-6;
  }
  const Mat3X X = Eigen::Map<const Mat3X>(in.rest.data(), 3, in.rest.size() / 3);
  const double diagonal = (X.rowwise().maxCoeff() - X.rowwise().minCoeff()).norm();
  int tip = 0;
  (X.colwise() - Vec3(beam.size.x(), beam.size.y() / 2, beam.size.z() / 2)).colwise().squaredNorm().minCoeff(&tip);

  std::vector<Run> runs;
  auto t0 = Clock::now();
  runs.push_back(run_quilt(beam, BodyMethod::Full, "Newton to 1e-6 (reference)", o.steps, in.rest));
  if (runs[0].diverged) throw SetupError{"the quilt full-space reference failed: " + runs[0].note};
  runs.push_back(run_quilt(beam, BodyMethod::Subspace, "20 modes, 1 Newton step", o.steps, in.rest));
  runs.push_back(run_quilt(beam, BodyMethod::Multidomain, "2 x 20 modes, 1 Newton step", o.steps, in.rest));
  std::fprintf(stderr, "quilt runs: %.1f s\n", seconds_since(t0));
  t0 = Clock::now();
  {
    std::vector<DeformableConfig> configs;
    auto add = [&](DeformableConfig c) { configs.push_back(c); };
    using DM = DeformableModel;
    // Bullet's default: elastic forces explicit (only damping implicit), one step per h; then
    // the same with 32 substeps (under the explicit limit ~ l sqrt(rho/E)); its Newton mode
    // without and with projection (the projected CG also turns on Bullet's strain limiting).
    add({DM::NeoHookean, false, false, false, 1, 5, 1e-4, 0.0, "explicit elastic (default), 1 step per h", "bt NH explicit"});
    add({DM::NeoHookean, false, false, false, 32, 5, 1e-4, 0.0, "explicit elastic, 32 substeps per h", "bt NH explicit x32"});
    add({DM::NeoHookean, true, false, false, 1, 5, 1e-4, 0.0, "Newton <= 5 it, KKT (default)", "bt NH Newton KKT"});
    add({DM::NeoHookean, true, true, false, 1, 5, 1e-4, 0.0, "Newton <= 5 it, projection", "bt NH Newton proj"});
    add({DM::NeoHookean, true, true, true, 1, 5, 1e-4, 0.0, "Newton <= 5 it, projection, line search", "bt NH Newton proj+LS"});
    add({DM::LinearElasticity, false, false, false, 32, 5, 1e-4, 0.0, "explicit elastic, 32 substeps per h", "bt corot explicit x32"});
    add({DM::LinearElasticity, true, true, false, 1, 5, 1e-4, 0.0, "Newton <= 5 it, projection", "bt corot Newton proj"});
    for (const auto& c : configs) runs.push_back(run_bullet_deformable(in, c));
  }
  std::fprintf(stderr, "bullet deformable runs: %.1f s\n", seconds_since(t0));
  t0 = Clock::now();
  for (double k : {0.1, 1.0})
    for (int it : {2, 10, 50, 200}) runs.push_back(run_bullet_softbody(in, {k, it, 0.0}));
  runs.push_back(run_bullet_softbody(in, {1.0, 10, 20.0}));
  std::fprintf(stderr, "bullet softbody runs: %.1f s\n", seconds_since(t0));
  for (Run& r : runs) {
    compare(r, runs[0], in.rest, tip, diagonal);
    if (!r.diverged && r.peak_tip < 1e-9 && runs[0].peak_tip > 1e-6 && r.note.empty())
      r.note = "no motion: the nodes never left the rest shape";
  }

  int status = 0;
  std::ostringstream csv;
  csv.precision(10);
  csv << "method,config,ms_per_step,rms_error_over_diagonal,peak_tip,final_tip_z,steps,diverged_step,note\n";
  for (const Run& r : runs)
    csv << r.method << ',' << csv_safe(r.config) << ',' << r.ms_per_step << ',' << r.rms_error << ',' << r.peak_tip << ','
        << r.final_tip_z << ',' << r.ms.size() << ',' << r.diverged_step << ',' << csv_safe(r.note) << '\n';
  const std::string csv_path = (fs::path(o.out) / "peer.csv").string();
  if (auto st = write_file_atomic(csv_path, csv.str()); !st.ok()) {
    std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
    status = 4;
  }
  {
    // Three groups (quilt, Bullet deformable, Bullet links); of the links grid only the closest
    // configuration is labelled, labels alternate above and below their points.
    std::size_t best_links = 0;
    for (std::size_t i = 0; i < runs.size(); ++i)
      if (runs[i].method == "bullet softbody links" &&
          (best_links == 0 || runs[i].rms_error < runs[best_links].rms_error))
        best_links = i;
    std::ostringstream gp, blocks[3];
    gp << "set logscale xy\nset grid\nset key top right\nset xlabel 'ms per step (median)'\n"
       << "set ylabel 'RMS vertex error / bbox diagonal (vs quilt full)'\nset format y '10^{%L}'\n"
       << "set title 'clamped beam, E = " << beam.youngs << ", h = 1/90, " << o.steps
       << " steps: quilt vs Bullet 3.24 (reference: quilt full space)'\n"
       << "set offsets graph 0.05, graph 0.25, graph 0.1, graph 0.1\n";
    int n_label = 0;
    for (std::size_t i = 1; i < runs.size(); ++i) {
      const Run& r = runs[i];
      if (!(r.rms_error > 0) || !(r.ms_per_step > 0)) continue;
      const int group = r.method.rfind("quilt", 0) == 0 ? 0 : r.method == "bullet softbody links" ? 2 : 1;
      std::string label = r.label.empty() ? r.method : r.label;
      if (r.diverged) label += " (diverged)";
      if (group == 2 && i != best_links) label.clear();
      for (char& c : label)
        if (c == '"') c = '\'';
      blocks[group] << r.ms_per_step << ' ' << r.rms_error << " \"" << label << "\" "
                    << r.rms_error * (label.empty() ? 1.0 : std::array<double, 3>{1.4, 0.7, 1.0}[n_label++ % 3]) << '\n';
    }
    const char* titles[3] = {"quilt", "Bullet deformable (FEM)", "Bullet btSoftBody links (grid)"};
    const int pts[3] = {7, 5, 9};
    std::string plot = "plot ";
    for (int g = 0; g < 3; ++g) {
      gp << "$g" << g << " << EOD\n" << blocks[g].str() << "EOD\n";
      plot += std::string(g ? ", " : "") + "$g" + std::to_string(g) + " using 1:2 with points pt " +
              std::to_string(pts[g]) + " ps 2 lc " + std::to_string(g + 1) + " title '" + titles[g] + "', $g" +
              std::to_string(g) + " using 1:4:3 with labels left offset 1.2,0 font ',8' notitle";
    }
    gp << plot;
    const std::string png = (fs::path(o.out) / "peer.png").string();
    if (!draw_png(png, 1100, 650, gp.str())) {
      std::fprintf(stderr, "error: gnuplot could not draw %s (is gnuplot installed?)\n", png.c_str());
      status = 4;
    }
  }
  std::printf("%-34s %-42s %9s %12s %9s %9s %s\n", "method", "config", "ms/step", "rms err/diag", "peak tip",
              "tip z end", "note");
  for (const Run& r : runs)
    std::printf("%-34s %-42s %9.3f %12.3e %9.4f %9.4f %s\n", r.method.c_str(), r.config.c_str(), r.ms_per_step,
                r.rms_error, r.peak_tip, r.final_tip_z,
                r.diverged ? ("diverged at step " + std::to_string(r.diverged_step) + ": " + r.note).c_str() : r.note.c_str());
  std::printf("\nreference: quilt full, peak tip displacement %.4f m, bbox diagonal %.4f m\n", runs[0].peak_tip, diagonal);
  std::printf("caveats: btSoftBody links are position-based constraints on tet edges, not a FEM: they have no Young's\n"
              "modulus, and their stiffness depends on kLST and the iteration count (and on h), so no configuration\n"
              "is the same material; the grid above shows how close each gets. Bullet's 'linear elasticity' force is\n"
              "corotated linear (strain of R^T F) with the unrotated linear stiffness as its Hessian: a different\n"
              "material from quilt's. Bullet's Neo-Hookean is the same energy as quilt's (given the matched mu', lambda').\n"
              "Bullet runs on one thread; quilt on its OpenMP threads.\n");
  std::printf("total run time %.1f s (load average at the end: %s)\n", seconds_since(t_all), load_average().c_str());
  return status;
}

bool parse_int(const std::string& s, int& out) {
  char* end = nullptr;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (s.empty() || *end != '\0' || v < 1 || v > 1000000) return false;
  out = static_cast<int>(v);
  return true;
}

bool parse_positive(const std::string& s, double& out) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0' || !(v > 0) || !std::isfinite(v)) return false;
  out = v;
  return true;
}

}  // namespace

void add_bench_peer_command(CLI::App& bench, int& exit_code) {
  auto o = std::make_shared<PeerOpts>();
  CLI::App* pc = bench.add_subcommand("peer", "the clamped beam in quilt and in Bullet 3.24's soft bodies: error vs ms/step");
  pc->add_option("--out", o->out, "output directory (created): peer.csv, peer.png");
  pc->add_option("--steps", o->steps_text, "steps of h = 1/90 s (default 180 = 2 s)");
  pc->add_option("--youngs", o->youngs_text, "Young's modulus, Pa (default 1e6)");
  pc->allow_extras();  // unknown arguments are reported below with exit code 2
  pc->callback([o, pc, &exit_code] {
    if (!pc->remaining().empty()) {
      std::fprintf(stderr, "error: bench peer: unknown argument '%s' (options: --out DIR [--steps N] [--youngs E])\n",
                   pc->remaining().front().c_str());
      exit_code = 2;
      return;
    }
    if (o->out.empty()) {
      std::fprintf(stderr, "error: bench peer: --out DIR is required\n");
      exit_code = 2;
      return;
    }
    if (!o->steps_text.empty() && !parse_int(o->steps_text, o->steps)) {
      std::fprintf(stderr, "error: bench peer: --steps must be an integer in [1, 1000000], got '%s'\n", o->steps_text.c_str());
      exit_code = 2;
      return;
    }
    if (!o->youngs_text.empty() && !parse_positive(o->youngs_text, o->youngs)) {
      std::fprintf(stderr, "error: bench peer: --youngs must be a positive number of pascals, got '%s'\n",
                   o->youngs_text.c_str());
      exit_code = 2;
      return;
    }
    try {
      exit_code = run_peer(*o);
    } catch (const SetupError& e) {
      std::fprintf(stderr, "error: bench peer: %s\n", e.message.c_str());
      exit_code = 3;
    }
  });
}

}  // namespace quilt::cli
