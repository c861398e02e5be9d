// Cubature: per domain and per coupling group, the elements and non-negative weights whose
// weighted sum stands in for the exact reduced forces and stiffness (An et al. 2008; paper §5).
// Held by the body's SubspaceModel; baked, immutable, shared. Element ids index the domain's own elements
// (DomainInfo::elements) or the group's elements (CouplingGroup::elements).
#pragma once
#include <memory>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

enum class DomainCubature { Exact, Optimized };
enum class InterfaceCubature { Exact, Uniform, Nonuniform };

/// Where the training poses come from. Reduced (default): the body's own subspace simulation
/// with exact forces under the random-force protocol: poses the runtime can reach, at the
/// cost of a reduced step each. FullSpace: the full-space simulation projected onto the bases
/// (the paper's; minutes to half an hour on a 100K-tet body).
enum class TrainingSource { Reduced, FullSpace };

enum class CubatureFit { Energy, Force };

/// Who integrates a domain's forces linear in q. Exact (default): the domain's reduced rest
/// stiffness K₀ = Σ over all its elements of U_eᵀK_e(rest)U_e is kept exactly, and the rule
/// integrates only the nonlinear remainder f(q) + K₀q; Rule: the rule integrates all of f (An
/// et al. 2008, the paper). A deviation from the paper: see ElementRule::linear_correction.
enum class CubatureLinearPart { Exact, Rule };

struct CubatureSettingsDesc {
  DomainCubature domain = DomainCubature::Exact;        ///< [body.cubature] domain
  InterfaceCubature interface = InterfaceCubature::Exact;  ///< [body.cubature] interface
  int samples = 200;            ///< most elements per domain or group   [body.cubature] samples
  double tolerance = 0.02;      ///< target relative training error        [body.cubature] tolerance
  /// Poses sampled; 0: automatic, max(40, 2 × the largest domain's r) (a rule has to see the
  /// force of every mode moving).                                         [body.cubature] training_poses
  int training_poses = 0;
  TrainingSource training = TrainingSource::Reduced;  ///<                   [body.cubature] training
  int seed = 1;                 ///< random forces and candidate subsets   [body.cubature] seed
  /// The norm the domain rules are fitted in: Energy measures each pose's force error δf in
  /// K⁻¹ (K = the domain's reduced stiffness at rest), Force in the plain 2-norm (An et al.
  /// 2008). A 2% force error sits mostly in the stiff modes' large forces and can leave a soft
  /// mode's small one far off, and soft modes carry the displacement (δq = K⁻¹δf).
  ///                                                                      [body.cubature] fit
  CubatureFit fit = CubatureFit::Energy;
  CubatureLinearPart linear = CubatureLinearPart::Exact;  ///<              [body.cubature] linear
  /// Elements a rule keeps at least, past the tolerance (up to `samples` and the element
  /// count). −1: automatic: 3r for a domain rule; an interface group of fewer than 2 Σ nq
  /// elements gets every element at weight one (exact), a larger one the tolerance alone.
  /// 0: none anywhere (the paper's: the tolerance alone).            [body.cubature] min_samples
  /// A deviation from the paper, with the exact linear part: the remainder met the tolerance
  /// with as few as 14 elements for 20 modes, and rules that small, or interface rules of half
  /// a small interface, swung with the seed. Measured on seeds 1–4 (RMS error/diagonal against
  /// full space; exact forces in brackets): the paper's beam 2.55–2.74e-4 (2.61e-4) against
  /// 4.8–7.9e-4 with the paper's rules; the TetGen beam in 3 domains 2.72–2.86e-4 (2.78e-4)
  /// against 4.4–10.1e-4. The cost on large bodies is in the README.
  int min_samples = -1;
};

struct ElementRule {
  std::vector<int> elements;    ///< indices into the domain's or group's element list
  VecX weights;                 ///< ≥ 0 (uniform: every row of the element's contribution)
  double training_error = 0.0;  ///< relative to the whole force, on the training poses
  /// Non-uniform interface rules: the same elements, one weight set per component (each
  /// owner's F rows; all rigid rows, f and τ of every owner, in one set so the forces keep
  /// the body's linear and angular momentum), and the component of every row of the group's
  /// vector. Empty: uniform.
  std::vector<VecX> component_weights;
  std::vector<int> row_component;
  /// Domain rules with the exact linear part: ΔK = K₀ − Σ_j w_j U_eᵀK_e(rest)U_e (r × r,
  /// symmetric), added to the rule's stiffness, −ΔK q to its force and ½qᵀΔKq to its energy.
  /// A domain's local F is linear in q, so the rule's own linear part is Σ w U_eᵀK_e(rest)U_e q
  /// exactly, and this swaps it for the exact one at r² flops a step: small deformations are
  /// then integrated exactly and the rule's error only scales the (far smaller) nonlinear
  /// remainder. Empty: none (group rules, linear = "rule").
  MatX linear_correction;
};

struct CubatureData {
  std::vector<ElementRule> domain;  ///< per domain; empty: exact evaluation
  std::vector<ElementRule> group;   ///< per coupling group; empty: exact evaluation
  double training_seconds = 0.0, optimization_seconds = 0.0;
};

}  // namespace quilt
