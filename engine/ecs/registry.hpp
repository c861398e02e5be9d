// Registry: entities, one Pool per component type, views over several pools, and context
// singletons (STYLE §3). View<C...> iterates the entities holding all of C, smallest pool first.
#pragma once
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/ecs/pool.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

namespace detail {

inline std::size_t next_type_index() {
  // Atomic because two threads may touch a component type for the first time concurrently
  // (the function-local static in type_index_of is itself initialised thread-safely).
  static std::atomic<std::size_t> counter{0};
  return counter.fetch_add(1, std::memory_order_relaxed);
}

template <class C>
std::size_t type_index_of() {
  static const std::size_t id = next_type_index();
  return id;
}

/// Dense per-process id of a component type, assigned on first use. `const A` and `A` share
/// an id. Ids depend on first-use order, so never persist them; persist component_name().
template <class C>
std::size_t type_index() {
  return type_index_of<std::remove_cvref_t<C>>();
}

/// Extracts the type bound to template parameter `param` from a __PRETTY_FUNCTION__ string and
/// strips qualifiers that start at quilt:: or an anonymous namespace ("quilt::fem::Basis" →
/// "Basis", "std::vector<quilt::Pin>" → "std::vector<Pin>"). Defined in registry.cpp.
std::string clean_type_name(std::string_view pretty_function, std::string_view param);

template <class T>
std::string_view type_name() {
  static const std::string name = clean_type_name(__PRETTY_FUNCTION__, "T");
  return name;
}

struct ContextSlotBase {
  virtual ~ContextSlotBase() = default;
};

template <class C>
struct ContextSlot final : ContextSlotBase {
  template <class... Args>
  explicit ContextSlot(Args&&... args) : value(make_component<C>(std::forward<Args>(args)...)) {}
  C value;
};

}  // namespace detail

/// Entities holding every component in C..., found by walking the smallest of the pools (the
/// "lead") in its dense order, so the order is deterministic for a given operation history.
/// A `const A` parameter yields `const A&` (read-only access, the EnTT constness convention).
///
///   reg.view<const Basis, ReducedState>().each([](Entity e, const Basis& b, ReducedState& s) {..});
///   for (Entity e : reg.view<RigidFrame>()) {..}
///
/// The view borrows the registry's pools: do not add or remove components of the viewed types,
/// nor destroy entities, while iterating (swap-and-pop would skip or revisit elements).
/// Modifying component values is fine.
/// `registry.view<A, B>(Exclude<Asleep>{})`: the entities holding A and B but no Asleep (at
/// most kMaxExcluded types).
template <class... X>
struct Exclude {};

template <class... C>
class View {
  static_assert(sizeof...(C) > 0, "View needs at least one component type");

 public:
  static constexpr std::size_t kMaxExcluded = 2;

  explicit View(Pool<std::remove_const_t<C>>*... pools) : pools_(pools...) {
    std::size_t best = static_cast<std::size_t>(-1);
    // Smallest pool leads; ties go to the first listed, so the choice is deterministic.
    std::apply(
        [&](auto*... p) {
          ((p->size() < best ? (best = p->size(), lead_ = &p->owners(), 0) : 0), ...);
        },
        pools_);
  }

  /// Calls f(Entity, C&...) (or f(C&...)) for each matching entity.
  template <class F>
  void each(F&& f) const {
    each_impl(f, std::index_sequence_for<C...>{});
  }

  bool contains(Entity e) const {
    return std::apply([&](auto*... p) { return (p->contains(e) && ...); }, pools_) && !excluded(e);
  }

  /// Leaves out the entities that hold a component of `pool`'s type.
  View& exclude(const PoolBase* pool) {
    QUILT_ASSERT(excluded_count_ < kMaxExcluded, "View::exclude: too many excluded types");
    excluded_[excluded_count_++] = pool;
    return *this;
  }

  /// Component T (one of C..., with its constness) of an entity in the view (asserted).
  template <class T>
  T& get(Entity e) const {
    return std::get<Pool<std::remove_const_t<T>>*>(pools_)->get(e);
  }

  /// Upper bound on the number of matches: the lead pool's size.
  std::size_t size_hint() const { return lead_->size(); }

