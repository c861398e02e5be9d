// Registry, Pool and View: entity lifetimes, swap-and-pop storage against a std::map model,
// multi-component views and their order, and context singletons.
#include "quilt/engine/ecs/registry.hpp"

#include <gtest/gtest.h>

#include <map>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace quilt {
namespace {

struct Position {
  double x = 0, y = 0;
};
struct Velocity {
  double v = 0;
};
struct Tag {
  int id = 0;
};
struct Named {
  explicit Named(std::string s) : name(std::move(s)) {}
  std::string name;
};
struct Settings {
  double gravity = -9.81;
  int iterations = 10;
};

TEST(Entity, DefaultIsNull) {
  Entity e;
  EXPECT_TRUE(e.is_null());
  EXPECT_EQ(e, kNullEntity);
  EXPECT_FALSE(Registry{}.alive(kNullEntity));
}

TEST(Registry, CreateDestroyRecycleBumpsGeneration) {
  Registry reg;
  const Entity a = reg.create();
  const Entity b = reg.create();
  EXPECT_FALSE(a.is_null());
  EXPECT_EQ(a.generation, 1u);
  EXPECT_NE(a, b);
  EXPECT_TRUE(reg.alive(a));
  EXPECT_EQ(reg.alive_count(), 2u);

  EXPECT_TRUE(reg.destroy(a));
  EXPECT_FALSE(reg.alive(a));
  EXPECT_FALSE(reg.destroy(a));  // double destroy is a no-op
  EXPECT_EQ(reg.alive_count(), 1u);

  const Entity c = reg.create();  // reuses a's index
  EXPECT_EQ(c.index, a.index);
  EXPECT_EQ(c.generation, a.generation + 1);
  EXPECT_TRUE(reg.alive(c));
  EXPECT_FALSE(reg.alive(a));  // the stale handle stays dead after reuse
  EXPECT_FALSE(reg.destroy(a));
  EXPECT_TRUE(reg.alive(c));
  EXPECT_EQ(reg.alive_count(), 2u);

  // A hand-made handle with a future generation is not alive either.
  EXPECT_FALSE(reg.alive(Entity{c.index, c.generation + 1}));
  EXPECT_FALSE(reg.alive(Entity{1000, 1}));
}

TEST(Registry, StaleHandleSeesNoComponents) {
  Registry reg;
  const Entity a = reg.create();
  reg.emplace<Tag>(a, 7);
  reg.destroy(a);
  const Entity b = reg.create();
  ASSERT_EQ(b.index, a.index);
  reg.emplace<Tag>(b, 8);
  EXPECT_FALSE(reg.has<Tag>(a));
  EXPECT_EQ(reg.try_get<Tag>(a), nullptr);
  EXPECT_FALSE(reg.remove<Tag>(a));
  EXPECT_EQ(reg.get<Tag>(b).id, 8);
}

TEST(Registry, DestroyRemovesAllComponents) {
  Registry reg;
  const Entity a = reg.create();
  const Entity b = reg.create();
  reg.emplace<Position>(a, 1.0, 2.0);
  reg.emplace<Velocity>(a, 3.0);
  reg.emplace<Tag>(a, 1);
  reg.emplace<Position>(b, 5.0, 6.0);
  reg.destroy(a);
  EXPECT_EQ(reg.count<Position>(), 1u);
  EXPECT_EQ(reg.count<Velocity>(), 0u);
  EXPECT_EQ(reg.count<Tag>(), 0u);
  EXPECT_EQ(reg.get<Position>(b).x, 5.0);
}

TEST(Registry, EmplaceGetReplaceRemove) {
  Registry reg;
  const Entity e = reg.create();
  EXPECT_FALSE(reg.has<Position>(e));
  EXPECT_EQ(reg.count<Position>(), 0u);  // no pool yet

  Position& p = reg.emplace<Position>(e, 1.0, 2.0);  // aggregate init from args
  EXPECT_EQ(p.y, 2.0);
  EXPECT_TRUE(reg.has<Position>(e));
  reg.get<Position>(e).x = 4.0;
  const Registry& cref = reg;
  EXPECT_EQ(cref.get<Position>(e).x, 4.0);
  EXPECT_EQ(cref.try_get<Position>(e)->x, 4.0);

  reg.emplace<Position>(e, 9.0, 9.0);  // replaces
  EXPECT_EQ(reg.count<Position>(), 1u);
  EXPECT_EQ(reg.get<Position>(e).x, 9.0);

  reg.emplace<Named>(e, std::string("beam"));  // constructor
  EXPECT_EQ(reg.get<Named>(e).name, "beam");

  EXPECT_TRUE(reg.remove<Position>(e));
  EXPECT_FALSE(reg.remove<Position>(e));
  EXPECT_FALSE(reg.has<Position>(e));
  EXPECT_TRUE(reg.has<Named>(e));
  EXPECT_EQ(reg.try_get<Velocity>(e), nullptr);  // never-used type
}

TEST(Registry, ManyComponentsOnManyEntities) {
  Registry reg;
  std::vector<Entity> es;
  for (int i = 0; i < 1000; ++i) {
    const Entity e = reg.create();
    es.push_back(e);
    reg.emplace<Tag>(e, i);
    if (i % 2 == 0) reg.emplace<Velocity>(e, i * 0.5);
    if (i % 3 == 0) reg.emplace<Position>(e, double(i), -double(i));
  }
  EXPECT_EQ(reg.count<Tag>(), 1000u);
  EXPECT_EQ(reg.count<Velocity>(), 500u);
  EXPECT_EQ(reg.count<Position>(), 334u);
  for (int i = 0; i < 1000; ++i) {
    EXPECT_EQ(reg.get<Tag>(es[i]).id, i);
    EXPECT_EQ(reg.has<Velocity>(es[i]), i % 2 == 0);
    if (i % 3 == 0) {
      EXPECT_EQ(reg.get<Position>(es[i]).y, -double(i));
    }
  }
}

TEST(Registry, RemoveInTheMiddleKeepsOthers) {
  Registry reg;
  std::vector<Entity> es;
  for (int i = 0; i < 5; ++i) {
    es.push_back(reg.create());
    reg.emplace<Tag>(es.back(), i);
  }
  reg.remove<Tag>(es[1]);  // last (4) moves into slot 1
  reg.destroy(es[2]);
  for (int i : {0, 3, 4}) EXPECT_EQ(reg.get<Tag>(es[i]).id, i);
  EXPECT_EQ(reg.count<Tag>(), 3u);
  const std::vector<Entity> dense = reg.pool<Tag>().owners();
  EXPECT_EQ(dense, (std::vector<Entity>{es[0], es[4], es[3]}));
}

// Random create/destroy/emplace/remove against a std::map model: catches any swap-and-pop
// bookkeeping error (a wrong sparse slot shows up as a wrong value or a phantom member).
TEST(Registry, RandomOperationsMatchMapModel) {
  Registry reg;
  std::mt19937 rng(12345);
  std::vector<Entity> handles;  // live and dead, so stale handles get exercised
  std::set<std::pair<std::uint32_t, std::uint32_t>> live;
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> tags;
  std::map<std::pair<std::uint32_t, std::uint32_t>, double> vels;
  auto key = [](Entity e) { return std::pair{e.index, e.generation}; };

  for (int op = 0; op < 20000; ++op) {
    const int kind = static_cast<int>(rng() % 10);
    if (kind < 2 || handles.empty()) {
      const Entity e = reg.create();
      EXPECT_EQ(live.count(key(e)), 0u);
      handles.push_back(e);
      live.insert(key(e));
      continue;
    }
    const Entity e = handles[rng() % handles.size()];
    const bool is_live = live.count(key(e)) > 0;
    ASSERT_EQ(reg.alive(e), is_live);
    switch (kind) {
      case 2:
        EXPECT_EQ(reg.destroy(e), is_live);
        live.erase(key(e));
        tags.erase(key(e));
        vels.erase(key(e));
        break;
      case 3:
      case 4:
        if (is_live) {
          const int v = static_cast<int>(rng() % 1000);
          reg.emplace<Tag>(e, v);
          tags[key(e)] = v;
        }
        break;
      case 5:
        if (is_live) {
          const double v = static_cast<double>(rng() % 1000) * 0.25;
          reg.emplace<Velocity>(e, v);
          vels[key(e)] = v;
        }
        break;
      case 6:
        EXPECT_EQ(reg.remove<Tag>(e), tags.erase(key(e)) > 0);
        break;
      case 7:
        EXPECT_EQ(reg.remove<Velocity>(e), vels.erase(key(e)) > 0);
        break;
      default: {
        const Tag* t = reg.try_get<Tag>(e);
        auto it = tags.find(key(e));
        ASSERT_EQ(t != nullptr, it != tags.end());
        if (t) {
          EXPECT_EQ(t->id, it->second);
        }
      }
    }
  }
  ASSERT_EQ(reg.alive_count(), live.size());
  ASSERT_EQ(reg.count<Tag>(), tags.size());
  ASSERT_EQ(reg.count<Velocity>(), vels.size());
  for (const Entity e : handles) {
    auto t = tags.find(key(e));
    auto v = vels.find(key(e));
    ASSERT_EQ(reg.has<Tag>(e), t != tags.end());
    ASSERT_EQ(reg.has<Velocity>(e), v != vels.end());
    if (t != tags.end()) {
      EXPECT_EQ(reg.get<Tag>(e).id, t->second);
    }
    if (v != vels.end()) {
      EXPECT_EQ(reg.get<Velocity>(e).v, v->second);
    }
  }
  // The view over both visits exactly the model's intersection.
  std::size_t both = 0;
  reg.view<Tag, Velocity>().each([&](Entity e, Tag& t, Velocity& v) {
    ++both;
    EXPECT_EQ(t.id, tags.at(key(e)));
    EXPECT_EQ(v.v, vels.at(key(e)));
  });
  std::size_t expected = 0;
  for (const auto& [k, _] : tags) expected += vels.count(k);
  EXPECT_EQ(both, expected);
}

TEST(View, OneTwoThreeComponents) {
  Registry reg;
  std::vector<Entity> es;
  for (int i = 0; i < 12; ++i) {
    es.push_back(reg.create());
    reg.emplace<Tag>(es.back(), i);
    if (i % 2 == 0) reg.emplace<Velocity>(es.back(), double(i));
    if (i % 3 == 0) reg.emplace<Position>(es.back(), double(i), 0.0);
  }
  int n1 = 0, n2 = 0, n3 = 0;
  reg.view<Tag>().each([&](Entity, Tag&) { ++n1; });
  reg.view<Tag, Velocity>().each([&](Entity e, Tag& t, Velocity& v) {
    ++n2;
    EXPECT_EQ(v.v, double(t.id));
    EXPECT_TRUE(reg.has<Velocity>(e));
  });
  reg.view<Tag, Velocity, Position>().each([&](Tag& t, Velocity&, Position& p) {  // no Entity
    ++n3;
    EXPECT_EQ(t.id % 6, 0);
    EXPECT_EQ(p.x, double(t.id));
  });
  EXPECT_EQ(n1, 12);
  EXPECT_EQ(n2, 6);
  EXPECT_EQ(n3, 2);

  std::vector<Entity> ranged;
  for (Entity e : reg.view<Tag, Velocity, Position>()) ranged.push_back(e);
  EXPECT_EQ(ranged, (std::vector<Entity>{es[0], es[6]}));

  // A type nobody has gives an empty view, not a crash.
  int none = 0;
  for (Entity e : reg.view<Tag, Named>()) none += static_cast<int>(e.index) + 1;
  EXPECT_EQ(none, 0);
}

// Exclude<X...>: the entities holding X drop out of each(), range-for and contains(), whichever
// pool leads, and come back when X is removed.
TEST(View, ExcludeLeavesOutTheEntitiesHoldingTheExcludedTypes) {
  Registry reg;
  std::vector<Entity> es;
  for (int i = 0; i < 10; ++i) {
    es.push_back(reg.create());
    reg.emplace<Tag>(es.back(), i);
    if (i % 2 == 0) reg.emplace<Velocity>(es.back(), double(i));
    if (i % 3 == 0) reg.emplace<Position>(es.back(), double(i), 0.0);  // 0, 3, 6, 9
  }
  std::vector<int> seen;
  reg.view<Tag>(Exclude<Position>{}).each([&](Tag& t) { seen.push_back(t.id); });
  EXPECT_EQ(seen, (std::vector<int>{1, 2, 4, 5, 7, 8}));
  seen.clear();
  reg.view<Tag>(Exclude<Position, Velocity>{}).each([&](Tag& t) { seen.push_back(t.id); });
  EXPECT_EQ(seen, (std::vector<int>{1, 5, 7}));
  std::vector<Entity> ranged;
  for (Entity e : reg.view<Tag, Velocity>(Exclude<Position>{})) ranged.push_back(e);
  EXPECT_EQ(ranged, (std::vector<Entity>{es[2], es[4], es[8]}));
  EXPECT_FALSE(reg.view<Tag>(Exclude<Position>{}).contains(es[3]));
  reg.remove<Position>(es[3]);
  EXPECT_TRUE(reg.view<Tag>(Exclude<Position>{}).contains(es[3]));
  // A type nobody has excludes nothing.
  int all = 0;
  reg.view<Tag>(Exclude<Named>{}).each([&](Tag&) { ++all; });
  EXPECT_EQ(all, 10);
}

TEST(View, ConstComponentsAndWrites) {
  Registry reg;
  const Entity e = reg.create();
  reg.emplace<Position>(e, 1.0, 0.0);
  reg.emplace<Velocity>(e, 2.0);
  auto view = reg.view<const Velocity, Position>();
  view.each([](const Velocity& v, Position& p) { p.x += v.v; });
  EXPECT_EQ(reg.get<Position>(e).x, 3.0);
  static_assert(std::is_same_v<decltype(view.get<const Velocity>(e)), const Velocity&>);
  EXPECT_EQ(view.get<const Velocity>(e).v, 2.0);
  EXPECT_TRUE(view.contains(e));
}

TEST(View, IteratesSmallestPoolInDenseOrder) {
  Registry reg;
  std::vector<Entity> es;
  for (int i = 0; i < 10; ++i) {
    es.push_back(reg.create());
    reg.emplace<Tag>(es.back(), i);
  }
  // Velocity (the smaller pool) is filled in reverse, so its dense order differs from Tag's.
  for (int i = 9; i >= 0; i -= 3) reg.emplace<Velocity>(es[i], double(i));
  std::vector<int> order;
  for (Entity e : reg.view<Tag, Velocity>()) order.push_back(reg.get<Tag>(e).id);
  EXPECT_EQ(order, (std::vector<int>{9, 6, 3, 0}));
  std::vector<int> order2;
  reg.view<Velocity, Tag>().each([&](Velocity&, Tag& t) { order2.push_back(t.id); });
  EXPECT_EQ(order2, order);  // the lead is the smaller pool whatever the listing order

  // Same operation history, same order.
  Registry again;
  std::vector<Entity> es2;
  for (int i = 0; i < 10; ++i) {
    es2.push_back(again.create());
    again.emplace<Tag>(es2.back(), i);
  }
  for (int i = 9; i >= 0; i -= 3) again.emplace<Velocity>(es2[i], double(i));
  std::vector<int> order3;
  for (Entity e : again.view<Tag, Velocity>()) order3.push_back(again.get<Tag>(e).id);
  EXPECT_EQ(order3, order);
}

TEST(Registry, ContextSingletons) {
  Registry reg;
  EXPECT_EQ(reg.try_context<Settings>(), nullptr);
  Settings& s = reg.set_context<Settings>();
  EXPECT_EQ(s.iterations, 10);
  s.iterations = 3;
  EXPECT_EQ(reg.context<Settings>().iterations, 3);
  reg.set_context<Settings>(-1.0, 7);  // replaces
  EXPECT_EQ(reg.context<Settings>().gravity, -1.0);
  EXPECT_EQ(reg.try_context<Settings>()->iterations, 7);
  reg.set_context<Named>(std::string("ctx"));
  const Registry& cref = reg;
  EXPECT_EQ(cref.context<Named>().name, "ctx");
  EXPECT_TRUE(reg.erase_context<Named>());
  EXPECT_EQ(reg.try_context<Named>(), nullptr);
  EXPECT_EQ(reg.count<Settings>(), 0u);  // context values are not components
}

TEST(Registry, ComponentNamesAreUnqualified) {
  EXPECT_EQ(Registry::component_name<Position>(), "Position");
  EXPECT_EQ(Registry::component_name<const Velocity>(), "Velocity");
  EXPECT_EQ(Registry::component_name<Entity>(), "Entity");
  EXPECT_EQ(Registry::component_name<int>(), "int");
  // Nested quilt names are stripped too (GCC also spells out the default allocator).
  EXPECT_TRUE(Registry::component_name<std::vector<Tag>>().starts_with("std::vector<Tag"));
  EXPECT_EQ(detail::clean_type_name("static f() [with T = quilt::fem::Basis; X = int]", "T"),
            "Basis");
  EXPECT_EQ(detail::clean_type_name("f() [T = quilt::(anonymous namespace)::Pin]", "T"), "Pin");
}

TEST(Registry, TypeIndexIgnoresConst) {
  EXPECT_EQ(detail::type_index<Tag>(), detail::type_index<const Tag>());
  EXPECT_NE(detail::type_index<Tag>(), detail::type_index<Velocity>());
}

#if !defined(NDEBUG) || defined(QUILT_ENABLE_ASSERTS)
TEST(Registry, GetOnStaleHandleAsserts) {
  struct Fired : std::runtime_error {
    using std::runtime_error::runtime_error;
  };
  const AssertHandler saved = assert_handler();
  assert_handler() = [](const char*, const char* msg, const char*, int) { throw Fired(msg); };
  Registry reg;
  const Entity a = reg.create();
  reg.emplace<Tag>(a, 1);
  reg.destroy(a);
  reg.emplace<Tag>(reg.create(), 2);  // reuses the index
  EXPECT_THROW(reg.get<Tag>(a), Fired);
  EXPECT_THROW(reg.emplace<Tag>(a, 3), Fired);
  assert_handler() = saved;
}
#endif

}  // namespace
}  // namespace quilt
