// Probes: named vertices whose positions are traced (the vertex nearest a scene point).
#pragma once
#include <string>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct Probe {
  std::string name;
  Vec3 point = Vec3::Zero();  ///< requested point, m (rest configuration)
  int vertex = -1;            ///< nearest vertex
};

struct Probes {
  std::vector<Probe> list;
};

}  // namespace quilt
