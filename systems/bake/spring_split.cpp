#include "systems/bake/spring_split.hpp"

#include <algorithm>
#include <map>

namespace quilt {

SpringSplit make_spring_split(const TetMesh& mesh, const std::vector<int>& domain_of_vertex) {
  const int n = mesh.vertex_count();
  const int d = n == 0 ? 0 : *std::max_element(domain_of_vertex.begin(), domain_of_vertex.end()) + 1;
  // Element owner: the domain holding most of its vertices, lowest id on a tie.
  std::vector<int> owner(mesh.tet_count());
  for (int t = 0; t < mesh.tet_count(); ++t) {
    std::map<int, int> count;
    for (int v : mesh.tets[t]) ++count[domain_of_vertex[v]];
    int best = -1, best_count = 0;
    for (const auto& [dom, c] : count)
      if (c > best_count) best = dom, best_count = c;
    owner[t] = best;
  }
  // Copies: domain by domain, vertices ascending (its own vertices and those its elements use).
  std::vector<std::vector<char>> used(d, std::vector<char>(n, 0));
  for (int t = 0; t < mesh.tet_count(); ++t)
    for (int v : mesh.tets[t]) used[owner[t]][v] = 1;
  SpringSplit out;
  std::vector<std::vector<int>> copy_of(d, std::vector<int>(n, -1));
  std::vector<int> xs;
  for (int dom = 0; dom < d; ++dom)
    for (int v = 0; v < n; ++v)
      if (used[dom][v]) {
        copy_of[dom][v] = static_cast<int>(out.body_vertex.size());
        out.body_vertex.push_back(v);
        out.label.push_back(dom);
      }
  const int m = static_cast<int>(out.body_vertex.size());
  out.mesh.source = mesh.source;
  out.mesh.rest_positions.resize(3, m);
  for (int k = 0; k < m; ++k) out.mesh.rest_positions.col(k) = mesh.rest_positions.col(out.body_vertex[k]);
  out.mesh.tets.resize(mesh.tets.size());
  for (int t = 0; t < mesh.tet_count(); ++t)
    for (int a = 0; a < 4; ++a) out.mesh.tets[t][a] = copy_of[owner[t]][mesh.tets[t][a]];
  // A vertex is represented by its owner domain's copy, or (if its owner uses it in no element)
  // by the copy in the lowest domain that does.
  out.primary.assign(n, -1);
  for (int v = 0; v < n; ++v) {
    out.primary[v] = copy_of[domain_of_vertex[v]][v];
    std::vector<int> copies;
    for (int dom = 0; dom < d; ++dom)
      if (copy_of[dom][v] >= 0) copies.push_back(copy_of[dom][v]);
    if (out.primary[v] < 0 && !copies.empty()) out.primary[v] = copies.front();
    for (std::size_t i = 0; i < copies.size(); ++i)
      for (std::size_t j = i + 1; j < copies.size(); ++j) out.springs.push_back({copies[i], copies[j]});
  }
  return out;
}

}  // namespace quilt
