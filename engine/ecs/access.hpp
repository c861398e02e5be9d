// Access: a registry handle that grants only what a system declared (STYLE §3). A system's
// run() receives Access<Reads<...>, Writes<...>> built from its own `reads` and `writes`, so
// the declarations the scheduler validates are the accesses the code can make: a view, get or
// context of an undeclared type, or a non-const one of a type only read, does not compile.
//
//   using reads = Reads<Body>;  using writes = Writes<StepForces>;
//   StepStatus run(Access<reads, writes> registry, const StepContext& ctx) {
//     registry.view<const Body, StepForces>().each(...);   // Body read, StepForces written
//
// `const C` asks for read access (granted by Reads<C> or Writes<C>), plain `C` for write access
// (Writes<C> only). Helpers take the narrowest Access they need; a wider one converts to it,
// a narrower one does not. The registry's owner (World, bakes, tests) passes Registry&, which
// converts to any Access: it holds every right.
#pragma once
#include <cstddef>
#include <type_traits>
#include <utility>

#include "quilt/engine/ecs/registry.hpp"

namespace quilt {

/// Type-level access declarations: `using reads = Reads<Basis, RigidFrame>;`.
template <class... C>
struct Reads {};
template <class... C>
struct Writes {};

/// In a Reads<> or Writes<> list: every component and context type.
struct AnyComponent {};

namespace detail {

template <class T, class... L>
inline constexpr bool listed = ((std::is_same_v<L, AnyComponent> || std::is_same_v<std::remove_cvref_t<T>, L>) || ...);

}  // namespace detail

/// Proof that its holder may write C: DomainRef and other handles that carry mutable pointers
/// hand them out only against one (see DomainRef::forces_for). Made only by an Access that
/// writes C.
template <class C>
class WriteKey {
 private:
  WriteKey() = default;
  template <class R, class W>
  friend class Access;
};

template <class ReadList, class WriteList>
class Access;

template <class... R, class... W>
class Access<Reads<R...>, Writes<W...>> {
 public:
  using reads = Reads<R...>;
  using writes = Writes<W...>;

  template <class C>
  static constexpr bool can_write = detail::listed<C, W...>;
  template <class C>
  static constexpr bool can_read = can_write<C> || detail::listed<C, R...>;
  /// `const C`: read access; `C`: write access.
  template <class C>
  static constexpr bool allows = std::is_const_v<C> ? can_read<C> : can_write<C>;

  /// The owner's handle: every right.
  Access(Registry& registry) : registry_(&registry) {}  // NOLINT: implicit on purpose

  /// A narrower view of a wider access: every type it reads must be readable here, every type
  /// it writes writable here.
  template <class... R2, class... W2>
    requires((Access<Reads<R2...>, Writes<W2...>>::template can_read<R> && ...) &&
             (Access<Reads<R2...>, Writes<W2...>>::template can_write<W> && ...))
  Access(Access<Reads<R2...>, Writes<W2...>> wider) : registry_(wider.registry_) {}  // NOLINT

  template <class... C>
    requires(allows<C> && ...)
  View<C...> view() const {
    return registry_->template view<C...>();
  }
  /// Excluded types are read (their presence is tested).
  template <class... C, class... X>
    requires((allows<C> && ...) && (can_read<X> && ...))
  View<C...> view(Exclude<X...> ex) const {
    return registry_->template view<C...>(ex);
  }

  template <class C>
    requires allows<C>
  C& get(Entity e) const {
    return registry_->template get<std::remove_const_t<C>>(e);
  }
  template <class C>
    requires allows<C>
  C* try_get(Entity e) const {
    return registry_->template try_get<std::remove_const_t<C>>(e);
  }
  template <class C>
    requires can_read<C>
  bool has(Entity e) const {
    return registry_->template has<std::remove_const_t<C>>(e);
  }
  template <class C, class... Args>
    requires can_write<C>
  C& emplace(Entity e, Args&&... args) const {
    return registry_->template emplace<C>(e, std::forward<Args>(args)...);
  }
  template <class C>
    requires can_write<C>
  bool remove(Entity e) const {
    return registry_->template remove<C>(e);
  }

  template <class C>
    requires allows<C>
  C& context() const {
    return registry_->template context<std::remove_const_t<C>>();
  }
  template <class C>
    requires allows<C>
  C* try_context() const {
    return registry_->template try_context<std::remove_const_t<C>>();
  }

  bool alive(Entity e) const { return registry_->alive(e); }

  template <class C>
    requires can_write<C>
  WriteKey<std::remove_const_t<C>> key() const {
    return {};
  }

 private:
  template <class R2, class W2>
  friend class Access;
  Registry* registry_;
};

/// Every right: what the registry's owner holds.
using FullAccess = Access<Reads<>, Writes<AnyComponent>>;

}  // namespace quilt
