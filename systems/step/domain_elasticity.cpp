#include "systems/step/domain_elasticity.hpp"

#include "components/fem_model.hpp"
#include "components/unified_system.hpp"
#include "engine/fem/tet_kernel.hpp"

namespace quilt {

namespace {

int chunk_count(const DomainInfo& info) {
  return (static_cast<int>(info.elements.size()) + kElementChunk - 1) / kElementChunk;
}

}  // namespace

void init_domain_forces(const SubspaceModel&, std::vector<DomainRef>& domains) {
  for (DomainRef& d : domains) {
    DomainForces& f = *d.forces;
    const int chunks = chunk_count(*d.info);
    f.chunk_force.assign(chunks, VecX::Zero(d.r));
    f.chunk_stiffness.assign(chunks, MatX::Zero(d.r, d.r));
    f.chunk_energy.assign(chunks, 0.0);
    f.internal.setZero(d.r);
    f.stiffness.setZero(d.r, d.r);
    f.fictitious.setZero(d.r);
  }
}

void evaluate_domain_elasticity(const SubspaceModel& model, std::vector<DomainRef>& domains,
                                bool stiffness, bool project) {
  const FemAssembly& fem = *model.assembly;
  const PartitionData& part = *model.partition;
  struct Task {
    int domain, chunk;
  };
  std::vector<Task> tasks;
  for (int i = 0; i < static_cast<int>(domains.size()); ++i) {
    DomainRef& d = domains[i];
    compute_local_positions(fem.rest_x, *d.info, *d.basis, d.reduced->q, d.forces->local_positions);
    for (int c = 0; c < chunk_count(*d.info); ++c) tasks.push_back({i, c});
  }
  const unsigned flags = kEnergy | kForce | (stiffness ? kStiffness | (project ? kProjectPsd : 0u) : 0u);
  for (DomainRef& d : domains) d.forces->clamped_elements = d.forces->inverted_elements = 0;
#pragma omp parallel for schedule(dynamic, 1) if (tasks.size() > 1)
  for (std::size_t ti = 0; ti < tasks.size(); ++ti) {
    DomainRef& d = domains[tasks[ti].domain];
    DomainForces& out = *d.forces;
    const int c = tasks[ti].chunk;
    VecX& f = out.chunk_force[c];
    MatX& K = out.chunk_stiffness[c];
    f.setZero();
    if (stiffness) K.setZero();
    double energy = 0.0;
    int clamped = 0, inverted = 0;
    Eigen::Matrix<double, 12, Eigen::Dynamic> Ue(12, d.r), KU(12, d.r);
    const auto& elems = d.info->elements;
    const int begin = c * kElementChunk;
    const int end = std::min<int>(begin + kElementChunk, static_cast<int>(elems.size()));
    for (int j = begin; j < end; ++j) {
      const int t = elems[j];
      Vec12 xe;
      for (int a = 0; a < 4; ++a) {
        const int k = part.local_index[fem.tets[t][a]];
        xe.segment<3>(3 * a) = out.local_positions.segment<3>(3 * k);
        Ue.middleRows<3>(3 * a) = d.basis->U.middleRows<3>(3 * k);
      }
      const ElementResult r = compute_element(fem.material, fem.rest[t], xe, flags);
      energy += r.energy;
      clamped += r.clamped ? 1 : 0;
      inverted += compute_deformation_gradient(fem.rest[t], xe).determinant() <= 0.0 ? 1 : 0;
      f.noalias() += Ue.transpose() * r.force;
      if (stiffness) {
        KU.noalias() = r.stiffness * Ue;
        K.noalias() += Ue.transpose() * KU;
      }
    }
    out.chunk_energy[c] = energy;
#pragma omp atomic
    out.clamped_elements += clamped;
#pragma omp atomic
    out.inverted_elements += inverted;
  }
  for (DomainRef& d : domains) {
    DomainForces& out = *d.forces;
    out.internal.setZero(d.r);
    if (stiffness) out.stiffness.setZero(d.r, d.r);
    out.energy = 0.0;
    for (std::size_t c = 0; c < out.chunk_force.size(); ++c) {
      out.internal += out.chunk_force[c];
      if (stiffness) out.stiffness += out.chunk_stiffness[c];
      out.energy += out.chunk_energy[c];
    }
    if (stiffness) out.stiffness = 0.5 * (out.stiffness + out.stiffness.transpose()).eval();
  }
}

StepStatus DomainElasticity::run(Registry& registry, const StepContext&) {
  StepStatus status;
  registry.view<SubspaceModel>().each([&](Entity e, SubspaceModel& model) {
    auto domains = gather_domains(registry, model, *model.partition);
    UnifiedSystem& sys = registry.get<UnifiedSystem>(e);
    // Rayleigh βK must dissipate, so a body with β > 0 always uses the projected stiffness.
    sys.project_stiffness = registry.get<FemModel>(e).damping.beta != 0.0;
    evaluate_domain_elasticity(model, domains, true, sys.project_stiffness);
    for (const DomainRef& d : domains)
      if (d.forces->clamped_elements > 0) status.set(StepFlag::ElementsClamped);
  });
  return status;
}

}  // namespace quilt
