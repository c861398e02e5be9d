#include "quilt/engine/io/budget_file.hpp"

#include <cmath>
#include <cstring>

#include "quilt/engine/util/hash.hpp"

namespace quilt {
namespace {

constexpr char kMagic[8] = {'Q', 'U', 'I', 'L', 'T', 'B', 'G', 'T'};

void put_u32(std::string& b, std::uint32_t v) { b.append(reinterpret_cast<const char*>(&v), 4); }
void put_f64(std::string& b, double v) { b.append(reinterpret_cast<const char*>(&v), 8); }

}  // namespace

std::string budget_file_bytes(std::uint64_t key, const BudgetReport& c) {
  std::string b(kMagic, 8);
  put_u32(b, kBudgetFormatVersion);
  b.append(reinterpret_cast<const char*>(&key), 8);
  put_u32(b, static_cast<std::uint32_t>(c.domain_count));
  put_u32(b, static_cast<std::uint32_t>(c.modes.size()));
  for (int m : c.modes) put_u32(b, static_cast<std::uint32_t>(m));
  put_u32(b, static_cast<std::uint32_t>(c.linear_modes));
  put_u32(b, static_cast<std::uint32_t>(c.newton_iterations));
  put_u32(b, (c.cubature ? 1u : 0u) | (c.met ? 2u : 0u));
  for (double v : {c.target, c.cubature_tolerance, c.predicted_error, c.exact_error, c.finest_error, c.predicted_ms,
                   c.finest_ms, c.reference_seconds, c.search_seconds})
    put_f64(b, v);
  put_u32(b, static_cast<std::uint32_t>(c.simulations));
  const std::uint64_t sum = Hasher().bytes(b.data(), b.size()).digest();
  b.append(reinterpret_cast<const char*>(&sum), 8);
  return b;
}

Result<BudgetReport> load_budget_file_bytes(const std::string& b, std::uint64_t key, const std::string& name) {
  auto bad = [&](const std::string& why) { return Error{name, 0, "", "not a usable budget file: " + why}; };
  std::size_t at = 0;
  auto take = [&](void* out, std::size_t n) {
    if (b.size() < at + n) return false;
    std::memcpy(out, b.data() + at, n);
    at += n;
    return true;
  };
  char magic[8];
  std::uint32_t version = 0, domain_count = 0, count = 0;
  std::uint64_t stored = 0;
  if (!take(magic, 8) || std::memcmp(magic, kMagic, 8) != 0) return bad("wrong magic");
  if (!take(&version, 4) || version != kBudgetFormatVersion) return bad("format version " + std::to_string(version));
  if (!take(&stored, 8) || stored != key) return bad("made for other settings (key differs)");
  if (!take(&domain_count, 4) || domain_count > 1000) return bad("domain count " + std::to_string(domain_count));
  if (!take(&count, 4) || count < 1 || count > 1000 || (domain_count != 0 && count != domain_count))
    return bad(std::to_string(count) + " mode counts");
  if (b.size() != 8 + 4 + 8 + 4 + 4 + 4 * static_cast<std::size_t>(count) + 3 * 4 + 9 * 8 + 4 + 8) return bad("wrong size");
  std::uint64_t sum = 0;
  std::memcpy(&sum, b.data() + b.size() - 8, 8);
  if (Hasher().bytes(b.data(), b.size() - 8).digest() != sum) return bad("checksum mismatch");
  BudgetReport c;
  c.domain_count = static_cast<int>(domain_count);
  for (std::uint32_t d = 0; d < count; ++d) {
    std::uint32_t m = 0;
    take(&m, 4);
    if (m > 200) return bad("domain " + std::to_string(d) + " has " + std::to_string(m) + " modes");
    c.modes.push_back(static_cast<int>(m));
  }
  std::uint32_t lin = 0, newton = 0, flags = 0, sims = 0;
  take(&lin, 4), take(&newton, 4), take(&flags, 4);
  if (lin < 1 || lin > 200) return bad("linear_modes " + std::to_string(lin));
  if (newton < 1 || newton > 50) return bad("newton_iterations " + std::to_string(newton));
  if (flags > 3) return bad("flags");
  double* fields[] = {&c.target, &c.cubature_tolerance, &c.predicted_error, &c.exact_error, &c.finest_error,
                      &c.predicted_ms, &c.finest_ms, &c.reference_seconds, &c.search_seconds};
  for (double* f : fields) {
    take(f, 8);
    if (!std::isfinite(*f) || *f < 0.0) return bad("a negative or non-finite value");
  }
  if (c.cubature_tolerance >= 1.0) return bad("cubature tolerance " + std::to_string(c.cubature_tolerance));
  take(&sims, 4);
  c.linear_modes = static_cast<int>(lin);
  c.newton_iterations = static_cast<int>(newton);
  c.cubature = flags & 1u;
  c.met = flags & 2u;
  c.simulations = static_cast<int>(sims);
  c.file = name;
  return c;
}

}  // namespace quilt
