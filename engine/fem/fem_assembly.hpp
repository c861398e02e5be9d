// Full-mesh assembly of elastic energy, forces and stiffness (DESIGN §2 conventions).
//
// FemAssembly is built once per (mesh, material) and is immutable: per-tet rest data, the order
// the tets are assembled in, and the 3n × 3n sparsity pattern with, per tet, where each of its
// 16 3×3 blocks lives. The tets are sorted along a Morton curve of their centroids and cut into
// up to kMaxRanges contiguous ranges; a range's tets that share no vertex with another range
// are assembled first, the ranges in parallel and each in order, so a vertex's columns of K stay
// in cache across its tets; the rest are coloured (no two tets of a colour share a vertex) and
// assembled colour by colour. No write conflicts, and a fixed order: forces and stiffness are
// bit-identical run to run at any thread count.
#pragma once
#include <memory>
#include <vector>

#include "quilt/components/material.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"

namespace quilt {

struct FemAssembly {
  Material material;
  std::vector<std::array<int, 4>> tets;
  std::vector<TetRest> rest;             ///< per tet
  static constexpr int kMaxRanges = 64;
  std::vector<std::vector<int>> ranges;  ///< per range, its tets no other range's tets touch
  std::vector<std::vector<int>> colours; ///< the other tets per colour; no two share a vertex
  SparseMat pattern;                     ///< 3n × 3n, full (both triangles), values zero
  /// Per tet, 16 entries (a*4+b): offset of row 3·v_b inside column 3·v_a's nonzeros.
  std::vector<std::array<int, 16>> block_offset;
  int vertex_count = 0;
  VecX rest_x;                           ///< (3n) rest positions, m
};

std::shared_ptr<const FemAssembly> make_fem_assembly(const TetMesh& mesh,
                                                     const Material& material);

/// Lumped vertex masses (n): each tet gives ρ·W/4 to each of its vertices, kg.
VecX compute_lumped_masses(const TetMesh& mesh, double density);

/// Gather the 12 element coordinates of tet t from a 3n vector.
inline Vec12 gather_element(const std::array<int, 4>& t, const VecX& x) {
  Vec12 xe;
  for (int a = 0; a < 4; ++a) xe.segment<3>(3 * a) = x.segment<3>(3 * t[a]);
  return xe;
}

struct AssemblyStats {
  int clamped_elements = 0;  ///< elements whose invertibility clamp or projection was active
  int inverted_elements = 0; ///< det F <= 0
  /// Elastic energy of the evaluated elements, J. Summed by an OpenMP reduction, so its last
  /// bits may depend on the thread count: diagnostics only (forces and stiffness are exact
  /// sums in a fixed order).
  double energy = 0.0;
};

/// Total elastic energy at positions x (3n), J.
double compute_elastic_energy(const FemAssembly& fem, const VecX& x);

/// force (3n) = -dΨ/dx, N. Overwrites `force`.
AssemblyStats compute_elastic_forces(const FemAssembly& fem, const VecX& x, VecX& force);

/// Forces and stiffness K = -df/dx (PSD-projected per element when project_psd).
/// `stiffness` must be a copy of fem.pattern (same structure); its values are overwritten.
AssemblyStats compute_forces_and_stiffness(const FemAssembly& fem, const VecX& x, VecX& force,
                                           SparseMat& stiffness, bool project_psd);

}  // namespace quilt
