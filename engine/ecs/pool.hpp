// Pool<C>: a sparse set holding every component of one type (the EnTT storage design).
// PoolBase is its type-erased face, so the registry can strip an entity from all pools.
#pragma once
#include <cstddef>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <utility>
#include <vector>

#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

// Layout:
//
//   sparse_  [entity.index] ──► dense slot (kNoSlot when absent)
//   owners_  [slot] = Entity          (same order as components_)
//   components_ [slot] = C            (packed: iteration is a linear walk)
//
// Removal moves the last element into the hole (swap-and-pop), so it is O(1) and keeps the
// dense arrays packed, at the price of reordering: dense order is insertion order only until
// the first removal. It is still deterministic: the same sequence of operations always gives
// the same order, which is what views and replays rely on.
//
// Membership checks compare the stored owner's full handle, so a stale handle whose index was
// recycled is "not contained" even though sparse_ has a slot for that index.

/// Type-erased interface over Pool<C> (what the registry needs without knowing C).
class PoolBase {
 public:
  virtual ~PoolBase() = default;
  /// Removes e's component if present; returns whether one was removed.
  virtual bool remove(Entity e) = 0;
  virtual bool contains(Entity e) const = 0;
  virtual std::size_t size() const = 0;
  /// Owners in dense order.
  virtual const std::vector<Entity>& owners() const = 0;
  virtual void clear() = 0;
};

namespace detail {

/// Builds a C from args: constructor call when one matches, else aggregate braces, so plain
/// component structs can be emplaced field by field (`emplace<Pin>(e, 3, 1.0)`).
template <class C, class... Args>
C make_component(Args&&... args) {
  if constexpr (std::is_constructible_v<C, Args&&...>) {
    return C(std::forward<Args>(args)...);
  } else {
    return C{std::forward<Args>(args)...};
  }
}

}  // namespace detail

/// Dense storage of components C keyed by Entity.
/// References returned by emplace/get are invalidated by any later emplace or remove on the
/// same pool (the dense vector may reallocate or move elements). Not thread-safe for writes.
template <class C>
class Pool final : public PoolBase {
  static_assert(!std::is_const_v<C> && !std::is_reference_v<C>, "Pool<C> needs a plain type");

 public:
  using Component = C;

  /// Adds a component to e, or replaces the one it has. e must not be null.
  template <class... Args>
  C& emplace(Entity e, Args&&... args) {
    QUILT_ASSERT(!e.is_null(), "Pool::emplace on a null entity");
    if (const std::uint32_t slot = slot_of(e); slot != kNoSlot) {
      components_[slot] = detail::make_component<C>(std::forward<Args>(args)...);
      return components_[slot];
    }
    if (e.index >= sparse_.size()) sparse_.resize(std::size_t{e.index} + 1, kNoSlot);
    // A slot may still point at a stale owner with the same index (an entity destroyed without
    // the pool being told, e.g. a pool used standalone): drop that one first.
    if (sparse_[e.index] != kNoSlot) remove_slot(sparse_[e.index]);
    sparse_[e.index] = static_cast<std::uint32_t>(components_.size());
    components_.push_back(detail::make_component<C>(std::forward<Args>(args)...));
    owners_.push_back(e);
    return components_.back();
  }

  bool contains(Entity e) const override { return slot_of(e) != kNoSlot; }

  /// e must hold a C (asserted).
  C& get(Entity e) {
    const std::uint32_t slot = slot_of(e);
    QUILT_ASSERT(slot != kNoSlot, "Pool::get: entity has no such component");
    return components_[slot];
  }
  const C& get(Entity e) const { return const_cast<Pool*>(this)->get(e); }

  C* try_get(Entity e) {
    const std::uint32_t slot = slot_of(e);
    return slot == kNoSlot ? nullptr : &components_[slot];
  }
  const C* try_get(Entity e) const { return const_cast<Pool*>(this)->try_get(e); }

  bool remove(Entity e) override {
    const std::uint32_t slot = slot_of(e);
    if (slot == kNoSlot) return false;
    remove_slot(slot);
    return true;
  }

  std::size_t size() const override { return components_.size(); }
  bool empty() const { return components_.empty(); }
  void clear() override {
    sparse_.clear();
    owners_.clear();
    components_.clear();
  }

  const std::vector<Entity>& owners() const override { return owners_; }
  std::vector<C>& components() { return components_; }
  const std::vector<C>& components() const { return components_; }

  /// What iteration yields: the owner and a reference to its component.
  template <class T>
  struct Item {
    Entity entity;
    T& component;
  };

  /// Walks (owners, components) in dense order. Do not emplace/remove while iterating.
  template <class T>
  class Iterator {
   public:
    using OwnerIt = std::vector<Entity>::const_iterator;
    Iterator(OwnerIt owner, T* component) : owner_(owner), component_(component) {}
    Item<T> operator*() const { return {*owner_, *component_}; }
    Iterator& operator++() {
      ++owner_;
      ++component_;
      return *this;
    }
    bool operator==(const Iterator& o) const { return owner_ == o.owner_; }

   private:
    OwnerIt owner_;
    T* component_;
  };

  Iterator<C> begin() { return {owners_.cbegin(), components_.data()}; }
  Iterator<C> end() { return {owners_.cend(), components_.data() + components_.size()}; }
  Iterator<const C> begin() const { return {owners_.cbegin(), components_.data()}; }
  Iterator<const C> end() const {
    return {owners_.cend(), components_.data() + components_.size()};
  }

 private:
  static constexpr std::uint32_t kNoSlot = std::numeric_limits<std::uint32_t>::max();

  std::uint32_t slot_of(Entity e) const {
    if (e.index >= sparse_.size()) return kNoSlot;
    const std::uint32_t slot = sparse_[e.index];
    if (slot == kNoSlot || owners_[slot] != e) return kNoSlot;
    return slot;
  }

  // Swap-and-pop: move the last element into `slot`, then shrink by one.
  void remove_slot(std::uint32_t slot) {
    const std::uint32_t last = static_cast<std::uint32_t>(components_.size() - 1);
    sparse_[owners_[slot].index] = kNoSlot;
    if (slot != last) {
      components_[slot] = std::move(components_[last]);
      owners_[slot] = owners_[last];
      sparse_[owners_[slot].index] = slot;
    }
    components_.pop_back();
    owners_.pop_back();
  }

  std::vector<std::uint32_t> sparse_;
  std::vector<Entity> owners_;
  std::vector<C> components_;
};

}  // namespace quilt
