// Bake stage: training poses and cubature rules for a body in domains (DESIGN §2 "Cubature").
// Training poses come from a simulation of the body under random forces on its domains (so
// neighbouring domains rotate against each other, as a bending body does): by default the
// body's own reduced simulation with exact forces (systems/world/reduced_training.hpp, which
// needs a World), or a full-space one whose states are projected onto every domain's frame
// (best-fit rotation) and basis. Domain rules fit
// Uᵀf per domain; interface rules (uniform: one weight per element) fit the stacked
// generalized coupling force G_eᵀf_e of each group, each component (F, f, τ of every owner)
// normalised per pose as in the paper's Eq. 11. One weight per whole element keeps Σf = 0,
// so momentum is conserved.
#pragma once
#include <functional>
#include <string>
#include <vector>

#include "quilt/components/cubature.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

/// One training pose: every domain's frame and reduced coordinates.
struct TrainingPose {
  std::vector<Vec3> c;
  std::vector<Mat3> R;
  std::vector<VecX> q;
};

/// Full-space simulation under random per-domain forces; `count` poses, one every few steps.
/// The full-space states are kept for the process's next calls with the same mesh, material,
/// pins, domains, count and seed (a mode or sample sweep trains once); the bases still differ.
/// `progress`, when given, hears the fraction of the poses simulated after each one (the
/// training is most of a large body's bake: 80 Newton-stepped poses of 101K tets, ~30 min).
std::vector<TrainingPose> sample_training_poses(Registry& registry, Entity body, int count, int seed,
                                                const std::function<void(double)>& progress = {});

/// Forgets the kept training states (tests compare a cold computation with a kept one).
void clear_training_state_memo();

/// Relative error ‖Σ w g − Σ g‖/‖Σ g‖ of a rule on given poses, for domain d (its Uᵀf) or,
/// with `group` ≥ 0, for that coupling group (normalised stacked vector).
double domain_rule_error(Registry& registry, Entity body, int d, const ElementRule& rule,
                         const std::vector<TrainingPose>& poses);
double group_rule_error(Registry& registry, Entity body, int group, const ElementRule& rule,
                        const std::vector<TrainingPose>& poses);

/// The settings' pose count, or its automatic value: max(40, 2 × the largest domain's r).
int training_pose_count(const CubatureSettingsDesc& settings, const SubspaceModel& model);

/// Rules for every domain and group the settings ask for, fitted on `poses`; `progress` (may
/// be empty) gets (stage, fraction done), the fraction running from `progress_start` to 1.
/// training_seconds is left 0 for the caller that made the poses.
Result<CubatureData> fit_cubature(Registry& registry, Entity body, const CubatureSettingsDesc& settings,
                                  const std::vector<TrainingPose>& poses,
                                  const std::function<void(const std::string&, double)>& progress = {},
                                  double progress_start = 0.0);

/// Full-space training poses (sample_training_poses), then fit_cubature: the bake's
/// `training = "full_space"`, and the reference the reduced training is compared with.
Result<CubatureData> bake_cubature(Registry& registry, Entity body, const CubatureSettingsDesc& settings,
                                   const std::function<void(const std::string&, double)>& progress = {});

}  // namespace quilt
