// BudgetReport: what a body's [body.budget] chose and what it predicts (systems/world/
// budget_search.hpp). Plain data on the body entity; `quilt bake` prints it.
#pragma once
#include <string>
#include <vector>

namespace quilt {

struct BudgetReport {
  double target = 0.0;             ///< [body.budget] error
  int domain_count = 0;            ///< METIS domains chosen among candidates (0: the body's partition)
  std::vector<int> modes;          ///< per domain (0: rigid)
  int linear_modes = 0;            ///< the pool every count is a leading subset of
  int newton_iterations = 1;
  double cubature_tolerance = 0.0; ///< the rules' training tolerance (the scene's when exact)
  bool cubature = false;           ///< the body evaluates forces by cubature
  /// On the budget protocol against full space: the chosen model, the same with exact forces,
  /// and max_modes everywhere with exact forces (the floor of the search).
  double predicted_error = 0.0, exact_error = 0.0, finest_error = 0.0;
  double predicted_ms = 0.0;       ///< median ms/step of the chosen model (the machine that searched)
  double finest_ms = 0.0;          ///< the same for max_modes everywhere, exact forces
  double reference_seconds = 0.0;  ///< the full-space run
  double search_seconds = 0.0;     ///< all of it, the reference included
  int simulations = 0;             ///< reduced runs of the search
  bool met = false;                ///< predicted_error ≤ target
  bool from_cache = false;
  std::string file;                ///< "<body>.<key>.qbudget"
  /// Why the rules failed, when every tolerance's did (the choice then keeps exact forces;
  /// only from a search, not stored).
  std::string rules_failure;
};

}  // namespace quilt
