#include "quilt/engine/io/scene_toml.hpp"

#include <toml.hpp>

#include "quilt/engine/util/hash.hpp"

#include <algorithm>
#include <charconv>
#include <cctype>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <cmath>
#include <filesystem>
#include <optional>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

namespace quilt {
namespace {

using Value = toml::basic_value<toml::discard_comments, std::map, std::vector>;

int line_of(const Value& v) { return static_cast<int>(v.location().line()); }
constexpr int kFromOverride = -1;  // SceneDesc::key_lines: the key came from --set

// Walks one table, remembering which keys were read so the rest can be reported as unknown.
class Table {
 public:
  Table(const Value& v, std::string path, const std::string& file,
        std::map<std::string, int>* lines = nullptr)
      : v_(v), path_(std::move(path)), file_(file), lines_(lines) {}

  std::string key(const std::string& k) const { return path_.empty() ? k : path_ + "." + k; }
  Error error(const Value& at, const std::string& k, const std::string& msg) const {
    const std::string f = file_of(at);
    return Error{f, f == "--set" ? 0 : line_of(at), key(k), msg};  // an override has no line
  }
  Error error_here(const std::string& msg) const { return Error{file_of(v_), line_of(v_), path_, msg}; }
  std::string file_of(const Value& at) const {
    const std::string f = at.location().file_name();  // location() returns a temporary
    return (f.empty() || f == "unknown file") ? file_ : f;
  }

  const Value* find(const std::string& k) {
    seen_.insert(k);
    const auto& t = v_.as_table();
    auto it = t.find(k);
    if (it == t.end()) return nullptr;
    if (lines_) (*lines_)[key(k)] = file_of(it->second) == file_ ? line_of(it->second) : kFromOverride;
    return &it->second;
  }
  bool has(const std::string& k) const { return v_.as_table().count(k) != 0; }

  Result<double> number(const std::string& k, double def, bool required = false) {
    const Value* x = find(k);
    if (!x) {
      if (required) return error_here("missing required key '" + key(k) + "'");
      return def;
    }
    if (x->is_floating()) {
      // No scene value means anything as NaN or ±inf; refused here, not at step 1.
      if (!std::isfinite(x->as_floating())) return error(*x, k, "must be a finite number");
      return x->as_floating();
    }
    if (x->is_integer()) return static_cast<double>(x->as_integer());
    return error(*x, k, "expected a number");
  }
  Result<int> integer(const std::string& k, int def) {
    const Value* x = find(k);
    if (!x) return def;
    if (!x->is_integer()) return error(*x, k, "expected an integer");
    const std::int64_t v = x->as_integer();
    if (v > std::numeric_limits<int>::max() || v < std::numeric_limits<int>::min())
      return error(*x, k, std::to_string(v) + " is out of range (an integer of magnitude at most " +
                              std::to_string(std::numeric_limits<int>::max()) + ")");
    return static_cast<int>(v);
  }
  Result<bool> boolean(const std::string& k, bool def) {
    const Value* x = find(k);
    if (!x) return def;
    if (!x->is_boolean()) return error(*x, k, "expected true or false");
    return x->as_boolean();
  }
  Result<std::string> string(const std::string& k, const std::string& def, bool required = false) {
    const Value* x = find(k);
    if (!x) {
      if (required) return error_here("missing required key '" + key(k) + "'");
      return def;
    }
    if (!x->is_string()) return error(*x, k, "expected a string");
    return x->as_string().str;
  }
  Result<Vec3> vec3(const Value& x, const std::string& k) const {
    if (!x.is_array() || x.as_array().size() != 3) return error(x, k, "expected an array of 3 numbers");
    Vec3 out;
    for (int i = 0; i < 3; ++i) {
      const Value& e = x.as_array()[i];
      if (e.is_floating()) out[i] = e.as_floating();
      else if (e.is_integer()) out[i] = static_cast<double>(e.as_integer());
      else return error(x, k, "expected an array of 3 numbers");
    }
    if (!out.allFinite()) return error(x, k, "must be 3 finite numbers");
    return out;
  }
  Result<Vec3> vec3(const std::string& k, const Vec3& def, bool required = false) {
    const Value* x = find(k);
    if (!x) {
      if (required) return error_here("missing required key '" + key(k) + "'");
      return def;
    }
    return vec3(*x, k);
  }
  /// Sub-table (or nullopt when absent); error when present but not a table.
  Result<std::optional<Table>> table(const std::string& k) {
    const Value* x = find(k);
    if (!x) return std::optional<Table>{};
    if (!x->is_table()) return error(*x, k, "expected a table");
    return std::optional<Table>{Table(*x, key(k), file_, lines_)};
  }
  /// Array of tables ([[k]]).
  Result<std::vector<Table>> tables(const std::string& k) {
    std::vector<Table> out;
    const Value* x = find(k);
    if (!x) return out;
    if (!x->is_array()) return error(*x, k, "expected an array of tables ([[" + key(k) + "]])");
    for (std::size_t i = 0; i < x->as_array().size(); ++i) {
      const Value& e = x->as_array()[i];
      if (!e.is_table()) return error(e, k, "expected an array of tables ([[" + key(k) + "]])");
      out.emplace_back(e, key(k) + "[" + std::to_string(i) + "]", file_, lines_);
      if (lines_) (*lines_)[out.back().key_path()] = file_of(e) == file_ ? line_of(e) : kFromOverride;
    }
    return out;
  }
  /// Every key not read is an error: a typo must not pass silently.
  Status check_unknown() const {
    for (const auto& [k, v] : v_.as_table())
      if (!seen_.count(k)) return error(v, k, "unknown key");
    return Ok{};
  }
  const std::string& key_path() const { return path_; }
  void rename(std::string path) {
    if (lines_ && lines_->count(path_)) (*lines_)[path] = (*lines_)[path_];
    path_ = std::move(path);
  }
  const Value& value() const { return v_; }

