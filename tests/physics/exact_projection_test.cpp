// A domain evaluated exactly projects the assembled K itself: Uᵀ K U from K's columns and U's
// rows (domain_elasticity.cpp, project_exact_stiffness), checked against Eigen's sparse product
// and for the same bits at one and two threads, on a beam large enough to split the work.
#include <gtest/gtest.h>
#include <omp.h>

#include "quilt/components/domain_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/math/symmetrize.hpp"
#include "quilt/world.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "tests/support/domain_scenes.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {
namespace {

TEST(ExactProjection, IsTheBasisProjectionOfTheAssembledStiffnessAtAnyThreadCount) {
  test::BeamSpec b = test::default_beam();
  b.cells = {40, 6, 6};  // 2,009 vertices: nnz(K) · r over the parallel threshold
  b.cuts = {};
  b.modes = 20;
  auto w = test::make_world(test::make_beam_scene(b));
  ASSERT_TRUE(w);
  for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());  // a bent, moving state
  Registry& reg = w->registry();
  const SubspaceModel& model = reg.get<SubspaceModel>(w->entity(0));
  auto domains = gather_domains(reg, model, *model.partition);
  ASSERT_EQ(domains.size(), 1u);
  const int threads = omp_get_max_threads();
  evaluate_domain_elasticity(model, domains, true, false, FullAccess(reg).key<DomainForces>());
  const MatX at_threads = domains[0].forces->stiffness;
  omp_set_num_threads(1);
  evaluate_domain_elasticity(model, domains, true, false, FullAccess(reg).key<DomainForces>());
  omp_set_num_threads(threads);
  const MatX at_one = domains[0].forces->stiffness;
  const DomainForces& f = *domains[0].forces;
  const MatX& U = domains[0].basis->U;
  const MatX KU = f.vertex_stiffness * U;
  MatX expected = U.transpose() * KU;
  symmetrize(expected);
  const double difference = (at_threads - expected).norm() / expected.norm();
  std::printf("r = %d, %ld nonzeros, %d threads: relative difference from Eigen's Uᵀ(K U) %.2e\n", b.modes,
              static_cast<long>(f.vertex_stiffness.nonZeros()), threads, difference);
  EXPECT_LT(difference, 1e-13);
  EXPECT_TRUE(at_threads == at_one) << "the projection's bits depend on the thread count";
}

}  // namespace
}  // namespace quilt
