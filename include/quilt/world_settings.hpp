// WorldSettings: simulation and solver settings, one field per key of the scene's
// [simulation] and [solver] tables (STYLE §8). Units are stated per field.
#pragma once
#include "engine/linalg/sparse_cholesky.hpp"
#include "engine/math/types.hpp"

namespace quilt {

struct WorldSettings {
  double dt = 1.0 / 60.0;                 ///< fixed step h, s               [simulation] dt
  int steps = 100;                        ///< default step count for `quilt run`  [simulation] steps
  Vec3 gravity = Vec3(0.0, 0.0, -9.81);   ///< m/s²                          [simulation] gravity
  int max_substeps = 4;                   ///< fixed steps per advance() at most  [simulation] max_substeps

  int newton_iterations = 20;             ///< Newton cap per step (full space)  [solver] newton_iterations
  double newton_tolerance = 1e-6;         ///< relative residual ‖g‖/‖g₀‖         [solver] newton_tolerance
  bool line_search = true;                ///< backtracking on the incremental potential  [solver] line_search
  SparseBackend linear_solver = SparseBackend::Auto;  ///< [solver] linear_solver = "auto" | "cholmod" | "ldlt"
};

}  // namespace quilt