  /// Forward iterator over matching entities (what range-for uses).
  class Iterator {
   public:
    using value_type = Entity;
    using difference_type = std::ptrdiff_t;

    Iterator() = default;
    Iterator(const View* view, std::size_t i) : view_(view), i_(i) { skip(); }
    Entity operator*() const { return (*view_->lead_)[i_]; }
    Iterator& operator++() {
      ++i_;
      skip();
      return *this;
    }
    Iterator operator++(int) {
      Iterator old = *this;
      ++*this;
      return old;
    }
    bool operator==(const Iterator& o) const { return i_ == o.i_; }

   private:
    void skip() {
      const auto& owners = *view_->lead_;
      while (i_ < owners.size() && !view_->contains(owners[i_])) ++i_;
    }
    const View* view_ = nullptr;
    std::size_t i_ = 0;
  };

  Iterator begin() const { return Iterator(this, 0); }
  Iterator end() const { return Iterator(this, lead_->size()); }

 private:
  template <class F, std::size_t... I>
  void each_impl(F& f, std::index_sequence<I...>) const {
    const std::vector<Entity>& owners = *lead_;
    for (std::size_t i = 0; i < owners.size(); ++i) {
      const Entity e = owners[i];
      if (excluded(e)) continue;
      // One lookup per pool: try_get both tests membership and yields the component.
      const std::tuple<C*...> ptrs{std::get<I>(pools_)->try_get(e)...};
      if (((std::get<I>(ptrs) == nullptr) || ...)) continue;
      if constexpr (std::is_invocable_v<F&, Entity, C&...>) {
        f(e, *std::get<I>(ptrs)...);
      } else {
        f(*std::get<I>(ptrs)...);
      }
    }
  }

  bool excluded(Entity e) const {
    for (std::size_t k = 0; k < excluded_count_; ++k)
      if (excluded_[k]->contains(e)) return true;
    return false;
  }

  std::tuple<Pool<std::remove_const_t<C>>*...> pools_;
  const std::vector<Entity>* lead_ = nullptr;
  const PoolBase* excluded_[kMaxExcluded] = {};
  std::size_t excluded_count_ = 0;
};

/// Owns all entities and components of one world.
/// Not thread-safe: systems parallelise inside themselves over views, not over the registry.
class Registry {
 public:
  Registry() = default;
  Registry(const Registry&) = delete;
  Registry& operator=(const Registry&) = delete;
  Registry(Registry&&) noexcept = default;
  Registry& operator=(Registry&&) noexcept = default;
  ~Registry() = default;

  /// New live entity; reuses the most recently freed index (LIFO) with its bumped generation.
  Entity create();
  /// Removes all of e's components, bumps the generation and frees the index.
  /// Returns false (and does nothing) for null or stale handles.
  bool destroy(Entity e);
  /// True only for the current handle of a live entity; stale and null handles are not alive.
  bool alive(Entity e) const;
  std::size_t alive_count() const { return alive_count_; }

  /// Adds C to a live entity (asserted), replacing any C it already has. The returned
  /// reference is invalidated by the next emplace/remove of a C on any entity.
  template <class C, class... Args>
  C& emplace(Entity e, Args&&... args) {
    QUILT_ASSERT(alive(e), "Registry::emplace on a dead or null entity");
    return assure<C>().emplace(e, std::forward<Args>(args)...);
  }

  /// e must be alive and hold a C (asserted).
  template <class C>
  C& get(Entity e) {
    QUILT_ASSERT(alive(e), "Registry::get on a dead or stale entity");
    Pool<C>* pool = pool_if<C>();
    QUILT_ASSERT(pool != nullptr, "Registry::get: no entity has this component type");
    return pool->get(e);
  }
  template <class C>
  const C& get(Entity e) const {
    return const_cast<Registry*>(this)->get<C>(e);
  }

  /// nullptr when e is dead/stale or has no C.
  template <class C>
  C* try_get(Entity e) {
    Pool<C>* pool = pool_if<C>();
    return pool ? pool->try_get(e) : nullptr;
  }
  template <class C>
  const C* try_get(Entity e) const {
    return const_cast<Registry*>(this)->try_get<C>(e);
  }

