// Domain and Coupling: one entity per domain and per interface of a baked body. The bulk data
// (vertex sets, elements, masses) lives in the body's shared PartitionData; these components
// name the owner and the index, and the domain entity carries its Basis and SandwichTerms.
#pragma once
#include "quilt/engine/ecs/entity.hpp"

namespace quilt {

struct Domain {
  Entity body;     ///< owning body entity (has Partition)
  int index = 0;   ///< into PartitionData::domains
};

struct Coupling {
  Entity body;     ///< owning body entity (has Partition)
  int index = 0;   ///< into PartitionData::interfaces
};

}  // namespace quilt
