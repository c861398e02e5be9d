#include "quilt/engine/fem/boundary_faces.hpp"

#include <algorithm>
#include <cstdint>
#include <unordered_map>

namespace quilt {

namespace {

// Sorted vertex triple packed into one key (21 bits each: up to 2M vertices; larger meshes
// fall back to a map keyed on the triple itself).
std::uint64_t pack(std::array<int, 3> f) {
  std::sort(f.begin(), f.end());
  return (static_cast<std::uint64_t>(f[0]) << 42) | (static_cast<std::uint64_t>(f[1]) << 21) |
         static_cast<std::uint64_t>(f[2]);
}

struct TripleHash {
  std::size_t operator()(const std::array<int, 3>& f) const {
    std::uint64_t h = 1469598103934665603ull;
    for (int v : f) h = (h ^ static_cast<std::uint64_t>(static_cast<std::uint32_t>(v))) * 1099511628211ull;
    return static_cast<std::size_t>(h);
  }
};

// The four faces of a positively oriented tet (a,b,c,d), each wound so that its normal points
// away from the opposite vertex.
std::array<std::array<int, 3>, 4> tet_faces(const std::array<int, 4>& t) {
  return {{{t[0], t[2], t[1]}, {t[0], t[1], t[3]}, {t[1], t[2], t[3]}, {t[0], t[3], t[2]}}};
}

template <class Key, class Map, class KeyFn>
std::vector<std::array<int, 3>> collect(const TetMesh& mesh, Map& count, KeyFn key, std::vector<int>* owner) {
  count.reserve(mesh.tets.size() * 4);
  for (const auto& t : mesh.tets)
    for (const auto& f : tet_faces(t)) ++count[key(f)];
  std::vector<std::array<int, 3>> out;
  if (owner) owner->clear();
  for (std::size_t e = 0; e < mesh.tets.size(); ++e)
    for (const auto& f : tet_faces(mesh.tets[e]))
      if (count[key(f)] == 1) {
        out.push_back(f);
        if (owner) owner->push_back(static_cast<int>(e));
      }
  return out;
}

}  // namespace

std::vector<std::array<int, 3>> compute_boundary_faces(const TetMesh& mesh, std::vector<int>* owner_tet) {
  if (mesh.vertex_count() < (1 << 21)) {
    std::unordered_map<std::uint64_t, int> count;
    return collect<std::uint64_t>(mesh, count, [](const std::array<int, 3>& f) { return pack(f); }, owner_tet);
  }
  std::unordered_map<std::array<int, 3>, int, TripleHash> count;
  return collect<std::array<int, 3>>(mesh, count, [](std::array<int, 3> f) {
    std::sort(f.begin(), f.end());
    return f;
  }, owner_tet);
}

}  // namespace quilt
