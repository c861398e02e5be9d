#include "systems/bake/body_bake.hpp"

#include <chrono>
#include <cstdio>
#include <filesystem>

#include "quilt/engine/io/bake_cache.hpp"
#include "quilt/engine/util/hash.hpp"
#include "systems/bake/basis_construction.hpp"
#include "systems/bake/partition.hpp"

namespace quilt {

std::uint64_t compute_bake_key(const TetMesh& mesh, const Material& material,
                               const std::vector<char>& pinned, const PartitionData& partition,
                               const BasisSettings& basis) {
  Hasher h;
  h.value(kBakeFormatVersion);
  h.matrix(mesh.rest_positions).vector(mesh.tets);
  h.value(static_cast<int>(material.model)).value(material.youngs_modulus);
  h.value(material.poisson_ratio).value(material.density);
  h.vector(pinned).vector(partition.domain_of_vertex);
  // Which domains are full-space (a box partition can give the same labels without them);
  // hashed only when there are some, so the keys of every other bake stay as they were.
  std::vector<int> full_space;
  for (int d = 0; d < partition.domain_count(); ++d)
    if (partition.domains[d].full_space) full_space.push_back(d);
  if (!full_space.empty()) h.string("full_space").vector(full_space);
  h.value(static_cast<int>(basis.method)).value(static_cast<int>(basis.region));
  h.value(basis.modes).value(basis.linear_modes).vector(basis.domain_modes);
  if (spin_modes_apply(basis, pinned)) h.string("spin_modes");  // only where it acts: other keys stay
  return h.digest();
}

std::string bake_file_name(const std::string& stem, std::uint64_t key, const std::string& extension) {
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(key));
  return stem + "." + hex + extension;
}

Result<BodyBake> bake_body(const TetMesh& mesh, const Material& material, const VecX& vertex_mass,
                           const std::vector<char>& pinned, const BodyBakeSettings& settings,
                           Warnings& warnings, const BakeProgress& progress) {
  using clock = std::chrono::steady_clock;
  BodyBake out;
  auto t0 = clock::now();
  auto part = compute_partition(mesh, vertex_mass, pinned, settings.partition, warnings);
  if (!part.ok()) return part.error();
  out.partition = std::make_shared<const PartitionData>(std::move(part.value()));
  out.partition_seconds = std::chrono::duration<double>(clock::now() - t0).count();
  // The bases see the attached vertices as fixed (a clamp-like attachment then bends like a
  // clamp); the partition's anchoring sees only the pins.
  std::vector<char> fixed = pinned;
  if (!settings.basis_fixed.empty())
    for (std::size_t v = 0; v < fixed.size(); ++v) fixed[v] = fixed[v] || settings.basis_fixed[v];
  out.key = compute_bake_key(mesh, material, fixed, *out.partition, settings.basis);
  BodyBakeSettings found = settings;  // cache_path / cache_bytes once the name is known
  if (found.cache_path.empty() && !found.cache_bytes && !found.cache_stem.empty()) {
    out.cache_name = bake_file_name(found.cache_stem, out.key, ".qbake");
    if (found.memory)
      if (auto it = found.memory->find(out.cache_name); it != found.memory->end()) {
        found.cache_bytes = &it->second;
        found.cache_path = out.cache_name;
      }
    if (!found.cache_bytes && !found.cache_dir.empty())
      found.cache_path = (std::filesystem::path(found.cache_dir) / out.cache_name).string();
  } else if (!found.cache_path.empty()) {
    out.cache_name = std::filesystem::path(found.cache_path).filename().string();
  }

  t0 = clock::now();
  // A cached bake must fit this partition domain by domain (the key covers it, but the file
  // is untrusted input); one that does not is rebuilt, never refused.
  auto fits_partition = [&](const std::vector<BasisData>& b) -> std::string {
    if (static_cast<int>(b.size()) != out.partition->domain_count())
      return "the bake has " + std::to_string(b.size()) + " domains, the partition " +
             std::to_string(out.partition->domain_count());
    for (int d = 0; d < out.partition->domain_count(); ++d)
      if (b[d].U.rows() != 3 * static_cast<Eigen::Index>(out.partition->domains[d].vertices.size()))
        return "domain " + std::to_string(d) + "'s basis has " + std::to_string(b[d].U.rows()) +
               " rows for " + std::to_string(out.partition->domains[d].vertices.size()) + " vertices";
    return {};
  };
  std::vector<BasisData> bases;
  if (found.cache_bytes && !settings.force) {
    auto cached = load_bake_cache_bytes(*found.cache_bytes, out.key, found.cache_path);
    const std::string misfit = cached.ok() ? fits_partition(cached.value()) : std::string();
    if (cached.ok() && misfit.empty()) {
      bases = std::move(cached.value());
      out.from_cache = true;
      out.cache_note = "loaded " + found.cache_path + " from memory";
    } else {
      out.cache_note = (cached.ok() ? "the bake in memory does not match the partition (" + misfit + ")"
                                    : cached.error().to_string()) + "; rebuilding";
    }
  } else if (!found.cache_path.empty() && !settings.force) {
    auto cached = load_bake_cache(found.cache_path, out.key);
    const std::string misfit = cached.ok() ? fits_partition(cached.value()) : std::string();
    if (cached.ok() && misfit.empty()) {
      bases = std::move(cached.value());
      out.from_cache = true;
      out.cache_note = "loaded " + found.cache_path;
    } else if (cached.ok()) {
      out.cache_note = found.cache_path + ": the bake does not match the partition (" + misfit + "); rebuilding";
    } else if (std::filesystem::exists(found.cache_path)) {
      out.cache_note = cached.error().to_string() + "; rebuilding";
    }
  }
  if (!out.from_cache) {
    auto built = build_domain_bases(mesh, material, vertex_mass, fixed, *out.partition,
                                    settings.basis, warnings, progress);
    if (!built.ok()) return built.error();
    out.domains = std::move(built.value());
    if (!found.cache_path.empty() && !found.cache_bytes) {
      std::vector<BasisData> copy;
      for (const auto& d : out.domains) copy.push_back(*d.basis);
      auto st = save_bake_cache(found.cache_path, out.key, copy);
      if (!st.ok()) warnings.push_back("bake cache not written: " + st.error().to_string());
    }
  } else {
    for (int d = 0; d < out.partition->domain_count(); ++d) {
      const DomainInfo& dom = out.partition->domains[d];
      const int nd = static_cast<int>(dom.vertices.size());
      Mat3X X_hat(3, nd);
      VecX m(nd);
      for (int k = 0; k < nd; ++k) {
        X_hat.col(k) = mesh.rest_positions.col(dom.vertices[k]) - dom.rest_com;
        m[k] = vertex_mass[dom.vertices[k]];
      }
      DomainBasis db;
      // A full-space domain's frame is anchored: no fictitious forces, no sandwich terms.
      db.sandwich = std::make_shared<const SandwichData>(
          compute_sandwich_terms(dom.full_space ? MatX::Zero(3 * nd, 0) : bases[d].U, X_hat, m));
      db.basis = std::make_shared<const BasisData>(std::move(bases[d]));
      out.domains.push_back(std::move(db));
    }
  }
  out.basis_seconds = std::chrono::duration<double>(clock::now() - t0).count();
  return out;
}

}  // namespace quilt
