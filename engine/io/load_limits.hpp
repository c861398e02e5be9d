// Sizes quilt refuses before allocating anything for them: a hostile or mistyped scene, mesh,
// cache or replay must fail with a message, not with std::bad_alloc or an overflowed index.
// The defaults admit ~80× the paper's largest body (240K tets); raise them for bigger ones.
#pragma once
#include <cstdint>
#include <cstdio>
#include <string>

namespace quilt {

struct LoadLimits {
  std::int64_t max_vertices = 20'000'000;
  std::int64_t max_tets = 20'000'000;
  /// Deepest array/inline-table nesting in a TOML scene or --set value (toml11 parses
  /// recursively: a 10,000-deep array overflowed the stack).
  int max_toml_nesting = 64;
  /// toml11 copies a value's whole source line for each value on it, so one long line of many
  /// values parses in quadratic time (50,000 one-line array elements: 27 s).
  int max_toml_line = 4096;
  std::int64_t max_scene_bytes = 1 << 20;
};

/// Tets (6 per cell) and vertices of a generated nx × ny × nz box against the limits, in
/// floating point so absurd counts cannot overflow. Empty when it fits, else the reason.
inline std::string box_cells_too_large(double nx, double ny, double nz, const LoadLimits& limits) {
  const double tets = 6.0 * nx * ny * nz;
  const double vertices = (nx + 1.0) * (ny + 1.0) * (nz + 1.0);
  char buf[160] = "";
  if (tets > static_cast<double>(limits.max_tets))
    std::snprintf(buf, sizeof buf, "would make %.3g tets, more than the limit of %lld (LoadLimits::max_tets)",
                  tets, static_cast<long long>(limits.max_tets));
  else if (vertices > static_cast<double>(limits.max_vertices))
    std::snprintf(buf, sizeof buf, "would make %.3g vertices, more than the limit of %lld (LoadLimits::max_vertices)",
                  vertices, static_cast<long long>(limits.max_vertices));
  return buf;
}

}  // namespace quilt
