// Static and modal analyses of a World's bodies (thin wrappers over engine/fem).
#include "quilt/analysis.hpp"

#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/engine/ecs/registry.hpp"

namespace quilt {

Result<int> solve_static_equilibrium(World& world, const StaticSettings& settings) {
  Registry& reg = world.registry();
  const Vec3 g = world.settings().gravity;
  int iterations = 0;
  for (BodyId b = 0; b < world.body_count(); ++b) {
    const Entity e = world.entity(b);
    const FemModel& fem = reg.get<FemModel>(e);
    const Pins& pins = reg.get<Pins>(e);
    const int n = fem.assembly->vertex_count;
    VecX f(3 * n);
    for (int k = 0; k < n; ++k) f.segment<3>(3 * k) = fem.vertex_mass[k] * g;
    auto r = solve_static(*fem.assembly, pins, f, settings);
    if (!r.ok()) {
      Error err = r.error();
      err.message = "body '" + world.body_name(b) + "': " + err.message;
      return err;
    }
    FullSpaceState& s = reg.get<FullSpaceState>(e);
    s.x = r->x;
    s.v.setZero();
    iterations += r->iterations;
  }
  return iterations;
}

Result<ModalResult> compute_body_modes(World& world, BodyId body, int count, Warnings& warnings) {
  if (body < 0 || body >= world.body_count()) return Error{"", 0, "", "modal: no such body"};
  Registry& reg = world.registry();
  const Entity e = world.entity(body);
  const FemModel& fem = reg.get<FemModel>(e);
  return compute_modes(*fem.assembly, fem.vertex_mass, reg.get<Pins>(e).is_pinned, count, warnings);
}

}  // namespace quilt
