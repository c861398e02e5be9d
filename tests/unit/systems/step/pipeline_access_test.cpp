// The step pipeline's declarations are the accesses its systems make: each run() receives
// only its declared components (SystemAccess), so a stage that only reads a component cannot
// view it mutably, take a DomainRef's write key for it, or reach a component it does not
// declare; and the scheduler's order check on those declarations fails when a loader does
// not provide what a stage reads.
#include <gtest/gtest.h>

#include <algorithm>

#include "quilt/engine/schedule/scheduler.hpp"
#include "systems/pipeline.hpp"
#include "systems/reference/full_space_implicit.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/external_forces.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/step/state_update.hpp"
#include "systems/step/unified_assembly.hpp"

namespace quilt {
namespace {

template <class A, class... C>
concept CanView = requires(A a) { a.template view<C...>(); };
template <class A, class C>
concept CanKey = requires(A a) { a.template key<C>(); };

// Coupling reads the domains' forces (their local positions) and writes only UnifiedSystem.
static_assert(CanView<SystemAccess<CouplingForces>, const DomainForces>);
static_assert(!CanView<SystemAccess<CouplingForces>, DomainForces>);
static_assert(!CanKey<SystemAccess<CouplingForces>, DomainForces>);
static_assert(CanView<SystemAccess<CouplingForces>, UnifiedSystem>);
// Domain elasticity writes the forces but not the state it evaluates them at.
static_assert(CanKey<SystemAccess<DomainElasticity>, DomainForces>);
static_assert(!CanKey<SystemAccess<DomainElasticity>, RigidFrame>);
static_assert(!CanKey<SystemAccess<DomainElasticity>, ReducedState>);
// Only the state update moves the domains.
static_assert(CanKey<SystemAccess<StateUpdate>, RigidFrame> && CanKey<SystemAccess<StateUpdate>, ReducedState>);
static_assert(!CanKey<SystemAccess<UnifiedAssembly>, RigidFrame>);
// Reconstruction writes the full-space state; nobody upstream of it does.
static_assert(CanView<SystemAccess<Reconstruction>, FullSpaceState>);
static_assert(!CanView<SystemAccess<UnifiedAssembly>, FullSpaceState>);
static_assert(!CanView<SystemAccess<ExternalForces>, const SubspaceModel>);
static_assert(!CanView<SystemAccess<ExternalForces>, Body>);
static_assert(CanView<SystemAccess<FullSpaceImplicit>, FullSpaceState, const Pins>);
static_assert(!CanView<SystemAccess<FullSpaceImplicit>, Pins>);

TEST(PipelineAccess, DeclarationsValidateAndFailWithoutTheirProvider) {
  Scheduler scheduler;
  build_pipeline(scheduler);
  const std::vector<ComponentId> all = loader_components();
  EXPECT_TRUE(scheduler.validate(all).ok());
  // Cases known from the stages themselves: every stage takes gravity and the solver settings
  // from WorldSettings and nobody writes it; Body (names, methods) likewise; the first stage,
  // SleepWake, tests and writes the Asleep tag, so World must provide it too.
  for (const ComponentId& needed : {ComponentId::of<WorldSettings>(), ComponentId::of<Body>(), ComponentId::of<Asleep>()}) {
    std::vector<ComponentId> fewer;
    for (const ComponentId& c : all)
      if (!(c == needed)) fewer.push_back(c);
    const Status s = scheduler.validate(fewer);
    ASSERT_FALSE(s.ok()) << needed.name;
    EXPECT_NE(s.error().message.find(std::string(needed.name)), std::string::npos) << s.error().message;
  }
  // The rest, each left out in turn: it fails exactly when some stage reads it before any stage
  // writes it.
  // Every type a stage reads that no earlier stage writes must come from a loader: leaving one
  // out fails, naming it.
  for (const ComponentId& left_out : all) {
    std::vector<ComponentId> fewer;
    for (const ComponentId& c : all)
      if (!(c == left_out)) fewer.push_back(c);
    bool read_before_written = false;
    bool written = false;
    for (std::size_t i = 0; i < scheduler.size() && !written; ++i) {
      const auto reads = scheduler.system(i).reads();
      if (std::find(reads.begin(), reads.end(), left_out) != reads.end()) read_before_written = true;
      const auto writes = scheduler.system(i).writes();
      written = std::find(writes.begin(), writes.end(), left_out) != writes.end();
    }
    const Status s = scheduler.validate(fewer);
    EXPECT_EQ(s.ok(), !read_before_written) << left_out.name;
    if (!s.ok()) {
      EXPECT_NE(s.error().message.find(std::string(left_out.name)), std::string::npos) << s.error().message;
    }
  }
}

}  // namespace
}  // namespace quilt
