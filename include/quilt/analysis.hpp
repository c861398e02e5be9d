// Whole-world analyses built on the full-space model: static equilibrium and modal analysis.
#pragma once
#include "quilt/engine/fem/modal_analysis.hpp"
#include "quilt/engine/fem/static_solve.hpp"
#include "quilt/world.hpp"

namespace quilt {

/// Solves every body for static equilibrium under gravity and its pins and sets the bodies'
/// positions to it (velocities zero). Returns the Newton iteration count over all bodies.
Result<int> solve_static_equilibrium(World& world, const StaticSettings& settings);

/// The `count` lowest natural modes of one body with its pins (rigid modes dropped if free).
Result<ModalResult> compute_body_modes(World& world, BodyId body, int count, Warnings& warnings);

}  // namespace quilt
