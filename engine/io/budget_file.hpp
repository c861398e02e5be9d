// Budget files (.qbudget): what an error budget's search chose (systems/world/budget_search.hpp),
// cached beside the bakes so a scene loads the choice instead of searching again.
//
//   "QUILTBGT" u32 version | u64 key | u32 domain count | u32 n, n × u32 modes | u32 linear
//   modes | u32 Newton iterations | u32 flags (1 cubature, 2 met) | 9 × f64 (target, cubature
//   tolerance, predicted, exact and finest errors, predicted and finest ms, reference and
//   search seconds) | u32 simulations | u64 FNV-1a of everything before it
//
// Untrusted input: the reader checks magic, version, key, the size the counts imply, the
// checksum and every field's range before it returns anything.
#pragma once
#include <cstdint>
#include <string>

#include "quilt/components/budget.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

// 2: the search also tries equal counts (bisection); a choice of an earlier search is searched again.
inline constexpr std::uint32_t kBudgetFormatVersion = 2;

/// The budget file's bytes for `choice`, and the choice back from them (why not, naming
/// `name`, when they are not a budget file of this key). Whether its counts fit the body's
/// partition is the body's build to check (World::create searches again when they do not).
std::string budget_file_bytes(std::uint64_t key, const BudgetReport& choice);
Result<BudgetReport> load_budget_file_bytes(const std::string& bytes, std::uint64_t key, const std::string& name);

}  // namespace quilt
