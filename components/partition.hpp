// Partition: a body's vertices split into domains (paper §4.1, DESIGN §2 "Partition").
// A tet whose four vertices share a domain is that domain's element; any other tet is a
// coupling element (it may touch two or more domains). Baked once, immutable, shared.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct DomainInfo {
  std::vector<int> vertices;   ///< global vertex ids, ascending
  std::vector<int> elements;   ///< own tets (all four vertices in this domain), ascending
  double mass = 0.0;           ///< Σ m_k, kg
  Vec3 rest_com = Vec3::Zero();       ///< c̄_i, m
  Mat3 rest_inertia = Mat3::Zero();   ///< J_i = Σ m_k (|X̂_k|² I − X̂_k X̂_kᵀ) about c̄_i, kg m²
  bool anchored = false;       ///< holds a pinned vertex, or is full-space: no rigid unknowns
  /// Simulated in full space (paper §7, interface domains): its vertices' world velocities
  /// are unknowns of the unified solve. Kept in the domain layout as an anchored domain
  /// (frame fixed at rest, R = I) whose basis is the complete mass-scaled identity
  /// U = M^(-1/2) over its free vertices, so q = M^(1/2) u and q̇ = M^(1/2) u̇ — the same
  /// rows, coupling and solve as any domain, with no rigid motion of its own.
  bool full_space = false;
  int pieces = 1;              ///< connected pieces (via own elements); > 1 is warned about
};

/// The coupling elements shared by one pair of neighbouring domains (a < b). A coupling tet
/// touching three domains appears in each of its three pairs.
struct InterfaceInfo {
  int a = 0, b = 0;
  std::vector<int> elements;   ///< coupling tets touching both a and b, ascending
};

struct PartitionData {
  std::vector<int> domain_of_vertex;  ///< (n) domain id of each vertex
  std::vector<int> local_index;       ///< (n) index of the vertex inside its domain
  std::vector<DomainInfo> domains;
  std::vector<int> coupling_elements; ///< tets spanning ≥ 2 domains, ascending
  std::vector<InterfaceInfo> interfaces;  ///< sorted by (a, b)

  int domain_count() const { return static_cast<int>(domains.size()); }
};

enum class PartitionMethod {
  Single,  ///< one domain holding every vertex (method "subspace", or no [body.domains])
  Metis,   ///< METIS k-way on the vertex adjacency graph
  Planes,  ///< cells cut by planes n·x = d: a vertex's domain is its sign pattern
  Boxes,   ///< first box containing the vertex; the rest form one more domain
  Labels,  ///< one integer label per vertex from a file
};

struct PartitionSettings {
  PartitionMethod method = PartitionMethod::Single;
  int count = 1;                       ///< Metis: number of domains k
  int seed = 1;                        ///< Metis: random seed (same seed, same partition)
  std::vector<Eigen::Vector4d> planes; ///< Planes: (nx, ny, nz, d), points with n·x > d on the + side
  std::vector<std::pair<Vec3, Vec3>> boxes;  ///< Boxes: (min, max) corners, m
  std::string labels_path;             ///< Labels: text file, one integer per vertex (any ids; renumbered densely in order of first appearance)
  std::vector<int> label_values;       ///< Labels without a file: one label per vertex, in memory
  /// Full-space domains (paper §7): the vertices inside any of these boxes (rest positions
  /// after [body.initial], m) leave the method's partition and form full-space domains, one
  /// per connected region.                                         [[body.full_space]] box
  std::vector<std::pair<Vec3, Vec3>> full_space_boxes;
  /// Also every coupling layer of the method's partition (the vertices of its coupling
  /// tets), grown by `full_space_rings` rings of tets.   [body.domains] full_space_interfaces
  bool full_space_interfaces = false;
  int full_space_rings = 0;                                   ///< [body.domains] full_space_rings

  bool has_full_space() const { return !full_space_boxes.empty() || full_space_interfaces; }
};

/// How a body's bake went (for `quilt bake` and messages).
struct BakeReport {
  bool from_cache = false;
  std::string cache_note;
  double partition_seconds = 0.0;
  double basis_seconds = 0.0;
  /// Cache file names, "<body>.<content key>.qbake" / ".qcub" (the keys of
  /// CreateOptions::bakes); empty when the body has none. `directory`: the scene's bake
  /// folder, where those not given in memory are read and written.
  std::string bases_file, cubature_file, directory;
  std::uint64_t bases_key = 0;  ///< the content key inside the .qbake
};

/// Component on a body entity.
struct Partition {
  std::shared_ptr<const PartitionData> data;
};

}  // namespace quilt
