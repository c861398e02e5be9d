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
};

struct ElementRule {
  std::vector<int> elements;    ///< indices into the domain's or group's element list
  VecX weights;                 ///< ≥ 0 (uniform: every row of the element's contribution)
  double training_error = 0.0;  ///< relative, on the training poses
  /// Non-uniform interface rules: the same elements, one weight set per component (each
  /// owner's F rows; all rigid rows, f and τ of every owner, in one set so the forces keep
  /// the body's linear and angular momentum), and the component of every row of the group's
  /// vector. Empty: uniform.
  std::vector<VecX> component_weights;
  std::vector<int> row_component;
};

struct CubatureData {
  std::vector<ElementRule> domain;  ///< per domain; empty: exact evaluation
  std::vector<ElementRule> group;   ///< per coupling group; empty: exact evaluation
  double training_seconds = 0.0, optimization_seconds = 0.0;
};

}  // namespace quilt
