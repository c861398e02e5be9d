// The offline bake of one body: partition, then per-domain bases through the bake cache,
// then sandwich terms (cheap, recomputed from the bases).
#pragma once
#include <cstdint>
#include <map>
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
  std::string cache_path;   ///< empty: no cache (unless cache_dir names one)
  /// The cache file's bytes when the game holds them in memory (CreateOptions::bakes): read
  /// instead of cache_path, which is then neither read nor written. Null: the file system.
  const std::string* cache_bytes = nullptr;
  /// Caches found by what they hold: with cache_path empty, the cache is
  /// `cache_dir/<cache_stem>.<key>.qbake` (bake_file_name), looked up first in `memory` by
  /// that name. A copy of the scene, or a variant changing only what the bases do not depend
  /// on, then reuses the bake; one that changes the mesh, pins, material, partition or basis
  /// gets a file of its own.
  std::string cache_dir;
  std::string cache_stem;
  const std::map<std::string, std::string>* memory = nullptr;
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
  std::string cache_name;          ///< the file name the bake was looked up by (empty: none)
};

/// "<stem>.<16 hex digits of key>" + extension: a cache file's name from its content key.
std::string bake_file_name(const std::string& stem, std::uint64_t key, const std::string& extension);

/// Content hash of everything the bases depend on.
std::uint64_t compute_bake_key(const TetMesh& mesh, const Material& material,
                               const std::vector<char>& pinned, const PartitionData& partition,
                               const BasisSettings& basis);

Result<BodyBake> bake_body(const TetMesh& mesh, const Material& material, const VecX& vertex_mass,
                           const std::vector<char>& pinned, const BodyBakeSettings& settings,
                           Warnings& warnings, const BakeProgress& progress = {});

}  // namespace quilt
