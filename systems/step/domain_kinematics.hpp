// Kinematics of a body in domains (DESIGN §2 "Domain state"), shared by the subspace stages:
// local positions x̃_k = X̂_k + U_k q, world positions x_k = c + R x̃_k, and the velocity map
// G_k = [R U_k, I₃, −[R x̃_k]×] (only R U_k for an anchored domain), ẋ_k = G_k Q_i.
#pragma once
#include <vector>

#include "quilt/components/basis.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/access.hpp"
#include "quilt/engine/ecs/registry.hpp"

namespace quilt {

/// exp([θ]×) by Rodrigues' formula.
Mat3 rotation_exp(const Vec3& theta);
/// The rotation nearest M (polar factor, det +1).
Mat3 nearest_rotation(const Mat3& M);

/// One domain of a body, as the stages see it (pointers into the registry's pools; valid for
/// the duration of one system run). Its state is read-only; a stage that writes the frame, the
/// reduced state or the forces shows the WriteKey its own Access gives (`registry.key<C>()`),
/// so a stage that only declares a read cannot write through a DomainRef either.
struct DomainRef {
  const DomainInfo* info = nullptr;
  const BasisData* basis = nullptr;
  const RowMatX* rows = nullptr;  ///< the same U row-major (SubspaceModel::basis_rows)
  const SandwichData* sandwich = nullptr;
  const RigidFrame* frame = nullptr;
  const ReducedState* reduced = nullptr;
  const DomainForces* forces = nullptr;
  int r = 0;
  int nq = 0;       ///< r, or r + 6 when free
  int offset = 0;   ///< in the unified vector

  RigidFrame& frame_for(WriteKey<RigidFrame>) const { return *frame_mut_; }
  ReducedState& reduced_for(WriteKey<ReducedState>) const { return *reduced_mut_; }
  DomainForces& forces_for(WriteKey<DomainForces>) const { return *forces_mut_; }

  /// Points the state at these components (gather_domains; tests that build a domain by hand).
  void bind(RigidFrame* f, ReducedState* s, DomainForces* d) {
    frame = frame_mut_ = f;
    reduced = reduced_mut_ = s;
    forces = forces_mut_ = d;
    scratch_ = false;
  }
  /// Points the frame and reduced state at a stage's own trial copies (Newton trials, the
  /// momentum correction's search), which StateWrite::scratch() may write without a key.
  void bind_scratch(RigidFrame* f, ReducedState* s) {
    frame = frame_mut_ = f;
    reduced = reduced_mut_ = s;
    scratch_ = true;
  }

 private:
  friend class StateWrite;
  RigidFrame* frame_mut_ = nullptr;
  ReducedState* reduced_mut_ = nullptr;
  DomainForces* forces_mut_ = nullptr;
  bool scratch_ = false;
};

/// What advance_domains may write: the registry's frames and reduced states (a writer's keys),
/// or only trial copies (scratch(): writing a registry-bound domain through it is an error).
class StateWrite {
 public:
  StateWrite(WriteKey<RigidFrame>, WriteKey<ReducedState>) {}
  static StateWrite scratch() { return StateWrite(true); }

  RigidFrame& frame(const DomainRef& d) const {
    QUILT_ASSERT(!scratch_ || d.scratch_, "StateWrite::scratch on a domain bound to the registry");
    return *d.frame_mut_;
  }
  ReducedState& reduced(const DomainRef& d) const {
    QUILT_ASSERT(!scratch_ || d.scratch_, "StateWrite::scratch on a domain bound to the registry");
    return *d.reduced_mut_;
  }

 private:
  explicit StateWrite(bool scratch) : scratch_(scratch) {}
  bool scratch_ = false;
};

/// What gather_domains reads.
using DomainReads = Access<Reads<Basis, SandwichTerms, RigidFrame, ReducedState, DomainForces>, Writes<>>;

/// The domains of one body in index order.
std::vector<DomainRef> gather_domains(DomainReads registry, const SubspaceModel& model,
                                      const PartitionData& partition);
/// The same into `out`, reusing its storage (the step's stages keep one per thread, so a warm
/// step allocates nothing here).
void gather_domains(DomainReads registry, const SubspaceModel& model, const PartitionData& partition,
                    std::vector<DomainRef>& out);

/// Rest local coordinates X̂_k of vertex k (global id) of domain `d`.
inline Vec3 rest_local(const VecX& rest_x, const DomainInfo& d, int vertex) {
  return rest_x.segment<3>(3 * vertex) - d.rest_com;
}

/// x̃ = X̂ + U q for every vertex of the domain (3n_i), into `out`.
void compute_local_positions(const VecX& rest_x, const DomainInfo& info, const BasisData& basis,
                             const VecX& q, VecX& out);

/// G_k (3 × nq) of the vertex with local index k, given its local position x̃_k.
void velocity_map(const DomainRef& d, int k, const Vec3& local_position,
                  Eigen::Ref<Eigen::Matrix<double, 3, Eigen::Dynamic>> G);

/// The velocity map's own change under a fixed vertex force f, −∂(G_kᵀ f)/∂s, added to the
/// domain's nq × nq stiffness block (DESIGN §2 "consistent tangent"): G_kᵀf turns with the
/// frame and its torque arm R x̃_k moves with q, so with δθ = hω' and δq = hq̇'
///   δ(U_kᵀRᵀf) = U_kᵀRᵀ[f]× δθ,   δ(r_k × f) = [f]×[r_k]× δθ − [f]× R U_k δq.
/// Not symmetric. Zero for an anchored domain (its frame does not move).
void add_geometric_stiffness(const DomainRef& d, int k, const Vec3& local_position, const Vec3& f,
                             Eigen::Ref<MatX> K);
/// The same where the deformation rows and the rigid rows see the force with different
/// cubature weights (non-uniform interface rules): f_q for U_kᵀRᵀf, f_rigid for r_k × f.
void add_geometric_stiffness(const DomainRef& d, int k, const Vec3& local_position, const Vec3& f_q,
                             const Vec3& f_rigid, Eigen::Ref<MatX> K);

/// Exact floating-frame mass blocks of one domain (DESIGN §2): M̃_i = G_iᵀ M G_i from the
/// sandwich terms: B(q) (3 × r) and the deformed inertia J(q) (local frame).
void deformed_inertia(const DomainInfo& info, const SandwichData& s, const VecX& q, Mat3& J,
                      Eigen::Matrix<double, 3, Eigen::Dynamic>& B);

/// M̃_i (nq × nq) for the chosen inertia model, at the domain's current state.
void domain_mass_matrix(const DomainRef& d, InertiaModel model, Eigen::Ref<MatX> M);

}  // namespace quilt
