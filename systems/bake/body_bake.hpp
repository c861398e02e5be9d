// The offline bake of one body: partition, then per-domain bases through the bake cache,
// then sandwich terms (cheap, recomputed from the bases).
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "quilt/components/basis.hpp"
#include "quilt/components/material.hpp"
#include "quilt/components/partition.hpp"
#include "systems/bake/basis_construction.hpp"

namespace quilt {

struct BodyBakeSettings {
  PartitionSettings partition;
  BasisSettings basis;
  std::string cache_path;   ///< empty: no cache
  /// The cache file's bytes when the game holds them in memory (CreateOptions::bakes): read
  /// instead of cache_path, which is then neither read nor written. Null: the file system.
  const std::string* cache_bytes = nullptr;
  bool force = false;       ///< rebuild even when the cache is valid
  /// Vertices held fixed in the modal analysis in addition to the pins, without anchoring
  /// their domain (attachments: their domain keeps its rigid motion). Empty: none.
  std::vector<char> basis_fixed;
};

struct BodyBake {
  std::shared_ptr<const PartitionData> partition;
  std::vector<DomainBasis> domains;
  bool from_cache = false;
  std::string cache_note;          ///< why the cache was (not) used, for messages
  double partition_seconds = 0.0;
  double basis_seconds = 0.0;      ///< build or load
  std::uint64_t key = 0;
};

/// Content hash of everything the bases depend on.
std::uint64_t compute_bake_key(const TetMesh& mesh, const Material& material,
                               const std::vector<char>& pinned, const PartitionData& partition,
                               const BasisSettings& basis);

Result<BodyBake> bake_body(const TetMesh& mesh, const Material& material, const VecX& vertex_mass,
                           const std::vector<char>& pinned, const BodyBakeSettings& settings,
                           Warnings& warnings, const BakeProgress& progress = {});

}  // namespace quilt
