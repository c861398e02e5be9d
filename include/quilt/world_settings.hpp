// WorldSettings: simulation and solver settings, one field per key of the scene's
// [simulation] and [solver] tables (STYLE §8). Units are stated per field.
#pragma once
#include <string_view>

#include "quilt/engine/linalg/sparse_cholesky.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

enum class InertiaModel {
  Paper,  ///< block-diagonal rest inertia, explicit Euler force (the paper's)
  Exact,  ///< floating-frame mass GᵀMG (deformed inertia, deformation–rotation blocks)
};
/// Which vertices the reconstruction stage writes each step ([simulation] reconstruct).
enum class ReconstructMode {
  Probes,   ///< probe vertices only (headless traces)
  Surface,  ///< probes and the render surface (what a game draws each frame)
  All,      ///< every vertex
};
/// What keeps a free body's spin ([solver] angular_momentum): backward Euler alone loses
/// angular momentum (L′ − L = h Σ m v′ × v), and the single linearised step about as much again.
enum class AngularMomentum {
  Conserve,  ///< restore it after the solve with a common rotation of the body's domains
  Solver,    ///< what the linear solve gives (the paper's)
};
/// The unified matrix of the subspace methods ([solver] tangent).
enum class TangentModel {
  Auto,       ///< Full for free bodies (where rotation matters), Symmetric for anchored ones
  Full,       ///< the full tangent: the velocity map's own change under the coupling, contact
              ///< and user forces (∂Gᵀ/∂Q f) and the Jacobian of the Coriolis, centrifugal and
              ///< gyroscopic terms, which the solve then takes implicitly; A is not symmetric (LU)
  Symmetric,  ///< the paper's: M̃ + hD̃ + h²(Uᵀ K U, Gᵀ K G), explicit inertial terms (Cholesky)
};
/// How a step's work is spread over threads when several bodies are in domains
/// ([simulation] parallel).
enum class BodyParallelism {
  Auto,     ///< side by side when there are at least as many bodies as threads and none of
            ///< them holds more than 1.25× its thread's share of the work; inside each body otherwise
  Bodies,   ///< always one body per thread at a time (each body's own loops then run serially)
  Domains,  ///< always one body after another, each spread over its domains and groups
};
enum class ReducedSolver {
  Auto,     ///< Block; Schur for a body with full-space domains; Cholmod for one made of them only (resolved per body at load)
  Block,    ///< block Cholesky in domain-connectivity order (engine/linalg/block_cholesky)
  Cholmod,  ///< CHOLMOD supernodal on the same block-sparse matrix (comparison)
  Lu,       ///< dense partial-pivot LU (ready for asymmetric A from non-uniform cubature)
  /// Full-space domains eliminated first: CHOLMOD on their sparse block, block Cholesky on the
  /// subspace domains' Schur complement (engine/linalg/schur_cholesky); Block without them.
  Schur,
};

/// Where full-space dofs' forces are first linearised in a step (issue 17): the Newton guess.
enum class FullSpaceGuess {
  /// Predicted for full-space domains, Start for method full (whose Newton iterates to
  /// newton_tolerance, where the guess only moves the iteration count).
  Auto,
  /// At the positions their velocities alone would reach, x + h v (the body's mean rigid turn
  /// taken exactly, FullSpacePrediction): the step's solve is then a Newton step from there for
  /// those dofs and the tets they share (from the step start for the subspace domains, as the
  /// paper's). Measured on the paper's beam, 2 s tip error against full space: method full at
  /// one Newton step 5.84% from the start, 0.92% from this guess; the beam with its full-space
  /// layer 0.62% from the start, 0.056% from this guess (0.48% without the layer).
  Predicted,
  Start,  ///< at the step's own state (the literal one-step backward Euler)
};

struct WorldSettings {
  double dt = 1.0 / 60.0;                 ///< fixed step h, s               [simulation] dt
  int steps = 100;                        ///< default step count for `quilt run`  [simulation] steps
  Vec3 gravity = Vec3(0.0, 0.0, -9.81);   ///< m/s²                          [simulation] gravity
  int max_substeps = 4;                   ///< fixed steps per advance() at most  [simulation] max_substeps

  /// Newton iterations per step [solver] newton_iterations; 0 = the method's default: full
  /// space iterates to newton_tolerance (cap 20), subspace methods take one step (the paper's).
  int newton_iterations = 0;
  double newton_tolerance = 1e-6;         ///< relative residual ‖g‖/‖g₀‖         [solver] newton_tolerance
  bool line_search = true;                ///< backtracking on the incremental potential  [solver] line_search
  InertiaModel inertia = InertiaModel::Paper;        ///< [solver] inertia = "paper" | "exact"
  AngularMomentum angular_momentum = AngularMomentum::Conserve;  ///< [solver] angular_momentum = "conserve" | "solver"
  TangentModel tangent = TangentModel::Auto;  ///< [solver] tangent = "auto" | "full" | "symmetric"
  FullSpaceGuess full_space_guess = FullSpaceGuess::Auto;  ///< [solver] full_space_guess = "auto" | "predicted" | "start"
  ReducedSolver reduced_solver = ReducedSolver::Auto;  ///< [solver] reduced_solver = "auto" | "block" | "cholmod" | "schur" | "lu"
  /// Largest energy gain in one step, relative to the body's energy, beyond the work of
  /// external forces; a step that gains more fails as unstable.  [solver] max_energy_growth (0: off)
  double max_energy_growth = 0.5;
  /// Largest turn of a free body's common rotation in one step, rad: a step in which a body spins
  /// faster is taken as k = ⌈h|ω̄|/max_turn⌉ substeps of h/k (at most 8). [solver] max_turn (0: never)
  double max_turn = 0.2;
  ReconstructMode reconstruct = ReconstructMode::Surface;  ///< [simulation] reconstruct = "probes" | "surface" | "all"
  BodyParallelism parallel = BodyParallelism::Auto;  ///< [simulation] parallel = "auto" | "bodies" | "domains"
  SparseBackend linear_solver = SparseBackend::Auto;  ///< [solver] linear_solver = "auto" | "cholmod" | "ldlt"
};

}  // namespace quilt