 private:
  const Value& v_;
  std::string path_;
  std::string file_;
  std::set<std::string> seen_;
  std::map<std::string, int>* lines_ = nullptr;
};

#define QUILT_TRY(var, expr)              \
  auto var##_r = (expr);                  \
  if (!var##_r.ok()) return var##_r.error(); \
  auto var = std::move(var##_r.value())

#define QUILT_TRY_STATUS(expr)            \
  do {                                    \
    auto s_ = (expr);                     \
    if (!s_.ok()) return s_.error();      \
  } while (0)

Status read_simulation(Table& t, WorldSettings& s) {
  QUILT_TRY(dt, t.number("dt", s.dt));
  if (!(dt > 0)) return t.error(*t.find("dt"), "dt", "must be positive (seconds)");
  s.dt = dt;
  QUILT_TRY(steps, t.integer("steps", s.steps));
  if (steps < 0) return t.error(*t.find("steps"), "steps", "must be non-negative");
  s.steps = steps;
  QUILT_TRY(g, t.vec3("gravity", s.gravity));
  s.gravity = g;
  t.find("bake_dir");  // read by parse_scene (it needs the scene's folder)
  QUILT_TRY(ms, t.integer("max_substeps", s.max_substeps));
  if (ms < 1) return t.error(*t.find("max_substeps"), "max_substeps", "must be at least 1");
  s.max_substeps = ms;
  QUILT_TRY(rec, t.string("reconstruct", "surface"));
  if (rec == "probes") s.reconstruct = ReconstructMode::Probes;
  else if (rec == "surface") s.reconstruct = ReconstructMode::Surface;
  else if (rec == "all") s.reconstruct = ReconstructMode::All;
  else return t.error(*t.find("reconstruct"), "reconstruct", "expected \"probes\", \"surface\" or \"all\", got \"" + rec + "\"");
  QUILT_TRY(par, t.string("parallel", "auto"));
  if (par == "auto") s.parallel = BodyParallelism::Auto;
  else if (par == "bodies") s.parallel = BodyParallelism::Bodies;
  else if (par == "domains") s.parallel = BodyParallelism::Domains;
  else return t.error(*t.find("parallel"), "parallel", "expected \"auto\", \"bodies\" or \"domains\", got \"" + par + "\"");
  return t.check_unknown();
}

Status read_solver(Table& t, WorldSettings& s) {
  QUILT_TRY(it, t.integer("newton_iterations", s.newton_iterations));
  if (it < 0) return t.error(*t.find("newton_iterations"), "newton_iterations", "must be at least 1 (or 0 for the method's default)");
  s.newton_iterations = it;
  QUILT_TRY(tol, t.number("newton_tolerance", s.newton_tolerance));
  if (!(tol > 0)) return t.error(*t.find("newton_tolerance"), "newton_tolerance", "must be positive");
  s.newton_tolerance = tol;
  QUILT_TRY(ls, t.boolean("line_search", s.line_search));
  s.line_search = ls;
  QUILT_TRY(lin, t.string("linear_solver", std::string(to_string(s.linear_solver))));
  if (lin == "auto") s.linear_solver = SparseBackend::Auto;
  else if (lin == "cholmod") s.linear_solver = SparseBackend::Cholmod;
  else if (lin == "ldlt") s.linear_solver = SparseBackend::SimplicialLdlt;
  else return t.error(*t.find("linear_solver"), "linear_solver", "expected \"auto\", \"cholmod\" or \"ldlt\", got \"" + lin + "\"");
  QUILT_TRY(inertia, t.string("inertia", "paper"));
  if (inertia == "paper") s.inertia = InertiaModel::Paper;
  else if (inertia == "exact") s.inertia = InertiaModel::Exact;
  else return t.error(*t.find("inertia"), "inertia", "expected \"paper\" or \"exact\", got \"" + inertia + "\"");
  QUILT_TRY(am, t.string("angular_momentum", "conserve"));
  if (am == "conserve") s.angular_momentum = AngularMomentum::Conserve;
  else if (am == "solver") s.angular_momentum = AngularMomentum::Solver;
  else return t.error(*t.find("angular_momentum"), "angular_momentum", "expected \"conserve\" or \"solver\", got \"" + am + "\"");
  QUILT_TRY(tangent, t.string("tangent", "auto"));
  if (tangent == "auto") s.tangent = TangentModel::Auto;
  else if (tangent == "full") s.tangent = TangentModel::Full;
  else if (tangent == "symmetric") s.tangent = TangentModel::Symmetric;
  else return t.error(*t.find("tangent"), "tangent", "expected \"auto\", \"full\" or \"symmetric\", got \"" + tangent + "\"");
  QUILT_TRY(guess, t.string("full_space_guess", "auto"));
  if (guess == "auto") s.full_space_guess = FullSpaceGuess::Auto;
  else if (guess == "predicted") s.full_space_guess = FullSpaceGuess::Predicted;
  else if (guess == "start") s.full_space_guess = FullSpaceGuess::Start;
  else return t.error(*t.find("full_space_guess"), "full_space_guess", "expected \"auto\", \"predicted\" or \"start\", got \"" + guess + "\"");
  QUILT_TRY(rs, t.string("reduced_solver", "auto"));
  if (rs == "auto") s.reduced_solver = ReducedSolver::Auto;
  else if (rs == "block") s.reduced_solver = ReducedSolver::Block;
  else if (rs == "cholmod") s.reduced_solver = ReducedSolver::Cholmod;
  else if (rs == "lu") s.reduced_solver = ReducedSolver::Lu;
  else if (rs == "schur") s.reduced_solver = ReducedSolver::Schur;
  else return t.error(*t.find("reduced_solver"), "reduced_solver", "expected \"auto\", \"block\", \"cholmod\", \"schur\" or \"lu\", got \"" + rs + "\"");
  QUILT_TRY(growth, t.number("max_energy_growth", s.max_energy_growth));
  if (!(growth >= 0)) return t.error(*t.find("max_energy_growth"), "max_energy_growth", "must be non-negative (0 disables the check)");
  s.max_energy_growth = growth;
  QUILT_TRY(turn, t.number("max_turn", s.max_turn));
  if (!(turn >= 0) || !std::isfinite(turn))
    return t.error(*t.find("max_turn"), "max_turn", "must be a non-negative angle in radians (0 never substeps)");
  s.max_turn = turn;
  return t.check_unknown();
}

Status read_mesh(Table& body, const std::filesystem::path& scene_dir, const LoadLimits& limits,
                 MeshSource& mesh) {
  const Value* v = body.find("mesh");
  if (!v) return body.error_here("missing required key '" + body.key("mesh") + "'");
  if (v->is_string()) {
    std::filesystem::path p = v->as_string().str;
    if (p.is_relative()) p = scene_dir / p;
    if (!std::filesystem::exists(p))
      return body.error(*v, "mesh", "mesh file not found: " + p.string());
    mesh.path = p.lexically_normal().string();
    mesh.surface = is_surface_mesh_path(mesh.path);
    return Ok{};
  }
  if (!v->is_table()) return body.error(*v, "mesh", "expected a file path or { box = [x,y,z], cells = [nx,ny,nz] }");
  Table t(*v, body.key("mesh"), body.file_of(*v));  // no line map: "body.NAME.mesh" has it
  QUILT_TRY(size, t.vec3("box", Vec3::Ones(), true));
  QUILT_TRY(cells, t.vec3("cells", Vec3::Ones(), true));
  QUILT_TRY(origin, t.vec3("origin", Vec3::Zero()));
  for (int i = 0; i < 3; ++i) {
    if (!(size[i] > 0)) return t.error(*t.find("box"), "box", "sizes must be positive (metres)");
    if (cells[i] < 1 || cells[i] != std::floor(cells[i]))
      return t.error(*t.find("cells"), "cells", "cell counts must be positive integers");
  }
  if (const std::string big = box_cells_too_large(cells[0], cells[1], cells[2], limits); !big.empty())
    return t.error(*t.find("cells"), "cells", big);
  mesh.generated_box = true;
  mesh.box_size = size;
  mesh.box_cells = {int(cells[0]), int(cells[1]), int(cells[2])};
  mesh.box_origin = origin;
  return t.check_unknown();
}

Status read_tetrahedralize(Table& body, MeshSource& mesh) {
  QUILT_TRY(tt, body.table("tetrahedralize"));
  if (!tt) return Ok{};
  if (!mesh.surface)
    return tt->error_here("applies only when 'mesh' is a triangle surface (.obj .ply .stl .off .gltf ...)");
  QUILT_TRY(q, tt->number("max_radius_edge", mesh.max_radius_edge));
  if (!(q >= 1.0)) return tt->error(*tt->find("max_radius_edge"), "max_radius_edge", "must be at least 1 (tetgen -q)");
  QUILT_TRY(d, tt->number("min_dihedral_deg", mesh.min_dihedral_deg));
  if (!(d >= 0.0 && d < 70.0)) return tt->error(*tt->find("min_dihedral_deg"), "min_dihedral_deg", "must lie in [0, 70) degrees");
  QUILT_TRY(a, tt->number("max_volume", mesh.max_volume));
  if (!(a >= 0.0)) return tt->error(*tt->find("max_volume"), "max_volume", "must be non-negative (m³; 0 = unbounded)");
  mesh.max_radius_edge = q;
  mesh.min_dihedral_deg = d;
  mesh.max_volume = a;
  return tt->check_unknown();
}

/// `box = [[xmin,ymin,zmin],[xmax,ymax,zmax]]` (required) of a pin or attachment table.
Status read_box(Table& t, Vec3& lo, Vec3& hi) {
  const Value* box = t.find("box");
  if (!box) return t.error_here("missing required key '" + t.key("box") + "'");
  if (!box->is_array() || box->as_array().size() != 2)
    return t.error(*box, "box", "expected [[xmin,ymin,zmin],[xmax,ymax,zmax]]");
  QUILT_TRY(l, t.vec3(box->as_array()[0], "box"));
  QUILT_TRY(h, t.vec3(box->as_array()[1], "box"));
  if ((h.array() < l.array()).any()) return t.error(*box, "box", "max corner is below min corner");
  lo = l;
  hi = h;
  return Ok{};
}

Status read_contact(Table& body, BodyDesc& b) {
  QUILT_TRY(ct, body.table("contact"));
  if (!ct) return Ok{};
  ContactSettings& c = b.contact;
  QUILT_TRY(enabled, ct->boolean("enabled", b.contact_enabled));
  b.contact_enabled = enabled;
  QUILT_TRY(k, ct->number("stiffness", c.stiffness));
  if (!(k >= 0.0) || !std::isfinite(k)) return ct->error(*ct->find("stiffness"), "stiffness", "must be non-negative (N/m per vertex; 0 = automatic)");
  QUILT_TRY(z, ct->number("damping_ratio", c.damping_ratio));
  if (!(z >= 0.0) || !std::isfinite(z)) return ct->error(*ct->find("damping_ratio"), "damping_ratio", "must be non-negative");
  QUILT_TRY(mu, ct->number("friction", c.friction));
  if (!(mu >= 0.0) || !std::isfinite(mu)) return ct->error(*ct->find("friction"), "friction", "must be non-negative");
  QUILT_TRY(vs, ct->number("friction_velocity", c.friction_velocity));
  if (!(vs > 0.0) || !std::isfinite(vs)) return ct->error(*ct->find("friction_velocity"), "friction_velocity", "must be positive (m/s)");
  QUILT_TRY(margin, ct->number("margin", c.margin));
  if (!(margin >= 0.0) || !std::isfinite(margin)) return ct->error(*ct->find("margin"), "margin", "must be non-negative (m)");
  c = {k, z, mu, vs, margin};
  return ct->check_unknown();
}

Status read_sleep(Table& body, BodyDesc& b) {
  QUILT_TRY(st, body.table("sleep"));
  if (!st) return Ok{};
  if (st->find("enabled")) {
    QUILT_TRY(enabled, st->boolean("enabled", b.sleep.enabled));
    b.sleep.enabled = enabled;
    b.sleep_auto = false;
  }
  QUILT_TRY(energy, st->number("energy", b.sleep.energy));
  if (!(energy > 0.0) || !std::isfinite(energy))
    return st->error(*st->find("energy"), "energy", "must be positive (kinetic energy per kilogram, J/kg)");
  QUILT_TRY(time, st->number("time", b.sleep.time));
  if (!(time >= 0.0) || !std::isfinite(time)) return st->error(*st->find("time"), "time", "must be non-negative (s)");
  b.sleep.energy = energy;
  b.sleep.time = time;
  return st->check_unknown();
}

Status read_budget(Table& body, BodyDesc& b) {
  QUILT_TRY(bt, body.table("budget"));
  if (!bt) return Ok{};
  BudgetDesc& g = b.budget;
  // Detail levels: errors finest first, each its own budget over the next finer level's modes.
  if (const Value* lv = bt->find("levels")) {
    if (bt->find("error")) return bt->error(*lv, "levels", "give error or levels, not both (levels[0] is the finest level's error)");
    if (!lv->is_array() || lv->as_array().size() < 2 || lv->as_array().size() > 8)
      return bt->error(*lv, "levels", "expected 2 to 8 errors, finest first, e.g. levels = [0.003, 0.01, 0.03]");
    for (const auto& e : lv->as_array()) {
      const double x = e.is_integer() ? static_cast<double>(e.as_integer()) : e.is_floating() ? e.as_floating() : -1.0;
      if (!(x > 0.0 && x < 0.5))
        return bt->error(*lv, "levels", "each level's error lies in (0, 0.5) (RMS vertex distance over the rest bounding-box diagonal)");
      if (!g.levels.empty() && !(x > g.levels.back()))
        return bt->error(*lv, "levels", "errors must rise from level to level (finest first)");
      g.levels.push_back(x);
    }
  }
  if (const Value* dv = bt->find("level_distances")) {
    if (g.levels.empty()) return bt->error(*dv, "level_distances", "level_distances go with levels = [...]");
    if (!dv->is_array() || dv->as_array().size() + 1 != g.levels.size())
      return bt->error(*dv, "level_distances", "expected one distance fewer than levels (" + std::to_string(g.levels.size() - 1) +
                                                   "): level k beyond distance k − 1 from the detail point, m");
    for (const auto& e : dv->as_array()) {
      const double x = e.is_integer() ? static_cast<double>(e.as_integer()) : e.is_floating() ? e.as_floating() : -1.0;
      if (!(x > 0.0) || !std::isfinite(x) || (!g.level_distances.empty() && !(x > g.level_distances.back())))
        return bt->error(*dv, "level_distances", "distances are positive and rise from level to level (m)");
      g.level_distances.push_back(x);
    }
  }
  QUILT_TRY(share, bt->number("level_energy_share", g.level_energy_share));
  if (bt->find("level_energy_share") && g.levels.empty())
    return bt->error(*bt->find("level_energy_share"), "level_energy_share", "level_energy_share goes with levels = [...]");
  if (!(share >= 0.0) || !std::isfinite(share))
    return bt->error(*bt->find("level_energy_share"), "level_energy_share", "must be a finite share >= 0 (0.01 = 1% of the elastic energy)");
  g.level_energy_share = share;
  QUILT_TRY(error, bt->number("error", g.levels.empty() ? 0.0 : g.levels.front(), g.levels.empty()));
  if (!(error > 0.0 && error < 0.5))
    return bt->error(*bt->find("error"), "error", "must lie in (0, 0.5) (RMS vertex distance over the rest bounding-box diagonal)");
  QUILT_TRY(ms, bt->number("max_ms", 0.0));
  if (!(ms >= 0.0) || !std::isfinite(ms)) return bt->error(*bt->find("max_ms"), "max_ms", "must be non-negative (ms per step; 0 = no limit)");
  QUILT_TRY(modes, bt->integer("max_modes", g.max_modes));
  if (modes < 1 || modes > 200) return bt->error(*bt->find("max_modes"), "max_modes", "must lie in [1, 200] (modes per domain)");
  QUILT_TRY(steps, bt->integer("reference_steps", g.reference_steps));
  if (bt->find("reference_steps") && (steps < 4 || steps > 2000))  // absent: 0, one second
    return bt->error(*bt->find("reference_steps"), "reference_steps", "must lie in [4, 2000]");
  QUILT_TRY(ref, bt->string("reference", "estimated"));
  if (ref == "full") g.reference = BudgetReferenceKind::Full;
  else if (ref == "estimated") g.reference = BudgetReferenceKind::Estimated;
  else return bt->error(*bt->find("reference"), "reference", "expected \"full\" or \"estimated\", got \"" + ref + "\"");
  QUILT_TRY(protocol, bt->string("protocol", "loads"));
  if (protocol == "loads") g.protocol = BudgetProtocolKind::Loads;
  else if (protocol == "scene") g.protocol = BudgetProtocolKind::Scene;
  else return bt->error(*bt->find("protocol"), "protocol", "expected \"loads\" or \"scene\", got \"" + protocol + "\"");
  QUILT_TRY(single, bt->boolean("single_domain", g.single_domain));
  g.error = error, g.max_ms = ms, g.max_modes = modes, g.reference_steps = steps, g.single_domain = single;
  QUILT_TRY_STATUS(bt->check_unknown());
  if (b.method == BodyMethod::Full || b.method == BodyMethod::Springs)
    return bt->error_here("a budget chooses a reduced model: it applies to methods subspace, multidomain and twostep");
  if (!b.attachments.empty())
    return bt->error_here("a budget's full-space reference does not model attachments to rigid bodies; give the modes by hand");
  return Ok{};
}

Status read_initial(Table& body, BodyInitial& init) {
  QUILT_TRY(it, body.table("initial"));
  if (!it) return Ok{};
  QUILT_TRY(scale, it->number("scale", init.scale));
  if (!(scale > 0.0) || !std::isfinite(scale)) return it->error(*it->find("scale"), "scale", "must be positive");
  QUILT_TRY(tr, it->vec3("translation", init.translation));
  QUILT_TRY(rot, it->vec3("rotation_deg", init.rotation_deg));
  QUILT_TRY(v, it->vec3("velocity", init.velocity));
  QUILT_TRY(w, it->vec3("angular_velocity", init.angular_velocity));
  for (const auto& [k, x] : {std::pair<const char*, Vec3>{"translation", tr}, {"rotation_deg", rot}, {"velocity", v}, {"angular_velocity", w}})
    if (!x.allFinite()) return it->error(*it->find(k), k, "must be finite");
  init = {scale, tr, rot, v, w};
  return it->check_unknown();
}

Status read_camera(Table& t, CameraDesc& c) {
  c.given = true;
  QUILT_TRY(pos, t.vec3("position", c.position, true));
  QUILT_TRY(target, t.vec3("target", c.target, true));
  QUILT_TRY(up, t.vec3("up", c.up));
  QUILT_TRY(fov, t.number("fov_deg", c.fov_deg));
  if (!pos.allFinite() || !target.allFinite()) return t.error_here("position and target must be finite");
  if ((pos - target).norm() == 0.0) return t.error(*t.find("target"), "target", "must differ from 'position'");
  if (!(up.norm() > 0.0) || up.normalized().cross((target - pos).normalized()).norm() < 1e-6)
    return t.error(t.find("up") ? *t.find("up") : t.value(), "up", "must be non-zero and not parallel to the view direction");
  if (!(fov > 1.0 && fov < 170.0)) return t.error(*t.find("fov_deg"), "fov_deg", "must lie in (1, 170) degrees");
  c.position = pos;
  c.target = target;
  c.up = up.normalized();
  c.fov_deg = fov;
  return t.check_unknown();
}

Status read_light(Table& t, LightDesc& l) {
  if (const Value* d = t.find("direction")) {
    QUILT_TRY(dir, t.vec3(*d, "direction"));
    if (!(dir.norm() > 0.0) || !dir.allFinite()) return t.error(*d, "direction", "must be a non-zero vector (towards the light)");
    l.has_direction = true;
    l.direction = dir.normalized();
  }
  QUILT_TRY(amb, t.number("ambient", l.ambient));
  if (!(amb >= 0.0 && amb <= 1.0)) return t.error(*t.find("ambient"), "ambient", "must lie in [0, 1]");
  l.ambient = amb;
  return t.check_unknown();
}

Status read_capture(Table& t, CaptureDesc& c) {
  QUILT_TRY(w, t.integer("width", c.width));
  QUILT_TRY(h, t.integer("height", c.height));
  if (w < 1 || w > 16384) return t.error(*t.find("width"), "width", "must lie in 1..16384 pixels");
  if (h < 1 || h > 16384) return t.error(*t.find("height"), "height", "must lie in 1..16384 pixels");
  QUILT_TRY(fps, t.number("fps", c.fps));
  if (!(fps > 0.0 && std::isfinite(fps))) return t.error(*t.find("fps"), "fps", "must be positive (frames per simulated second)");
  QUILT_TRY(msaa, t.integer("msaa", c.msaa));
  if (msaa < 1 || msaa > 16) return t.error(*t.find("msaa"), "msaa", "must lie in 1..16 samples");
  QUILT_TRY(dc, t.boolean("domain_colours", c.domain_colours));
  QUILT_TRY(hc, t.boolean("highlight_coupling", c.highlight_coupling));
  QUILT_TRY(ground, t.boolean("ground", c.ground));
  if (const Value* gz = t.find("ground_z")) {
    QUILT_TRY(z, t.number("ground_z", 0.0));
    if (!std::isfinite(z)) return t.error(*gz, "ground_z", "must be finite (m)");
    c.has_ground_z = true;
    c.ground_z = z;
  }
  c.width = w;
  c.height = h;
  c.fps = fps;
  c.msaa = msaa;
  c.domain_colours = dc;
  c.highlight_coupling = hc;
  c.ground = ground;
  return t.check_unknown();
}

Status read_rigid(Table& t, const std::filesystem::path& scene_dir, RigidDesc& r) {
  QUILT_TRY(name, t.string("name", "", true));
  if (name.empty()) return t.error(*t.find("name"), "name", "must not be empty");
  r.name = name;
  t.rename("rigid." + name);
  QUILT_TRY(shape, t.string("shape", "", true));
  if (shape == "plane") r.shape = RigidShape::Plane;
  else if (shape == "box") r.shape = RigidShape::Box;
  else if (shape == "sphere") r.shape = RigidShape::Sphere;
  else if (shape == "capsule") r.shape = RigidShape::Capsule;
  else if (shape == "mesh") r.shape = RigidShape::Mesh;
  else return t.error(*t.find("shape"), "shape", "expected \"plane\", \"box\", \"sphere\", \"capsule\" or \"mesh\", got \"" + shape + "\"");
  // Only the keys of the chosen shape are read, so the others are reported as unknown.
  auto positive = [&](const char* k, double def, double& out) -> Status {
    QUILT_TRY(x, t.number(k, def, true));
    if (!(x > 0.0) || !std::isfinite(x)) return t.error(*t.find(k), k, "must be positive (m)");
    out = x;
    return Ok{};
  };
  switch (r.shape) {
    case RigidShape::Plane: {
      QUILT_TRY(n, t.vec3("normal", r.normal, true));
      if (!(n.norm() > 0.0) || !n.allFinite()) return t.error(*t.find("normal"), "normal", "must be a non-zero vector");
      r.normal = n.normalized();
      QUILT_TRY(off, t.number("offset", 0.0));
      if (!std::isfinite(off)) return t.error(*t.find("offset"), "offset", "must be finite (m)");
      r.offset = off;
      break;
    }
    case RigidShape::Box: {
      QUILT_TRY(he, t.vec3("half_extents", r.half_extents, true));
      if (!((he.array() > 0.0).all()) || !he.allFinite()) return t.error(*t.find("half_extents"), "half_extents", "must be positive (m)");
      r.half_extents = he;
      break;
    }
    case RigidShape::Sphere: QUILT_TRY_STATUS(positive("radius", r.radius, r.radius)); break;
    case RigidShape::Capsule:
      QUILT_TRY_STATUS(positive("radius", r.radius, r.radius));
      QUILT_TRY_STATUS(positive("height", r.height, r.height));
      break;
    case RigidShape::Mesh: {
      QUILT_TRY(m, t.string("mesh", "", true));
      std::filesystem::path p = m;
      if (p.is_relative()) p = scene_dir / p;
      if (!std::filesystem::exists(p)) return t.error(*t.find("mesh"), "mesh", "mesh file not found: " + p.string());
      r.mesh = p.lexically_normal().string();
      break;
    }
  }
  if (r.shape != RigidShape::Plane) {
    QUILT_TRY(pos, t.vec3("position", r.position));
    QUILT_TRY(rot, t.vec3("rotation_deg", r.rotation_deg));
    if (!pos.allFinite() || !rot.allFinite()) return t.error_here("position and rotation_deg must be finite");
    r.position = pos;
    r.rotation_deg = rot;
  }
  QUILT_TRY(mass, t.number("mass", 0.0));
  if (!(mass >= 0.0) || !std::isfinite(mass)) return t.error(*t.find("mass"), "mass", "must be non-negative (kg; 0 = static)");
  if (mass > 0.0 && (r.shape == RigidShape::Plane || r.shape == RigidShape::Mesh))
    return t.error(*t.find("mass"), "mass", "planes and triangle meshes are static scenery (mass 0)");
  r.mass = mass;
  QUILT_TRY(kinematic, t.boolean("kinematic", false));
  if (kinematic && (mass > 0.0 || r.shape == RigidShape::Plane))
    return t.error(*t.find("kinematic"), "kinematic",
                   "a kinematic body is moved by the program: no mass, and not a plane");
  r.kinematic = kinematic;
  QUILT_TRY(mu, t.number("friction", r.friction));
  if (!(mu >= 0.0) || !std::isfinite(mu)) return t.error(*t.find("friction"), "friction", "must be non-negative");
  r.friction = mu;
  QUILT_TRY(e, t.number("restitution", r.restitution));
  if (!(e >= 0.0 && e <= 1.0)) return t.error(*t.find("restitution"), "restitution", "must lie in [0, 1]");
  r.restitution = e;
  if (mass > 0.0 || kinematic) {
    QUILT_TRY(v, t.vec3("velocity", r.velocity));
    QUILT_TRY(w, t.vec3("angular_velocity", r.angular_velocity));
    if (!v.allFinite() || !w.allFinite()) return t.error_here("velocity and angular_velocity must be finite");
    r.velocity = v;
    r.angular_velocity = w;
  } else if (t.has("velocity") || t.has("angular_velocity")) {
    return t.error(t.has("velocity") ? *t.find("velocity") : *t.find("angular_velocity"),
                   t.has("velocity") ? "velocity" : "angular_velocity", "a static body (mass 0) cannot move; give it a mass");
  }
  return t.check_unknown();
}

Status read_domains_and_basis(Table& t, const std::filesystem::path& scene_dir, BodyDesc& b) {
  QUILT_TRY(modes, t.integer("modes", b.basis.modes));
  if (modes < 1) return t.error(*t.find("modes"), "modes", "must be at least 1");
  b.basis.modes = modes;
  QUILT_TRY(dom, t.table("domains"));
  if (dom) {
    b.has_domains = true;
    PartitionSettings& p = b.partition;
    QUILT_TRY(method, dom->string("method", "", true));
    if (method == "metis") p.method = PartitionMethod::Metis;
    else if (method == "planes") p.method = PartitionMethod::Planes;
    else if (method == "boxes") p.method = PartitionMethod::Boxes;
    else if (method == "labels") p.method = PartitionMethod::Labels;
    else if (method == "single") p.method = PartitionMethod::Single;
    else return dom->error(*dom->find("method"), "method", "expected \"metis\", \"planes\", \"boxes\", \"labels\" or \"single\", got \"" + method + "\"");
    // count = "auto": the budget chooses among `candidates` (read_budget checks there is one).
    const Value* count_value = dom->find("count");
    if (count_value && count_value->is_string()) {
      if (count_value->as_string().str != "auto" || p.method != PartitionMethod::Metis)
        return dom->error(*count_value, "count", "expected a whole number, or \"auto\" with method = \"metis\" and candidates = [k, ...]");
      const Value* cand = dom->find("candidates");
      if (!cand || !cand->is_array() || cand->as_array().empty())
        return dom->error(*count_value, "count", "count = \"auto\" needs candidates = [k, ...] (domain counts to try)");
      for (const auto& c : cand->as_array()) {
        if (!c.is_integer() || c.as_integer() < 1 || c.as_integer() > 1000)
          return dom->error(*cand, "candidates", "each candidate is a domain count in [1, 1000]");
        b.budget.domain_counts.push_back(static_cast<int>(c.as_integer()));
      }
      p.count = b.budget.domain_counts.front();
    } else if (dom->find("candidates")) {
      return dom->error(*dom->find("candidates"), "candidates", "candidates go with count = \"auto\"");
    }
    QUILT_TRY(count, count_value && count_value->is_string() ? Result<int>(p.count)
                                                             : dom->integer("count", p.method == PartitionMethod::Metis ? 0 : 1));
    if (p.method == PartitionMethod::Metis && count < 1)
      return count == 0 ? dom->error_here("method \"metis\" needs 'count' (the number of domains)")
                        : dom->error(*dom->find("count"), "count", "must be at least 1");
    p.count = count;
    QUILT_TRY(seed, dom->integer("seed", p.seed));
    p.seed = seed;
    if (const Value* planes = dom->find("planes")) {
      if (!planes->is_array()) return dom->error(*planes, "planes", "expected [[nx,ny,nz,d], ...]");
      for (const auto& pl : planes->as_array()) {
        if (!pl.is_array() || pl.as_array().size() != 4) return dom->error(pl, "planes", "each plane is [nx, ny, nz, d]");
        Eigen::Vector4d v;
        for (int i = 0; i < 4; ++i) {
          const Value& e = pl.as_array()[i];
          if (e.is_floating()) v[i] = e.as_floating();
          else if (e.is_integer()) v[i] = static_cast<double>(e.as_integer());
          else return dom->error(pl, "planes", "each plane is [nx, ny, nz, d] (numbers)");
        }
        if (!v.allFinite()) return dom->error(pl, "planes", "each plane is [nx, ny, nz, d] (finite numbers)");
        if (v.head<3>().norm() == 0.0) return dom->error(pl, "planes", "plane normal must not be zero");
        p.planes.push_back(v);
      }
    }
    if (p.method == PartitionMethod::Planes && p.planes.empty())
      return dom->error_here("method \"planes\" needs 'planes = [[nx,ny,nz,d], ...]'");
    if (const Value* boxes = dom->find("boxes")) {
      if (!boxes->is_array()) return dom->error(*boxes, "boxes", "expected [[[xmin,ymin,zmin],[xmax,ymax,zmax]], ...]");
      for (const auto& bx : boxes->as_array()) {
        if (!bx.is_array() || bx.as_array().size() != 2) return dom->error(bx, "boxes", "each box is [[xmin,ymin,zmin],[xmax,ymax,zmax]]");
        QUILT_TRY(lo, dom->vec3(bx.as_array()[0], "boxes"));
        QUILT_TRY(hi, dom->vec3(bx.as_array()[1], "boxes"));
        p.boxes.emplace_back(lo, hi);
      }
    }
    if (p.method == PartitionMethod::Boxes && p.boxes.empty())
      return dom->error_here("method \"boxes\" needs 'boxes = [[[xmin,ymin,zmin],[xmax,ymax,zmax]], ...]'");
    if (const Value* labels = dom->find("labels")) {
      if (!labels->is_string()) return dom->error(*labels, "labels", "expected a file path");
      std::filesystem::path lp = labels->as_string().str;
      if (lp.is_relative()) lp = scene_dir / lp;
      if (!std::filesystem::exists(lp)) return dom->error(*labels, "labels", "label file not found: " + lp.string());
      p.labels_path = lp.lexically_normal().string();
    }
    if (p.method == PartitionMethod::Labels && p.labels_path.empty())
      return dom->error_here("method \"labels\" needs 'labels = \"FILE\"' (one integer per vertex)");
    QUILT_TRY(fsi, dom->boolean("full_space_interfaces", false));
    QUILT_TRY(rings, dom->integer("full_space_rings", 0));
    if (rings < 0 || rings > 64) return dom->error(*dom->find("full_space_rings"), "full_space_rings", "must lie in [0, 64] (rings of tets)");
    if (dom->find("full_space_rings") && !fsi)
      return dom->error(*dom->find("full_space_rings"), "full_space_rings", "grows the full-space interfaces: set full_space_interfaces = true");
    if (fsi && b.method != BodyMethod::Multidomain)
      return dom->error(*dom->find("full_space_interfaces"), "full_space_interfaces", "needs method \"multidomain\" (its coupling layers become full-space domains)");
    p.full_space_interfaces = fsi;
    p.full_space_rings = static_cast<int>(rings);
    QUILT_TRY_STATUS(dom->check_unknown());
  }
  QUILT_TRY(basis, t.table("basis"));
  if (basis) {
    BasisSettings& s = b.basis;
    QUILT_TRY(method, basis->string("method", "interface_aware"));
    if (method == "interface_aware") s.method = BasisMethod::InterfaceAware;
    else if (method == "free_interface") s.method = BasisMethod::FreeInterface;
    else if (method == "linear") s.method = BasisMethod::Linear;
    else if (method == "complete") s.method = BasisMethod::Complete;
    else return basis->error(*basis->find("method"), "method", "expected \"interface_aware\", \"free_interface\", \"linear\" or \"complete\", got \"" + method + "\"");
    QUILT_TRY(region, basis->string("region", "whole"));
    if (region == "whole") s.region = BasisRegion::Whole;
    else if (region == "neighbours") s.region = BasisRegion::Neighbours;
    else return basis->error(*basis->find("region"), "region", "expected \"whole\" or \"neighbours\", got \"" + region + "\"");
    if (region == "neighbours" && s.method != BasisMethod::InterfaceAware)
      return basis->error(*basis->find("region"), "region", "region = \"neighbours\" applies to method = \"interface_aware\" only");
    QUILT_TRY(lin, basis->integer("linear_modes", s.linear_modes));
    if (lin < 1) return basis->error(*basis->find("linear_modes"), "linear_modes", "must be at least 1");
    s.linear_modes = lin;
    QUILT_TRY(spin, basis->boolean("spin_modes", s.spin_modes));
    if (basis->find("spin_modes") && spin && (s.method == BasisMethod::Linear || s.method == BasisMethod::Complete))
      return basis->error(*basis->find("spin_modes"), "spin_modes",
                          "adds to the pool of modes and derivatives: needs method \"interface_aware\" or \"free_interface\"");
    s.spin_modes = spin;
    QUILT_TRY(overrides, basis->tables("domain"));
    for (auto& o : overrides) {
      QUILT_TRY(d, o.integer("domain", -1));
      QUILT_TRY(m, o.integer("modes", -1));
      if (d < 0) return o.error_here("missing or negative 'domain'");
      if (!o.find("modes")) return o.error_here("missing 'modes' (0 makes the domain rigid)");
      // 0 makes the domain rigid: it keeps its frame's six rigid velocities and no deformation.
      if (m < 0) return o.error(*o.find("modes"), "modes", "must be at least 0 (0 makes the domain rigid)");
      s.domain_modes.emplace_back(d, m);
      QUILT_TRY_STATUS(o.check_unknown());
    }
    QUILT_TRY_STATUS(basis->check_unknown());
  }
  return Ok{};
}

Status read_body(Table& t, const std::filesystem::path& scene_dir, const LoadLimits& limits, BodyDesc& b) {
  QUILT_TRY(name, t.string("name", "", true));
  if (name.empty()) return t.error(*t.find("name"), "name", "must not be empty");
  b.name = name;
  t.rename("body." + name);  // later messages name the body, not its index
  QUILT_TRY_STATUS(read_mesh(t, scene_dir, limits, b.mesh));
  QUILT_TRY_STATUS(read_tetrahedralize(t, b.mesh));
  QUILT_TRY_STATUS(read_initial(t, b.initial));
  QUILT_TRY_STATUS(read_contact(t, b));
  QUILT_TRY_STATUS(read_sleep(t, b));
  if (const Value* sv = t.find("surface")) {
    if (!sv->is_string()) return t.error(*sv, "surface", "expected a file path (a triangle surface)");
    std::filesystem::path p = sv->as_string().str;
    if (p.is_relative()) p = scene_dir / p;
    if (!std::filesystem::exists(p)) return t.error(*sv, "surface", "surface file not found: " + p.string());
    if (!is_surface_mesh_path(p.string()))
      return t.error(*sv, "surface", "expected a triangle surface (.obj .ply .stl .off .gltf .glb ...), got " + p.filename().string());
    b.render_surface = p.lexically_normal().string();
  }
  QUILT_TRY(method, t.string("method", t.find("domains") ? "multidomain" : "full"));
  if (method == "full") b.method = BodyMethod::Full;
  else if (method == "subspace") b.method = BodyMethod::Subspace;
  else if (method == "multidomain") b.method = BodyMethod::Multidomain;
  else if (method == "twostep") b.method = BodyMethod::TwoStep;
  else if (method == "springs") b.method = BodyMethod::Springs;
  else return t.error(*t.find("method"), "method", "unknown method \"" + method + "\" (full, subspace, multidomain, twostep, springs)");
  const bool needs_domains = b.method == BodyMethod::Multidomain || b.method == BodyMethod::TwoStep ||
                             b.method == BodyMethod::Springs;
  if (needs_domains && !t.find("domains"))
    return t.error(*t.find("method"), "method", "method \"" + method + "\" needs a [" + t.key("domains") + "] table (how to split the body)");
  if (b.method == BodyMethod::Subspace && t.find("domains"))
    return t.error(*t.find("method"), "method", "method \"subspace\" simulates the body as one domain; remove [" + t.key("domains") + "] or use \"multidomain\"");
  QUILT_TRY(coupling, t.table("coupling"));
  if (coupling) {
    // Absent, it stays unset (method springs requires it, below); given, it must be positive.
    if (coupling->has("spring_stiffness")) {
      QUILT_TRY(ks, coupling->number("spring_stiffness", b.spring_stiffness));
      if (!(ks > 0)) return coupling->error(*coupling->find("spring_stiffness"), "spring_stiffness", "must be positive (N/m)");
      b.spring_stiffness = ks;
    }
    QUILT_TRY_STATUS(coupling->check_unknown());
  }
  QUILT_TRY(cub, t.table("cubature"));
  if (cub) {
    CubatureSettingsDesc& c = b.cubature;
    QUILT_TRY(dom, cub->string("domain", "exact"));
    if (dom == "exact") c.domain = DomainCubature::Exact;
    else if (dom == "optimized") c.domain = DomainCubature::Optimized;
    else return cub->error(*cub->find("domain"), "domain", "expected \"exact\" or \"optimized\", got \"" + dom + "\"");
    QUILT_TRY(itf, cub->string("interface", "exact"));
    if (itf == "exact") c.interface = InterfaceCubature::Exact;
    else if (itf == "uniform") c.interface = InterfaceCubature::Uniform;
    else if (itf == "nonuniform") c.interface = InterfaceCubature::Nonuniform;
    else return cub->error(*cub->find("interface"), "interface", "expected \"exact\", \"uniform\" or \"nonuniform\", got \"" + itf + "\"");
    QUILT_TRY(samples, cub->integer("samples", c.samples));
    if (samples < 1) return cub->error(*cub->find("samples"), "samples", "must be at least 1");
    c.samples = samples;
    QUILT_TRY(tol, cub->number("tolerance", c.tolerance));
    if (!(tol >= 0 && tol < 1)) return cub->error(*cub->find("tolerance"), "tolerance", "must lie in [0, 1) (relative training error)");
    c.tolerance = tol;
    QUILT_TRY(poses, cub->integer("training_poses", c.training_poses));
    if (cub->find("training_poses") && poses < 1)  // absent: 0, automatic
      return cub->error(*cub->find("training_poses"), "training_poses", "must be at least 1");
    c.training_poses = poses;
    QUILT_TRY(source, cub->string("training", "reduced"));
    if (source == "reduced") c.training = TrainingSource::Reduced;
    else if (source == "full_space") c.training = TrainingSource::FullSpace;
    else return cub->error(*cub->find("training"), "training", "expected \"reduced\" or \"full_space\", got \"" + source + "\"");
    QUILT_TRY(seed, cub->integer("seed", c.seed));
    c.seed = seed;
    QUILT_TRY(fit, cub->string("fit", "energy"));
    if (fit == "energy") c.fit = CubatureFit::Energy;
    else if (fit == "force") c.fit = CubatureFit::Force;
    else return cub->error(*cub->find("fit"), "fit", "expected \"energy\" or \"force\", got \"" + fit + "\"");
    QUILT_TRY(min_samples, cub->integer("min_samples", c.min_samples));
    if (cub->find("min_samples") && min_samples < 0)  // absent: −1, automatic
      return cub->error(*cub->find("min_samples"), "min_samples", "must be at least 0 (leave it out for the automatic 2r / Σ nq)");
    c.min_samples = min_samples;
    QUILT_TRY(linear, cub->string("linear", "exact"));
    if (linear == "exact") c.linear = CubatureLinearPart::Exact;
    else if (linear == "rule") c.linear = CubatureLinearPart::Rule;
    else return cub->error(*cub->find("linear"), "linear", "expected \"exact\" or \"rule\", got \"" + linear + "\"");
    QUILT_TRY_STATUS(cub->check_unknown());
    if (b.method == BodyMethod::Full || b.method == BodyMethod::Springs)
      return cub->error_here("cubature applies to methods subspace, multidomain and twostep");
  }
  if (b.method == BodyMethod::Springs && !(coupling && coupling->find("spring_stiffness")))
    return t.error(*t.find("method"), "method", "method \"springs\" needs [" + t.key("coupling") + "] spring_stiffness (N/m)");

  QUILT_TRY(mat, t.table("material"));
  if (mat) {
    QUILT_TRY(model, mat->string("model", "stvk"));
    if (model == "stvk") b.material.model = MaterialModel::StVK;
    else if (model == "corotational") b.material.model = MaterialModel::Corotational;
    else if (model == "neohookean") b.material.model = MaterialModel::NeoHookean;
    else return mat->error(*mat->find("model"), "model", "expected \"stvk\", \"corotational\" or \"neohookean\", got \"" + model + "\"");
    QUILT_TRY(E, mat->number("youngs_modulus", b.material.youngs_modulus));
    if (!(E > 0)) return mat->error(*mat->find("youngs_modulus"), "youngs_modulus", "must be positive (Pa)");
    QUILT_TRY(nu, mat->number("poisson_ratio", b.material.poisson_ratio));
    if (!(nu > -1.0 && nu < 0.5)) return mat->error(*mat->find("poisson_ratio"), "poisson_ratio", "must lie in (-1, 0.5)");
    QUILT_TRY(rho, mat->number("density", b.material.density));
    if (!(rho > 0)) return mat->error(*mat->find("density"), "density", "must be positive (kg/m³)");
    b.material.youngs_modulus = E;
    b.material.poisson_ratio = nu;
    b.material.density = rho;
    QUILT_TRY_STATUS(mat->check_unknown());
  }
  QUILT_TRY(damp, t.table("damping"));
  if (damp) {
    QUILT_TRY(a, damp->number("alpha", 0.0));
    QUILT_TRY(be, damp->number("beta", 0.0));
    if (a < 0) return damp->error(*damp->find("alpha"), "alpha", "must be non-negative (1/s)");
    if (be < 0) return damp->error(*damp->find("beta"), "beta", "must be non-negative (s)");
    b.damping = {a, be};
    QUILT_TRY_STATUS(damp->check_unknown());
  }
  QUILT_TRY(attachments, t.tables("attachments"));
  for (auto& a : attachments) {
    Vec3 lo, hi;
    QUILT_TRY_STATUS(read_box(a, lo, hi));
    QUILT_TRY(rigid, a.string("rigid", "", true));
    QUILT_TRY(k, a.number("stiffness", 0.0));
    if (!(k >= 0.0) || !std::isfinite(k)) return a.error(*a.find("stiffness"), "stiffness", "must be non-negative (N/m; 0 = automatic)");
    QUILT_TRY(z, a.number("damping_ratio", 1.0));
    if (!(z >= 0.0) || !std::isfinite(z)) return a.error(*a.find("damping_ratio"), "damping_ratio", "must be non-negative");
    b.attachments.push_back({lo, hi, rigid, k, z});
    QUILT_TRY_STATUS(a.check_unknown());
  }
  QUILT_TRY(pins, t.tables("pins"));
  for (auto& p : pins) {
    Vec3 lo, hi;
    QUILT_TRY_STATUS(read_box(p, lo, hi));
    b.pins.push_back({lo, hi});
    QUILT_TRY_STATUS(p.check_unknown());
  }
  QUILT_TRY_STATUS(read_domains_and_basis(t, scene_dir, b));
  QUILT_TRY(full_space, t.tables("full_space"));
  for (auto& f : full_space) {
    Vec3 lo, hi;
    QUILT_TRY_STATUS(read_box(f, lo, hi));
    if (b.method != BodyMethod::Multidomain && b.method != BodyMethod::Subspace)
      return f.error_here("full-space domains apply to methods \"multidomain\" and \"subspace\"");
    b.partition.full_space_boxes.emplace_back(lo, hi);
    QUILT_TRY_STATUS(f.check_unknown());
  }
  QUILT_TRY(newton, t.integer("newton_iterations", 0));
  if (newton < 0 || newton > 50)
    return t.error(*t.find("newton_iterations"), "newton_iterations", "must lie in [1, 50] (or 0 for [solver] newton_iterations)");
  b.newton_iterations = static_cast<int>(newton);
  QUILT_TRY_STATUS(read_budget(t, b));
  if (!b.budget.domain_counts.empty() && !b.budget.given())
    return t.error(*t.find("domains"), "domains", "count = \"auto\" is chosen by an error budget: add [" + t.key("budget") + "] error = ...");
  QUILT_TRY(probes, t.tables("probes"));
  for (auto& p : probes) {
    QUILT_TRY(pname, p.string("name", "", true));
    if (pname.empty()) return p.error(*p.find("name"), "name", "must not be empty (it names the probe in output)");
    QUILT_TRY(point, p.vec3("point", Vec3::Zero(), true));
    for (const auto& other : b.probes)
      if (other.name == pname) return p.error(*p.find("name"), "name", "duplicate probe name \"" + pname + "\"");
    b.probes.push_back({pname, point});
    QUILT_TRY_STATUS(p.check_unknown());
  }
  return t.check_unknown();
}

/// Offset of the first byte that does not belong to well-formed UTF-8 (the Unicode standard's
/// table 3-7, the same that toml11 lexes by), or npos.
std::size_t invalid_utf8_at(const std::string& text) {
  const auto* s = reinterpret_cast<const unsigned char*>(text.data());
  const std::size_t n = text.size();
  for (std::size_t i = 0; i < n;) {
    const unsigned char c = s[i];
    std::size_t len = 1;
    unsigned char lo = 0x80, hi = 0xBF;  // the second byte's range
    if (c < 0x80) {
      ++i;
      continue;
    } else if (c >= 0xC2 && c <= 0xDF) {
      len = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      len = 3;
      if (c == 0xE0) lo = 0xA0;  // overlong
      if (c == 0xED) hi = 0x9F;  // surrogates
    } else if (c >= 0xF0 && c <= 0xF4) {
      len = 4;
      if (c == 0xF0) lo = 0x90;  // overlong
      if (c == 0xF4) hi = 0x8F;  // beyond U+10FFFF
    } else {
      return i;
    }
    if (i + len > n || s[i + 1] < lo || s[i + 1] > hi) return i;
    for (std::size_t k = 2; k < len; ++k)
      if (s[i + k] < 0x80 || s[i + k] > 0xBF) return i;
    i += len;
  }
  return std::string::npos;
}

/// toml11 parses arrays and inline tables recursively, so a value nested thousands deep
/// overflows the stack, and it copies a value's line per value, so a long line of many values
/// takes quadratic time. This scan bounds the nesting of [ and { outside strings and comments
/// (table headers count 1 or 2) and the line length before the parser sees the text.
Status check_toml_shape(const std::string& text, const std::string& name, const LoadLimits& limits) {
  // TOML is UTF-8, and toml11 (3.7) reads out of bounds when it reports invalid UTF-8 inside a
  // literal ('...') string: refused here, before the parser sees it.
  if (const std::size_t bad = invalid_utf8_at(text); bad != std::string::npos) {
    const int bad_line = 1 + static_cast<int>(std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(bad), '\n'));
    char byte[8];
    std::snprintf(byte, sizeof byte, "0x%02X", static_cast<unsigned char>(text[bad]));
    return Error{name, bad_line, "", std::string("not valid UTF-8 (byte ") + byte + "); a TOML file must be UTF-8"};
  }
  const int max_depth = limits.max_toml_nesting;
  int depth = 0, line = 1;
  std::size_t line_start = 0;
  const std::size_t n = text.size();
  for (std::size_t i = 0; i < n; ++i) {
    const char c = text[i];
    if (i - line_start > static_cast<std::size_t>(limits.max_toml_line))
      return Error{name, line, "", "line is longer than " + std::to_string(limits.max_toml_line) +
                                       " characters (LoadLimits::max_toml_line); split it"};
    if (c == '\n') {
      ++line;
      line_start = i + 1;
    } else if (c == '#') {
      while (i + 1 < n && text[i + 1] != '\n') ++i;
    } else if (c == '"' || c == '\'') {
      const bool multi = i + 2 < n && text[i + 1] == c && text[i + 2] == c;
      const std::size_t open = multi ? 3 : 1;
      i += open;
      for (; i < n; ++i) {
        if (text[i] == '\n') {
          if (!multi) break;  // an unterminated string: the parser reports it
          ++line;
          line_start = i + 1;
        }
        if (c == '"' && text[i] == '\\') {
          if (i + 1 < n && text[i + 1] == '\n') {
            ++line;
            line_start = i + 2;
          }
          ++i;
          continue;
        }
        if (text[i] == c && (!multi || (i + 2 < n && text[i + 1] == c && text[i + 2] == c))) {
          if (multi) i += 2;
          break;
        }
      }
      if (i < n && text[i] == '\n') --i;  // let the loop count it
    } else if (c == '[' || c == '{') {
      if (++depth > max_depth)
        return Error{name, line, "", "values nested more than " + std::to_string(max_depth) +
                                         " deep (arrays or inline tables); quilt refuses them"};
    } else if (c == ']' || c == '}') {
      depth = std::max(0, depth - 1);
    }
  }
  return Ok{};
}

// --set: "a.b.c=value". "body.NAME.rest" addresses the [[body]] entry whose name is NAME.
Status apply_override(Value& root, const std::string& ov, const LoadLimits& limits) {
  const auto eq = ov.find('=');
  if (eq == std::string::npos || eq == 0)
    return Error{"--set", 0, ov, "expected key=value"};
  std::string key = ov.substr(0, eq), text = ov.substr(eq + 1);
  std::vector<std::string> parts;
  std::stringstream ks(key);
  for (std::string p; std::getline(ks, p, '.');) {
    if (p.empty()) return Error{"--set", 0, key, "empty key segment"};
    parts.push_back(p);
  }
  if (auto st = check_toml_shape(text, "--set", limits); !st.ok()) {
    Error e = st.error();
    e.line = 0;
    e.key = key;
    return e;
  }
  // Parse the value as a TOML literal; fall back to a bare string.
  Value parsed;
  try {
    std::istringstream is("v = " + text);
    auto doc = toml::parse<toml::discard_comments, std::map, std::vector>(is, "--set");
    parsed = doc.as_table().at("v");
  } catch (const std::exception&) {
    // A bare word is a string; parse it as one so messages point at "--set", not the scene.
    std::string quoted;
    for (char c : text) {
      if (c == '"' || c == '\\') quoted += '\\';
      quoted += c;
    }
    try {
      std::istringstream is("v = \"" + quoted + "\"");
      parsed = toml::parse<toml::discard_comments, std::map, std::vector>(is, "--set").as_table().at("v");
    } catch (const std::exception&) {
      return Error{"--set", 0, key, "cannot parse value '" + text + "'"};
    }
  }
  Value* node = &root;
  std::size_t i = 0;
  if (parts.size() >= 3 && (parts[0] == "body" || parts[0] == "rigid")) {
    Value* bodies = nullptr;
    if (root.is_table() && root.as_table().count(parts[0])) bodies = &root.as_table().at(parts[0]);
    if (!bodies || !bodies->is_array()) return Error{"--set", 0, key, "the scene has no [[" + parts[0] + "]]"};
    Value* found = nullptr;
    for (auto& b : bodies->as_array())
      if (b.is_table() && b.as_table().count("name") && b.as_table().at("name").is_string() &&
          b.as_table().at("name").as_string().str == parts[1])
        found = &b;
    if (!found) return Error{"--set", 0, key, "no " + parts[0] + " named \"" + parts[1] + "\""};
    node = found;
    i = 2;
  }
  for (; i + 1 < parts.size(); ++i) {
    if (!node->is_table()) return Error{"--set", 0, key, "'" + parts[i - 1] + "' is not a table"};
    auto& t = node->as_table();
    if (!t.count(parts[i])) t[parts[i]] = Value(toml::table{});
    node = &t.at(parts[i]);
  }
  if (!node->is_table()) return Error{"--set", 0, key, "cannot set a key inside a non-table value"};
  node->as_table()[parts.back()] = parsed;
  return Ok{};
}

}  // namespace

bool is_surface_mesh_path(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  static const char* const kSurface[] = {".obj", ".ply", ".stl", ".off", ".gltf", ".glb", ".dae", ".fbx", ".3ds"};
  for (const char* e : kSurface)
    if (ext == e) return true;
  return false;
}

Result<SceneDesc> parse_scene(const std::string& text, const std::string& name,
                              const std::vector<std::string>& overrides, const LoadLimits& limits) {
  if (static_cast<std::int64_t>(text.size()) > limits.max_scene_bytes)
    return Error{name, 0, "", "scene is " + std::to_string(text.size()) + " bytes, more than the limit of " +
                                  std::to_string(limits.max_scene_bytes) + " (LoadLimits::max_scene_bytes)"};
  QUILT_TRY_STATUS(check_toml_shape(text, name, limits));
  Value root;
  try {
    std::istringstream is(text);
    root = toml::parse<toml::discard_comments, std::map, std::vector>(is, name);
  } catch (const toml::syntax_error& e) {
    const auto loc = e.location();
    return Error{name, static_cast<int>(loc.line()), "", std::string("TOML syntax error: ") + e.what()};
  } catch (const std::exception& e) {
    return Error{name, 0, "", std::string("TOML error: ") + e.what()};
  }
  for (const auto& ov : overrides) QUILT_TRY_STATUS(apply_override(root, ov, limits));

  SceneDesc scene;
  scene.path = name;
  const std::filesystem::path dir = std::filesystem::path(name).parent_path();
  Table top(root, "", name, &scene.key_lines);
  QUILT_TRY(sim, top.table("simulation"));
  if (sim) QUILT_TRY_STATUS(read_simulation(*sim, scene.settings));
  {
    std::string bake_dir = "bakes";
    if (sim) {
      QUILT_TRY(bd, sim->string("bake_dir", "bakes"));
      bake_dir = bd;
    }
    std::filesystem::path p = bake_dir;
    if (p.is_relative()) p = dir / p;
    scene.bake_dir = p.lexically_normal().string();
  }
  QUILT_TRY(solver, top.table("solver"));
  if (solver) QUILT_TRY_STATUS(read_solver(*solver, scene.settings));
  QUILT_TRY(bodies, top.tables("body"));
  if (bodies.empty()) return Error{name, 0, "body", "a scene needs at least one [[body]]"};
  for (auto& bt : bodies) {
    BodyDesc b;
    QUILT_TRY_STATUS(read_body(bt, dir, limits, b));
    for (const auto& other : scene.bodies)
      if (other.name == b.name) return bt.error(*bt.find("name"), "name", "duplicate body name \"" + b.name + "\"");
    scene.bodies.push_back(std::move(b));
  }
  QUILT_TRY(rigids, top.tables("rigid"));
  for (auto& rt : rigids) {
    RigidDesc r;
    QUILT_TRY_STATUS(read_rigid(rt, dir, r));
    for (const auto& other : scene.rigids)
      if (other.name == r.name) return rt.error(*rt.find("name"), "name", "duplicate rigid name \"" + r.name + "\"");
    scene.rigids.push_back(std::move(r));
  }
  for (std::size_t bi = 0; bi < scene.bodies.size(); ++bi)
    for (std::size_t a = 0; a < scene.bodies[bi].attachments.size(); ++a) {
      const std::string& want = scene.bodies[bi].attachments[a].rigid;
      bool found = false;
      for (const auto& r : scene.rigids) found = found || r.name == want;
      if (!found)
        return Error{name, 0, "body." + scene.bodies[bi].name + ".attachments[" + std::to_string(a) + "].rigid",
                     "no [[rigid]] named \"" + want + "\""};
    }
  QUILT_TRY(events, top.tables("events"));
  for (auto& et : events) {
    SceneEvent ev;
    QUILT_TRY(time, et.number("time", 0.0, true));
    if (!(time >= 0.0) || !std::isfinite(time)) return et.error(*et.find("time"), "time", "must be a finite time >= 0 (s)");
    ev.time = time;
    QUILT_TRY(action, et.string("action", "", true));
    if (action != "cut" && action != "level")
      return et.error(*et.find("action"), "action", "expected \"cut\" or \"level\", got \"" + action + "\"");
    QUILT_TRY(body, et.string("body", "", true));
    const auto named = std::find_if(scene.bodies.begin(), scene.bodies.end(), [&](const BodyDesc& b) { return b.name == body; });
    if (named == scene.bodies.end()) return et.error(*et.find("body"), "body", "no [[body]] named \"" + body + "\"");
    ev.body = body;
    if (action == "level") {
      ev.action = SceneEventAction::Level;
      if (named->budget.levels.empty())
        return et.error(*et.find("body"), "body", "body \"" + body + "\" has no detail levels ([body.budget] levels = [...])");
      if (!et.has("level")) return et.error_here("missing required key '" + et.key("level") + "'");
      QUILT_TRY(level, et.integer("level", 0));
      if (level < 0 || level >= static_cast<int>(named->budget.levels.size()))
        return et.error(*et.find("level"), "level", "body \"" + body + "\" has levels 0 to " +
                                                       std::to_string(named->budget.levels.size() - 1));
      ev.level = level;
      QUILT_TRY_STATUS(et.check_unknown());
      scene.events.push_back(ev);
      continue;
    }
    if (!named->partition.has_full_space())
      return et.error(*et.find("body"), "body", "body \"" + body + "\" has no full-space domain to cut ([[body.full_space]])");
    ev.body = body;
    QUILT_TRY(point, et.vec3("point", Vec3::Zero(), true));
    QUILT_TRY(normal, et.vec3("normal", Vec3::Zero(), true));
    if (!(normal.norm() > 0.0)) return et.error(*et.find("normal"), "normal", "must not be zero");
    QUILT_TRY(radius, et.number("radius", 0.0));
    if (!(radius >= 0.0) || !std::isfinite(radius)) return et.error(*et.find("radius"), "radius", "must be >= 0 (m; 0: the whole plane)");
    ev.point = point;
    ev.normal = normal;
    ev.radius = radius;
    QUILT_TRY_STATUS(et.check_unknown());
    scene.events.push_back(ev);
  }
  std::stable_sort(scene.events.begin(), scene.events.end(),
                   [](const SceneEvent& a, const SceneEvent& b) { return a.time < b.time; });
  QUILT_TRY(camera, top.table("camera"));
  if (camera) QUILT_TRY_STATUS(read_camera(*camera, scene.camera));
  QUILT_TRY(light, top.table("light"));
  if (light) QUILT_TRY_STATUS(read_light(*light, scene.light));
  QUILT_TRY(capture, top.table("capture"));
  if (capture) QUILT_TRY_STATUS(read_capture(*capture, scene.capture));
  QUILT_TRY_STATUS(top.check_unknown());
  Hasher h;
  h.string(text);
  for (const auto& ov : overrides) h.string(ov);
  scene.source_hash = h.digest();
  scene.overrides = overrides;
  return scene;
}

Status add_cut_event(SceneDesc& scene, const std::string& spec) {
  auto bad = [&](const std::string& why) {
    return Error{"--cut", 0, "", "'" + spec + "': " + why + " (expected TIME:BODY:px,py,pz:nx,ny,nz[:radius])"};
  };
  std::vector<std::string> parts;
  for (std::size_t start = 0;;) {
    const std::size_t colon = spec.find(':', start);
    parts.push_back(spec.substr(start, colon == std::string::npos ? std::string::npos : colon - start));
    if (colon == std::string::npos) break;
    start = colon + 1;
  }
  if (parts.size() != 4 && parts.size() != 5) return bad("needs 4 or 5 fields separated by ':'");
  auto number = [](const std::string& text, double& out) {
    if (text.empty()) return false;
    const char* end = text.data() + text.size();
    const auto [p, ec] = std::from_chars(text.data(), end, out);
    return ec == std::errc() && p == end && std::isfinite(out);
  };
  auto triple = [&](const std::string& text, Vec3& out) {
    std::size_t a = text.find(','), b = a == std::string::npos ? a : text.find(',', a + 1);
    if (b == std::string::npos || text.find(',', b + 1) != std::string::npos) return false;
    return number(text.substr(0, a), out.x()) && number(text.substr(a + 1, b - a - 1), out.y()) &&
           number(text.substr(b + 1), out.z());
  };
  SceneEvent ev;
  if (!number(parts[0], ev.time) || ev.time < 0.0) return bad("TIME must be a number >= 0 (s)");
  ev.body = parts[1];
  if (!triple(parts[2], ev.point)) return bad("the point must be three numbers px,py,pz");
  if (!triple(parts[3], ev.normal) || !(ev.normal.norm() > 0.0)) return bad("the normal must be three numbers, not all zero");
  if (parts.size() == 5 && (!number(parts[4], ev.radius) || ev.radius < 0.0)) return bad("the radius must be a number >= 0 (m)");
  const auto named = std::find_if(scene.bodies.begin(), scene.bodies.end(), [&](const BodyDesc& b) { return b.name == ev.body; });
  if (named == scene.bodies.end()) return bad("the scene has no body named \"" + ev.body + "\"");
  if (!named->partition.has_full_space()) return bad("body \"" + ev.body + "\" has no full-space domain to cut ([[body.full_space]])");
  scene.events.insert(std::upper_bound(scene.events.begin(), scene.events.end(), ev,
                                       [](const SceneEvent& a, const SceneEvent& b) { return a.time < b.time; }),
                      ev);
  return Ok{};
}

Result<SceneDesc> load_scene(const std::string& path, const std::vector<std::string>& overrides,
                             const LoadLimits& limits) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{path, 0, "", "cannot open scene file"};
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_scene(ss.str(), path, overrides, limits);
}

}  // namespace quilt
