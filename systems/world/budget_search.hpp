// The error budget's search (issue 18): from `[body.budget] error = E`, the bake chooses
// each domain's mode count (0 = rigid), the Newton iteration count and the cubature tolerance
// that meet E at least cost, and says what it predicts.
//
// The measure is the pareto's (RMS over a run of every vertex's distance to the reference,
// over the rest bounding-box diagonal), on the budget protocol: the scene's dt and gravity
// plus a smooth random load (an affine acceleration field over the bounding box, up to 2 g,
// held 12 steps, then another), for `reference_steps` steps (default one second) from rest.
// The load does not depend on the partition, so one reference serves every candidate
// partition: the body's own, one domain (`single_domain`), METIS counts (`count = "auto"`);
// the cheapest that meets the target wins. With `protocol = "scene"` there are no loads: the
// runs start from the scene's own [body.initial] state, velocities too (so the estimate below
// starts from them: budget_estimate.hpp), for the scene's `steps`, and the budget is met on the
// scene's own motion. The loads are harsher than most scenes: on the paper's hammock at 1e-2
// they take one domain of 30 modes where 20 meet the target on the scene.
// (The issue measures against "the full-space reference of the body's training protocol": the
// loads are that protocol, and stay the default.)
//
// The reference (`reference`):
//  - "estimated" (default): the finest model of the first partition searched (max_modes in
//    every domain, exact forces, three Newton iterations) run on the protocol, each step
//    corrected by the linearised full-space error of that run (budget_estimate.hpp). No
//    Newton iterations in full space: on armadillo_101k 98 s against 198–231 s for the
//    full-space run, and 6.5e-5 from it (hammock 8.5 s against 16 s, 2.4e-4; paper's beam
//    4.4e-8). This deviates from the "against the full-space reference": it is that
//    reference to the accuracy above, not a run of it.
//  - "full": the full-space run itself (a Newton solve to tolerance every step).
//
// The search: bake once at max_modes per domain (one pool, so every smaller count is a
// leading subset of its columns: truncations are exact bakes of that count, handed over in
// memory, never re-baked); simulate it with exact forces (if it misses the mode share of the
// budget with one Newton step, with three — the estimated reference's own run where it has
// one); from its run, each domain's truncation error curve — how much of its deformation the
// first r modes leave out; for an allowance a, the cheapest counts whose summed truncation
// error is below a (greedy on error removed per unit of cost, cost (r + 6)² per domain); the
// largest allowance whose counts meet the mode share, by a bracketed secant on log error
// against log a (the simulated error lies well above a — a domain's missing deformation moves
// everything beyond it — roughly as a^0.5); and, with several domains, the smallest equal
// count meeting it by bisection (over 1–9 and the compiled counts 10, 15, 20, 30, 40, so an
// equal choice runs every kernel at its fixed size) — the cheaper of the two (by the cost
// model) is taken. Counts
// already simulated are not simulated again. Cubature is trained last, for the chosen counts,
// at the scene's tolerance, then a third and a ninth of it until the total meets E. The
// predicted error is the chosen model's measured error on the protocol (cubature included);
// the predicted ms/step, its median on this machine.
//
// A choice is cached in the bake folder (<body>.<key>.qbudget, the key covering what the
// search depends on) with its bases and rules, so a scene loads it instead of searching again;
// the file is untrusted input: checked field by field, and searched again when anything is off
// or the body cannot be built with it.
#pragma once
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "quilt/components/budget.hpp"
#include "quilt/engine/io/budget_file.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/world.hpp"

namespace quilt {

/// `desc` with the choice applied: per-domain modes (all of them, as overrides), the pool,
/// Newton iterations and cubature tolerance; the budget cleared.
BodyDesc apply_budget(const BodyDesc& desc, const BudgetReport& choice);

/// The cheapest per-domain counts (each ≤ its `curves[d].size() − 1`) whose summed squared
/// truncation error Σ_d curves[d][r_d] is at most `allowance2`: greedy on the error removed
/// per unit of cost (r + 6)². `curves[d][r]` must not rise with r.
std::vector<int> cheapest_modes(const std::vector<std::vector<double>>& curves, double allowance2);

/// The budget protocol's full-space reference (opaque), which several searches of one body —
/// its detail levels — share: the protocol does not depend on the partition or the counts.
struct BudgetReference;

/// The choice for `desc` (which has a budget): from the bake folder or memory when a valid one
/// is there (unless options.force_bake), else searched (and written there). `bakes` receives the chosen bases (and the
/// budget file) by file name, for the body's build to read instead of baking again. With
/// `shared`, a reference it holds for the same protocol is used instead of running one, and
/// the one this search runs is left there.
Result<BudgetReport> resolve_budget(const SceneDesc& scene, const BodyDesc& desc, const CreateOptions& options,
                                    Warnings& warnings, std::map<std::string, std::string>& bakes,
                                    std::shared_ptr<const BudgetReference>* shared = nullptr);

}  // namespace quilt
