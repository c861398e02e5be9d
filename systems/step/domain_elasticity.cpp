#include "systems/step/domain_elasticity.hpp"

#include "quilt/engine/math/symmetrize.hpp"
#include "quilt/engine/util/parallel.hpp"

#include "quilt/components/fem_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "systems/step/cubature_evaluation.hpp"

namespace quilt {

void init_domain_forces(const SubspaceModel& model, std::vector<DomainRef>& domains) {
  for (std::size_t i = 0; i < domains.size(); ++i) {
    DomainRef& d = domains[i];
    DomainForces& f = *d.forces;
    const FemAssembly& fem = *model.domain_assembly[i];
    f.vertex_force.setZero(3 * fem.vertex_count);
    f.vertex_stiffness = fem.pattern;
    f.stiffness_basis.setZero(3 * fem.vertex_count, d.r);
    f.internal.setZero(d.r);
    f.stiffness.setZero(d.r, d.r);
    f.fictitious.setZero(d.r);
  }
}

void evaluate_domain_elasticity(const SubspaceModel& model, std::vector<DomainRef>& domains,
                                bool stiffness, bool project) {
  const int count = static_cast<int>(domains.size());
  std::size_t elements = 0;
  for (std::size_t i = 0; i < domains.size(); ++i)
    elements += model.cubature && !model.cubature->domain.empty() ? 8 * model.cubature->domain[i].elements.size()
                                                                  : domains[i].info->elements.size();
  // Across domains when there are several (each domain's assembly then runs on one thread:
  // OpenMP does not nest), inside the one domain's assembly otherwise. Small bodies stay on
  // one thread: a parallel region costs more than their whole evaluation, and far more on
  // shared cores (measured: a 192-tet bar took 10× longer per step under ctest -j2).
  for_each_index_dynamic(static_cast<int>(count), count > 1 && elements >= kParallelBodyElements, [&](int i) {
    DomainRef& d = domains[i];
    DomainForces& out = *d.forces;
    const FemAssembly& fem = *model.domain_assembly[i];
    compute_local_positions(model.assembly->rest_x, *d.info, *d.basis, d.reduced->q, out.local_positions);
    if (model.cubature && !model.cubature->domain.empty() && !model.cubature->domain[i].elements.empty()) {
      evaluate_domain_rule(model, i, d, model.cubature->domain[i], stiffness, project);
      return;
    }
    const AssemblyStats st =
        stiffness ? compute_forces_and_stiffness(fem, out.local_positions, out.vertex_force, out.vertex_stiffness, project)
                  : compute_elastic_forces(fem, out.local_positions, out.vertex_force);
    out.energy = st.energy;
    out.clamped_elements = st.clamped_elements;
    out.inverted_elements = st.inverted_elements;
    const MatX& U = d.basis->U;
    out.internal.noalias() = U.transpose() * out.vertex_force;
    if (stiffness) {
      // Vertex-pair blocks summed over the elements first (the sparse K), then projected
      // once: nnz(K)·r + 3n·r² flops instead of (144 r + 12 r²) per element (DESIGN §5).
      out.stiffness_basis.noalias() = out.vertex_stiffness * U;
      // Coefficient-wise (r × r dot products): Eigen's blocked GEMM would allocate its packing
      // buffers, and split itself over threads, on every call.
      out.stiffness.noalias() = U.transpose().lazyProduct(out.stiffness_basis);
      symmetrize(out.stiffness);
    }
  });
}

StepStatus DomainElasticity::run(Registry& registry, const StepContext&) {
  StepStatus status;
  registry.view<SubspaceModel>().each([&](Entity e, SubspaceModel& model) {
    thread_local std::vector<DomainRef> domains;
    gather_domains(registry, model, *model.partition, domains);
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