  template <class C>
  bool has(Entity e) const {
    const Pool<C>* pool = pool_if<C>();
    return pool != nullptr && pool->contains(e);
  }

  /// Returns whether a C was removed (false for stale handles or when absent).
  template <class C>
  bool remove(Entity e) {
    Pool<C>* pool = pool_if<C>();
    return pool != nullptr && pool->remove(e);
  }

  /// Number of entities holding a C.
  template <class C>
  std::size_t count() const {
    const Pool<C>* pool = pool_if<C>();
    return pool ? pool->size() : 0;
  }

  /// See View. Creates empty pools for types not seen yet, so the view is always valid.
  template <class... C>
  View<C...> view() {
    return View<C...>(&assure<std::remove_const_t<C>>()...);
  }
  /// The same, leaving out the entities that hold any of X...
  template <class... C, class... X>
  View<C...> view(Exclude<X...>) {
    static_assert(sizeof...(X) <= View<C...>::kMaxExcluded, "exclude at most View::kMaxExcluded types");
    View<C...> v(&assure<std::remove_const_t<C>>()...);
    (v.exclude(&assure<std::remove_cvref_t<X>>()), ...);
    return v;
  }

  /// Direct access to one type's storage (dense arrays, e.g. for OpenMP loops).
  template <class C>
  Pool<C>& pool() {
    return assure<C>();
  }

  /// Readable, unqualified name of C for tables and error messages ("quilt::RigidFrame" →
  /// "RigidFrame"). Stable across runs, unlike type ids.
  template <class C>
  static std::string_view component_name() {
    return detail::type_name<std::remove_cvref_t<C>>();
  }

  // --- context: singletons not tied to an entity (settings, solver caches, clocks) ---------

  /// Creates (or replaces) the context value of type C.
  template <class C, class... Args>
  C& set_context(Args&&... args) {
    const std::size_t id = detail::type_index<C>();
    if (id >= context_.size()) context_.resize(id + 1);
    auto slot = std::make_unique<detail::ContextSlot<C>>(std::forward<Args>(args)...);
    C& value = slot->value;
    context_[id] = std::move(slot);
    return value;
  }
  /// nullptr when not set.
  template <class C>
  C* try_context() {
    const std::size_t id = detail::type_index<C>();
    if (id >= context_.size() || !context_[id]) return nullptr;
    return &static_cast<detail::ContextSlot<C>*>(context_[id].get())->value;
  }
  template <class C>
  const C* try_context() const {
    return const_cast<Registry*>(this)->try_context<C>();
  }
  /// Must have been set (asserted).
  template <class C>
  C& context() {
    C* c = try_context<C>();
    QUILT_ASSERT(c != nullptr, "Registry::context: value not set");
    return *c;
  }
  template <class C>
  const C& context() const {
    return const_cast<Registry*>(this)->context<C>();
  }
  /// Returns whether a value was removed.
  template <class C>
  bool erase_context() {
    const std::size_t id = detail::type_index<C>();
    if (id >= context_.size() || !context_[id]) return false;
    context_[id].reset();
    return true;
  }

 private:
  struct Slot {
    std::uint32_t generation = 1;
    bool alive = false;
  };

  template <class C>
  Pool<C>& assure() {
    static_assert(std::is_same_v<C, std::remove_cvref_t<C>>, "component types are plain");
    const std::size_t id = detail::type_index<C>();
    if (id >= pools_.size()) pools_.resize(id + 1);
    if (!pools_[id]) pools_[id] = std::make_unique<Pool<C>>();
    return static_cast<Pool<C>&>(*pools_[id]);
  }

  template <class C>
  Pool<C>* pool_if() const {
    const std::size_t id = detail::type_index<C>();
    if (id >= pools_.size()) return nullptr;
    return static_cast<Pool<C>*>(pools_[id].get());
  }

  std::vector<Slot> slots_;                 // by entity index
  std::vector<std::uint32_t> free_list_;    // freed indices, reused LIFO
  std::size_t alive_count_ = 0;
  std::vector<std::unique_ptr<PoolBase>> pools_;  // by detail::type_index; null = unused
  std::vector<std::unique_ptr<detail::ContextSlotBase>> context_;  // by detail::type_index
};

}  // namespace quilt
