// Reduced forces and stiffness from a cubature rule (a few weighted elements) instead of every
// element: F ≈ Σ_e w_e U_eᵀ f_e, K̃ ≈ Σ_e w_e U_eᵀ K_e U_e for a domain, and Σ_e w_e G_eᵀ f_e,
// Σ_e w_e G_eᵀ K_e G_e for a coupling group. A domain rule projects each element (its few
// elements share few vertices); a uniform interface rule sums its elements' stiffness per vertex
// pair first, since its elements, packed along the interface, share most of their vertices.
#pragma once
#include "quilt/components/cubature.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Domain `d` (DomainForces::local_positions must be current): internal, stiffness (when
/// `stiffness`), energy and clamp counts from `rule`.
void evaluate_domain_rule(const SubspaceModel& model, int domain, const DomainRef& d, const ElementRule& rule,
                          bool stiffness, bool project, WriteKey<DomainForces> key);

/// One coupling group's terms from `rule` (positions and G of its vertices are filled first).
void evaluate_group_rule(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                         const ElementRule& rule, bool stiffness, bool project, CouplingTerms& c);

/// Whether a uniform rule of this group runs the fixed-r kernels (at most four owners, all at
/// one compiled r): the groups whose stiffness can be deferred to the assembly.
bool uniform_group_fixed(const CouplingGroup& grp, const std::vector<DomainRef>& domains);

/// Adds every deferred group's Gᵀ K G (CouplingTerms::deferred) into sys.stiffness: the upper
/// blocks between its owners (and the lower ones too when `lower`; otherwise the caller mirrors
/// them), each block of the matrix summed by one task.
void project_deferred_coupling(const SubspaceModel& model, const std::vector<DomainRef>& domains, bool lower,
                               UnifiedSystem& sys);

/// World positions and velocity maps of a group's vertices into c.positions and c.G: all of
/// them, or only those listed in `vertices`.
void fill_group_kinematics(const CouplingGroup& grp, const std::vector<DomainRef>& domains, CouplingTerms& c,
                           const std::vector<int>* vertices = nullptr);

}  // namespace quilt
