// System: one step stage with declared component access (STYLE §3), and SystemAdapter, which
// turns a plain struct with `name`, `reads`, `writes` and `run` into a System.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include "quilt/engine/ecs/access.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/step_status.hpp"

namespace quilt {

/// What every system sees of the current step.
struct StepContext {
  double h = 0;                ///< step size [s]
  std::int64_t step_index = 0; ///< 0-based index of the step being taken
  double time = 0;             ///< simulated time at the start of the step [s]
};

/// A component type as the scheduler sees it: its process-local id (detail::type_index) and
/// its readable name (Registry::component_name) for messages and tables.
struct ComponentId {
  std::size_t id;
  std::string_view name;

  /// Identity is the type id; the name is only for people.
  friend bool operator==(const ComponentId& a, const ComponentId& b) { return a.id == b.id; }

  template <class C>
  static ComponentId of() {
    return {detail::type_index<C>(), Registry::component_name<C>()};
  }
};

/// ComponentIds of every type in a Reads<...> / Writes<...> list, in declaration order.
template <class... C>
std::vector<ComponentId> component_ids(Reads<C...>) {
  return {ComponentId::of<C>()...};
}
template <class... C>
std::vector<ComponentId> component_ids(Writes<C...>) {
  return {ComponentId::of<C>()...};
}

/// A step stage. Implementations are run sequentially by the Scheduler; any parallelism is
/// inside run(). reads()/writes() are what validate() and the schedule table use.
class System {
 public:
  virtual ~System() = default;
  virtual std::string_view name() const = 0;
  virtual std::vector<ComponentId> reads() const = 0;
  virtual std::vector<ComponentId> writes() const = 0;
  virtual StepStatus run(Registry& registry, const StepContext& ctx) = 0;
  /// The column of the paper's Table 3 this system's time belongs to ("domain dynamics",
  /// "coupling", "factorization", "reconstruction"; anything else is "other").
  virtual std::string_view stage() const { return "other"; }
};

namespace detail {
template <class S>
auto reads_of() {
  if constexpr (requires { typename S::reads; }) {
    return typename S::reads{};
  } else {
    return Reads<>{};
  }
}
template <class S>
auto writes_of() {
  if constexpr (requires { typename S::writes; }) {
    return typename S::writes{};
  } else {
    return Writes<>{};
  }
}
}  // namespace detail

/// The registry as system S may see it: what it declares, nothing more.
template <class S>
using SystemAccess = Access<decltype(detail::reads_of<S>()), decltype(detail::writes_of<S>())>;

/// Wraps a plain struct S:
///
///   struct ExternalForces {
///     static constexpr std::string_view name = "external_forces";
///     using reads  = Reads<RigidFrame>;
///     using writes = Writes<StepForces>;
///     StepStatus run(Access<reads, writes> registry, const StepContext&);  // or void run(...)
///   };
///
/// run() receives only the declared components (engine/ecs/access.hpp), so the declarations the
/// scheduler validates are the accesses the system can make. A missing `reads` or `writes`
/// alias means "none"; an optional `static constexpr std::string_view stage` names its Table 3
/// column. The adapter owns its S.
template <class S>
class SystemAdapter final : public System {
 public:
  template <class... Args>
  explicit SystemAdapter(Args&&... args) : s_(std::forward<Args>(args)...) {}

  std::string_view name() const override { return S::name; }

  std::string_view stage() const override {
    if constexpr (requires { S::stage; }) {
      return S::stage;
    } else {
      return "other";
    }
  }

  // The same lists run() is given access to (SystemAccess<S>).
  std::vector<ComponentId> reads() const override { return component_ids(detail::reads_of<S>()); }
  std::vector<ComponentId> writes() const override { return component_ids(detail::writes_of<S>()); }

  StepStatus run(Registry& registry, const StepContext& ctx) override {
    const SystemAccess<S> access(registry);
    if constexpr (std::is_void_v<decltype(s_.run(access, ctx))>) {
      s_.run(access, ctx);
      return {};
    } else {
      return s_.run(access, ctx);
    }
  }

  S& get() { return s_; }
  const S& get() const { return s_; }

 private:
  S s_;
};

}  // namespace quilt
