// SubspaceModel: the runtime layout of a body simulated in domains (methods subspace,
// multidomain, twostep, springs), built once at load from its Partition and Bases: where each
// domain's unknowns Q_i = [q̇_i; v_i; ω_i] sit in the unified vector, the coupling elements
// grouped by the set of domains they touch, and which vertices are reconstructed each step.
#pragma once
#include <array>
#include <memory>
#include <vector>

#include "quilt/components/cubature.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/math/types.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

enum class CouplingScheme {
  OneStep,  ///< all rigid and reduced velocities from one solve (paper §4.3)
  TwoStep,  ///< rigid velocities first with q̇ held at its step-start value, then deformation (paper §4.3)
};

/// Coupling elements touching exactly the same set of domains (parallel work unit: each group
/// owns its accumulator, so the sum is deterministic at any thread count).
struct CouplingGroup {
  std::vector<int> owners;                 ///< domain ids, ascending
  std::vector<int> elements;               ///< tet ids
  /// Method springs: zero-length springs joining two copies of one vertex (Kim & James
  /// 2011), as (slot a, local a, slot b, local b); a group holds elements or springs.
  std::vector<std::array<int, 4>> springs;
  std::vector<int> owner_offset;           ///< offset of each owner's Q block in the group's vector
  int dimension = 0;                       ///< Σ nQ of the owners
  /// The group's elements as a mesh over the vertices they use (vertex i of it is the
  /// vertex `vertex_local[i]` of owner slot `vertex_slot[i]`), for the exact coupling forces.
  std::shared_ptr<const FemAssembly> assembly;
  std::vector<int> vertex_slot, vertex_local;

  int item_count() const { return static_cast<int>(elements.size() + springs.size()); }
};

/// How a free body's domains move over a step (advance_domains): the paper's c' = c + hv',
/// R' = exp(h[ω']×)R, or the body's common rigid motion exactly with each domain's motion
/// relative to it linearly — relative to the rigid field at the start (the solve was linearised
/// about the start) or at the predicted state (linearised about the prediction).
enum class CommonMotion { None, AboutStart, AboutPrediction };

struct SubspaceModel {
  /// The mesh the domains are made of: the body's own for every method but springs, whose
  /// domains are element-based with duplicated interface vertices (a split copy of the mesh).
  std::shared_ptr<const FemAssembly> assembly;
  std::shared_ptr<const PartitionData> partition;
  VecX vertex_mass;                  ///< (n of `assembly`) lumped, kg
  /// Body vertex → vertex of `assembly` that represents it (empty: the same ids).
  std::vector<int> runtime_vertex;
  /// Vertex of `assembly` → the body vertex it copies (empty: the same ids).
  std::vector<int> body_vertex;
  std::vector<Entity> domains;       ///< domain entities, by domain index
  /// Per domain, its own elements as a mesh over its vertices in DomainInfo::vertices order
  /// (rest data, colouring and stiffness pattern for the exact domain forces).
  std::vector<std::shared_ptr<const FemAssembly>> domain_assembly;
  /// Cubature rules (null, or empty rule lists: every element is evaluated).
  std::shared_ptr<const CubatureData> cubature;
  std::vector<int> offset;           ///< start of Q_i in the unified vector
  std::vector<int> size;             ///< nQ_i = r_i (+6 when free)
  std::vector<int> modes;            ///< r_i
  int dimension = 0;                 ///< Σ nQ_i
  std::vector<CouplingGroup> groups;
  double spring_stiffness = 0.0;     ///< N/m
  /// Per domain, Σ_k m_k U_k (3 × r): the reduced gravity of an anchored domain (zero for a
  /// free one by the basis's mass-orthogonality).
  std::vector<Eigen::Matrix<double, 3, Eigen::Dynamic>> mass_basis_sum;
  /// Per domain, its basis U row-major: a vertex's 3 × r rows are contiguous (7.5 cache lines
  /// at r = 20 instead of 3r strided ones), for the kernels that read a few vertices' rows.
  std::vector<RowMatX> basis_rows;
  /// Body vertices reconstructed each step, by domain and then local index (make_subspace_body).
  std::vector<int> read_vertices;
  InertiaModel inertia = InertiaModel::Paper;
  ReconstructMode reconstruct = ReconstructMode::Surface;
  ReducedSolver solver = ReducedSolver::Block;
  CouplingScheme scheme = CouplingScheme::OneStep;
  int newton_iterations = 1;
  /// Restore the body's angular momentum after each solve (MomentumCorrection): set for a
  /// one-step body with no anchored domain when WorldSettings::angular_momentum is Conserve.
  bool conserve_angular_momentum = false;
  /// A body with no anchored domain, for every method but the two-step baseline, moves with its
  /// common rigid motion (AboutPrediction with the full tangent, AboutStart otherwise).
  CommonMotion common_motion = CommonMotion::None;
  /// The full tangent (TangentModel::Full, or Auto on a free body; never for the two-step
  /// baseline): A carries the geometric terms of G and the inertial terms' Jacobians.
  bool full_tangent = false;
  /// A is not symmetric (full tangent or non-uniform interface cubature): solved by LU.
  bool asymmetric = false;
};

}  // namespace quilt
