// Access: what a system declares is all it can reach. The compile-time half checks, through
// concepts, that undeclared and non-const-of-read accesses are not expressions at all; the
// run-time half that granted ones reach the registry's own components.
#include "quilt/engine/ecs/access.hpp"

#include <gtest/gtest.h>

#include <type_traits>

namespace quilt {
namespace {

struct Mesh {
  int n = 0;
};
struct Forces {
  double f = 0;
};
struct State {
  double q = 0;
};
struct Settings {
  double g = 9.81;
};

template <class A, class... C>
concept CanView = requires(A a) { a.template view<C...>(); };
template <class A, class C>
concept CanGet = requires(A a, Entity e) { a.template get<C>(e); };
template <class A, class C>
concept CanEmplace = requires(A a, Entity e) { a.template emplace<C>(e); };
template <class A, class C>
concept CanContext = requires(A a) { a.template context<C>(); };
template <class A, class C>
concept CanKey = requires(A a) { a.template key<C>(); };
template <class A, class C, class X>
concept CanViewExcluding = requires(A a) { a.template view<C>(Exclude<X>{}); };

using Integrate = Access<Reads<Mesh, Settings>, Writes<State>>;

// Reads are const only; writes either way; undeclared types not at all.
static_assert(CanView<Integrate, const Mesh>);
static_assert(!CanView<Integrate, Mesh>);
static_assert(CanView<Integrate, State>);
static_assert(CanView<Integrate, const State, const Mesh>);
static_assert(!CanView<Integrate, const Forces>);
static_assert(!CanView<Integrate, State, Forces>);
static_assert(CanGet<Integrate, const Mesh> && !CanGet<Integrate, Mesh> && !CanGet<Integrate, const Forces>);
static_assert(CanEmplace<Integrate, State> && !CanEmplace<Integrate, Mesh>);
static_assert(CanContext<Integrate, const Settings> && !CanContext<Integrate, Settings>);
static_assert(CanKey<Integrate, State> && !CanKey<Integrate, Mesh> && !CanKey<Integrate, Forces>);
// An excluded type is read.
static_assert(CanViewExcluding<Integrate, State, Mesh> && !CanViewExcluding<Integrate, State, Forces>);
static_assert(std::is_same_v<decltype(std::declval<Integrate>().get<const Mesh>(Entity{})), const Mesh&>);

// Narrowing converts, widening does not; the owner's Registry& and FullAccess convert to any.
static_assert(std::is_convertible_v<Integrate, Access<Reads<Mesh, State>, Writes<>>>);
static_assert(std::is_convertible_v<Integrate, Access<Reads<>, Writes<State>>>);
static_assert(!std::is_convertible_v<Integrate, Access<Reads<>, Writes<Mesh>>>);
static_assert(!std::is_convertible_v<Integrate, Access<Reads<Forces>, Writes<>>>);
static_assert(!std::is_convertible_v<Access<Reads<Mesh>, Writes<>>, Integrate>);
static_assert(std::is_convertible_v<Registry&, Integrate>);
static_assert(std::is_convertible_v<FullAccess, Integrate>);
static_assert(!std::is_convertible_v<Integrate, FullAccess>);
static_assert(CanView<FullAccess, Mesh, Forces, State>);

TEST(Access, GrantedAccessesReachTheRegistrysComponents) {
  Registry reg;
  const Entity a = reg.create(), b = reg.create();
  reg.emplace<Mesh>(a, 3);
  reg.emplace<State>(a);
  reg.emplace<Mesh>(b, 5);
  reg.set_context<Settings>();
  const Integrate access(reg);
  int seen = 0;
  access.view<const Mesh, State>().each([&](const Mesh& m, State& s) {
    s.q = m.n * access.context<const Settings>().g;
    ++seen;
  });
  EXPECT_EQ(seen, 1);  // b has no State
  EXPECT_DOUBLE_EQ(reg.get<State>(a).q, 3 * 9.81);
  EXPECT_EQ(access.try_get<const State>(b), nullptr);
  EXPECT_TRUE(access.has<Mesh>(b));
  access.emplace<State>(b).q = 1.0;
  EXPECT_DOUBLE_EQ(reg.get<State>(b).q, 1.0);
  EXPECT_TRUE(access.remove<State>(b));
  // A narrower handle sees the same registry.
  const Access<Reads<State>, Writes<>> reader = access;
  EXPECT_DOUBLE_EQ(reader.get<const State>(a).q, 3 * 9.81);
}

}  // namespace
}  // namespace quilt
