// Registry's non-template parts: entity slots, the free list, and type-name cleaning.
#include "quilt/engine/ecs/registry.hpp"

#include <limits>

namespace quilt {

Entity Registry::create() {
  std::uint32_t index;
  if (!free_list_.empty()) {
    index = free_list_.back();
    free_list_.pop_back();
  } else {
    QUILT_ASSERT(slots_.size() < std::numeric_limits<std::uint32_t>::max(),
                 "Registry::create: entity indices exhausted");
    index = static_cast<std::uint32_t>(slots_.size());
    slots_.push_back(Slot{});
  }
  Slot& slot = slots_[index];
  slot.alive = true;
  ++alive_count_;
  return Entity{index, slot.generation};
}

bool Registry::destroy(Entity e) {
  if (!alive(e)) return false;
  for (const auto& pool : pools_) {
    if (pool) pool->remove(e);
  }
  Slot& slot = slots_[e.index];
  slot.alive = false;
  --alive_count_;
  // Retire an index whose generation would wrap to 0 (null) instead of recycling it: a 32-bit
  // generation then never repeats, so no stale handle can ever come back to life.
  if (slot.generation == std::numeric_limits<std::uint32_t>::max()) return true;
  ++slot.generation;
  free_list_.push_back(e.index);
  return true;
}

bool Registry::alive(Entity e) const {
  if (e.is_null() || e.index >= slots_.size()) return false;
  const Slot& slot = slots_[e.index];
  return slot.alive && slot.generation == e.generation;
}

namespace detail {

namespace {

constexpr std::string_view kGccAnonymous = "{anonymous}::";
constexpr std::string_view kClangAnonymous = "(anonymous namespace)::";

bool is_ident_char(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
}

// Length of one qualifier segment "name::" (or an anonymous-namespace marker) at s[i], else 0.
std::size_t segment_length(std::string_view s, std::size_t i) {
  for (std::string_view marker : {kGccAnonymous, kClangAnonymous}) {
    if (s.substr(i).starts_with(marker)) return marker.size();
  }
  std::size_t j = i;
  while (j < s.size() && is_ident_char(s[j])) ++j;
  if (j == i || s.substr(j, 2) != "::") return 0;
  return j + 2 - i;
}

}  // namespace

std::string clean_type_name(std::string_view pretty, std::string_view param) {
  // GCC: "... [with T = quilt::Foo; std::string_view = ...]"; Clang: "... [T = quilt::Foo]".
  const std::string key = std::string(param) + " = ";
  std::size_t begin;
  if (const std::size_t p = pretty.find("[with " + key); p != std::string_view::npos) {
    begin = p + 6 + key.size();
  } else if (const std::size_t q = pretty.find("[" + key); q != std::string_view::npos) {
    begin = q + 1 + key.size();
  } else {
    return std::string(pretty);  // unknown compiler format: unreadable but not wrong
  }
  // The type ends at the first ';' or ']' outside brackets (template args may hold either).
  std::size_t end = begin;
  int depth = 0;
  for (; end < pretty.size(); ++end) {
    const char c = pretty[end];
    if (c == '<' || c == '(' || c == '[' || c == '{') {
      ++depth;
    } else if (depth > 0 && (c == '>' || c == ')' || c == ']' || c == '}')) {
      --depth;
    } else if (depth == 0 && (c == ';' || c == ']')) {
      break;
    }
  }
  const std::string_view type = pretty.substr(begin, end - begin);

  // Drop qualifier chains that start at quilt:: or an anonymous namespace, at any nesting.
  std::string out;
  out.reserve(type.size());
  for (std::size_t i = 0; i < type.size();) {
    const bool word_start = i == 0 || (!is_ident_char(type[i - 1]) && type[i - 1] != ':');
    const std::string_view rest = type.substr(i);
    const bool starts_chain = word_start && (rest.starts_with("quilt::") ||
                                             rest.starts_with(kGccAnonymous) ||
                                             rest.starts_with(kClangAnonymous));
    if (starts_chain) {
      while (const std::size_t n = segment_length(type, i)) i += n;
      continue;
    }
    out += type[i++];
  }
  return out;
}

}  // namespace detail

}  // namespace quilt
