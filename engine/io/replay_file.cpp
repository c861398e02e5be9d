#include "quilt/engine/io/replay_file.hpp"

#include <algorithm>
#include <cmath>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "quilt/engine/io/atomic_file.hpp"

namespace quilt {

namespace {

constexpr char kMagic[4] = {'Q', 'R', 'P', '\0'};
constexpr char kFooter[4] = {'Q', 'E', 'N', 'D'};
constexpr std::size_t kFooterSize = 4 + 8 + 8;

std::uint64_t fnv(std::uint64_t h, const char* p, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(p[i]);
    h *= 0x100000001b3ull;
  }
  return h;
}

class Out {
 public:
  template <class T>
  void pod(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    s_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void str(const std::string& v) {
    pod(static_cast<std::uint32_t>(v.size()));
    s_.append(v);
  }
  void doubles(const double* p, std::size_t n) {
    if (n > 0) s_.append(reinterpret_cast<const char*>(p), n * sizeof(double));
  }
  void vec(const VecX& v) { doubles(v.data(), static_cast<std::size_t>(v.size())); }
  void v3(const Vec3& v) { doubles(v.data(), 3); }
  std::string& bytes() { return s_; }

 private:
  std::string s_;
};

class In {
 public:
  In(const char* p, std::size_t n) : p_(p), end_(p + n) {}
  template <class T>
  bool pod(T& v) {
    if (static_cast<std::size_t>(end_ - p_) < sizeof(T)) return false;
    std::memcpy(&v, p_, sizeof(T));
    p_ += sizeof(T);
    return true;
  }
  bool str(std::string& v) {
    std::uint32_t n = 0;
    if (!pod(n) || static_cast<std::size_t>(end_ - p_) < n) return false;
    v.assign(p_, n);
    p_ += n;
    return true;
  }
  bool doubles(double* out, std::size_t n) {
    if (static_cast<std::size_t>(end_ - p_) / sizeof(double) < n) return false;
    if (n == 0) return true;  // an empty Eigen vector's data() is null
    std::memcpy(out, p_, n * sizeof(double));
    p_ += n * sizeof(double);
    return true;
  }
  bool vec(VecX& v, Eigen::Index n) {
    if (n < 0 || left() / sizeof(double) < static_cast<std::size_t>(n)) return false;  // before allocating
    v.resize(n);
    return doubles(v.data(), static_cast<std::size_t>(n));
  }
  bool v3(Vec3& v) { return doubles(v.data(), 3); }
  bool done() const { return p_ == end_; }
  std::size_t left() const { return static_cast<std::size_t>(end_ - p_); }
  /// A declared count of records of at least `min_bytes` each must fit what is left.
  bool fits(std::uint64_t count, std::size_t min_bytes) const { return count <= left() / min_bytes; }

 private:
  const char* p_;
  const char* end_;
};

std::string encode_header(const ReplayHeader& h) {
  Out o;
  o.bytes().append(kMagic, 4);
  o.pod(kReplayFormatVersion);
  o.str(h.scene_path);
  o.pod(static_cast<std::uint32_t>(h.overrides.size()));
  for (const auto& s : h.overrides) o.str(s);
  o.pod(h.scene_hash);
  o.pod(h.dt);
  o.pod(static_cast<std::int32_t>(h.threads));
  o.pod(static_cast<std::uint32_t>(h.bodies.size()));
  for (const auto& b : h.bodies) {
    o.str(b.name);
    o.pod(static_cast<std::uint8_t>(b.subspace));
    o.pod(static_cast<std::int32_t>(b.vertices));
    o.pod(static_cast<std::uint32_t>(b.domain_modes.size()));
    for (int r : b.domain_modes) o.pod(static_cast<std::int32_t>(r));
    o.pod(static_cast<std::uint32_t>(b.level_modes.size()));
    for (const auto& level : b.level_modes)
      for (std::size_t d = 0; d < b.domain_modes.size(); ++d) o.pod(static_cast<std::int32_t>(d < level.size() ? level[d] : -1));
  }
  o.pod(static_cast<std::int32_t>(h.rigid_count));
  return std::move(o.bytes());
}

std::size_t island_bytes(int rigid_count) { return (static_cast<std::size_t>(std::max(rigid_count, 0)) + 7) / 8; }

std::string layout_mismatch(const ReplayHeader& h, const WorldState& s) {
  if (s.bodies.size() != h.bodies.size()) return "frame has " + std::to_string(s.bodies.size()) + " bodies";
  if (static_cast<int>(s.rigids.size()) != h.rigid_count) return "frame has " + std::to_string(s.rigids.size()) + " rigid bodies";
  for (std::size_t i = 0; i < h.bodies.size(); ++i) {
    const auto& L = h.bodies[i];
    const auto& b = s.bodies[i];
    if (L.subspace) {
      if (b.domains.size() != L.domain_modes.size()) return "body '" + L.name + "': domain count differs";
      if (b.level < 0 || (b.level > 0 && static_cast<std::size_t>(b.level) >= L.level_modes.size()))
        return "body '" + L.name + "': it has no detail level " + std::to_string(b.level);
      const std::vector<int>& modes = L.level_modes.empty() ? L.domain_modes : L.level_modes[static_cast<std::size_t>(b.level)];
      for (std::size_t d = 0; d < b.domains.size(); ++d)
        if (b.domains[d].q.size() != modes[d] || b.domains[d].qd.size() != modes[d])
          return "body '" + L.name + "' domain " + std::to_string(d) + ": mode count differs";
    } else if (b.x.size() != 3 * L.vertices || b.v.size() != 3 * L.vertices) {
      return "body '" + L.name + "': vertex count differs";
    }
    for (std::size_t k = 0; k < b.island.size(); ++k)
      if (b.island[k] < 0 || b.island[k] >= h.rigid_count || (k > 0 && b.island[k] <= b.island[k - 1]))
        return "body '" + L.name + "': island is not ascending rigid body indices below " + std::to_string(h.rigid_count);
  }
  return {};
}

}  // namespace

Result<ReplayWriter> ReplayWriter::open(const std::string& path, const ReplayHeader& header) {
  ReplayWriter w;
  w.path_ = path;
  if (std::string why = output_path_problem(path); !why.empty() || is_special_file(path))
    return Error{path, 0, "", "cannot write a replay here: " + (why.empty() ? "not a regular file" : why)};
  w.tmp_ = temporary_path_for(path);
  w.header_ = header;
  w.file_ = std::fopen(w.tmp_.c_str(), "wb");
  if (!w.file_) return Error{path, 0, "", std::string("cannot write replay: ") + std::strerror(errno)};
  if (auto st = w.write(encode_header(header)); !st.ok()) return st.error();
  return w;
}

ReplayWriter::ReplayWriter(ReplayWriter&& o) noexcept { *this = std::move(o); }

ReplayWriter& ReplayWriter::operator=(ReplayWriter&& o) noexcept {
  if (this != &o) {
    if (file_) {
      std::fclose(file_);
      std::remove(tmp_.c_str());
    }
    file_ = o.file_;
    o.file_ = nullptr;
    path_ = std::move(o.path_);
    tmp_ = std::move(o.tmp_);
    header_ = std::move(o.header_);
    hash_ = o.hash_;
    frames_ = o.frames_;
  }
  return *this;
}

ReplayWriter::~ReplayWriter() {
  if (file_) {
    std::fclose(file_);
    std::remove(tmp_.c_str());
  }
}

Status ReplayWriter::write(const std::string& bytes) {
  if (!file_) return Error{path_, 0, "", "replay is closed"};
  hash_ = fnv(hash_, bytes.data(), bytes.size());
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size())
    return Error{path_, 0, "", std::string("cannot write replay: ") + std::strerror(errno)};
  return Ok{};
}

Status ReplayWriter::append(const WorldState& s, const std::vector<ReplayCut>& cuts) {
  ReplayHeader layout = header_;
  for (const ReplayCut& c : cuts)
    if (c.body < 0 || c.body >= static_cast<int>(layout.bodies.size()) || !c.point.allFinite() ||
        !c.normal.allFinite() || !std::isfinite(c.radius))
      return Error{path_, 0, "", "replay cut names no body or is not finite"};
  if (!cuts.empty() && s.bodies.size() == layout.bodies.size())
    for (std::size_t i = 0; i < s.bodies.size(); ++i) {  // the layout the cuts left, from the frame
      ReplayBodyLayout& L = layout.bodies[i];
      if (!L.level_modes.empty()) continue;  // a body with levels is never cut (no full-space domains)
      L.vertices = L.subspace ? 0 : static_cast<int>(s.bodies[i].x.size() / 3);
      L.domain_modes.clear();
      for (const auto& d : s.bodies[i].domains) L.domain_modes.push_back(static_cast<int>(d.q.size()));
    }
  if (const std::string bad = layout_mismatch(layout, s); !bad.empty())
    return Error{path_, 0, "", "replay frame does not fit the header: " + bad};
  Out o;
  o.pod(static_cast<std::uint32_t>(cuts.size()));
  for (const ReplayCut& c : cuts) {
    o.pod(static_cast<std::uint32_t>(c.body));
    o.v3(c.point);
    o.v3(c.normal);
    o.pod(c.radius);
  }
  if (!cuts.empty())
    for (const auto& L : layout.bodies) {
      o.pod(static_cast<std::int32_t>(L.vertices));
      o.pod(static_cast<std::uint32_t>(L.domain_modes.size()));
      for (int r : L.domain_modes) o.pod(static_cast<std::int32_t>(r));
    }
  header_ = std::move(layout);
  o.pod(static_cast<std::int64_t>(s.step));
  o.pod(s.time);
  for (const auto& b : s.bodies) {
    if (b.domains.empty()) {
      o.vec(b.x);
      o.vec(b.v);
    }
    if (!b.domains.empty()) o.pod(static_cast<std::uint32_t>(b.level));
    for (const auto& d : b.domains) {
      o.v3(d.c);
      o.doubles(d.R.data(), 9);
      o.v3(d.v);
      o.v3(d.w);
      o.v3(d.w_local_prev);
      o.vec(d.q);
      o.vec(d.qd);
    }
    o.pod(static_cast<std::uint8_t>(b.asleep));
    o.pod(b.quiet_time);
    o.v3(b.sleep_lo);
    o.v3(b.sleep_hi);
    std::size_t next = 0;  // the island is ascending: each byte takes the members below its end
    for (std::size_t k = 0; k < island_bytes(header_.rigid_count); ++k) {
      std::uint8_t x = 0;
      for (; next < b.island.size() && static_cast<std::size_t>(b.island[next]) < 8 * (k + 1); ++next)
        x |= static_cast<std::uint8_t>(1u << (b.island[next] % 8));
      o.pod(x);
    }
  }
  for (const auto& r : s.rigids) {
    o.v3(r.position);
    const double q[4] = {r.orientation.w(), r.orientation.x(), r.orientation.y(), r.orientation.z()};
    o.doubles(q, 4);
    o.v3(r.velocity);
    o.v3(r.angular_velocity);
  }
  if (auto st = write(o.bytes()); !st.ok()) return st;
  ++frames_;
  return Ok{};
}

Status ReplayWriter::close() { return close_as(path_); }

Status ReplayWriter::close_as(const std::string& target) {
  if (!file_) return Error{path_, 0, "", "replay is closed"};
  if (std::string why = output_path_problem(target); !why.empty() || is_special_file(target)) {
    std::fclose(file_);
    file_ = nullptr;
    std::remove(tmp_.c_str());
    return Error{target, 0, "", "cannot write a replay here: " + (why.empty() ? "not a regular file" : why)};
  }
  Out o;
  o.bytes().append(kFooter, 4);
  o.pod(static_cast<std::uint64_t>(frames_));
  o.pod(hash_);
  const bool ok = std::fwrite(o.bytes().data(), 1, o.bytes().size(), file_) == o.bytes().size();
  const bool closed = std::fclose(file_) == 0;
  file_ = nullptr;
  if (!ok || !closed) {
    std::remove(tmp_.c_str());
    return Error{path_, 0, "", "cannot write replay"};
  }
  std::error_code ec;
  std::filesystem::rename(tmp_, target, ec);
  if (ec) {
    std::remove(tmp_.c_str());
    return Error{target, 0, "", "cannot rename the temporary replay: " + ec.message()};
  }
  return Ok{};
}

Result<Replay> read_replay(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Error{path, 0, "", "cannot open replay"};
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string data = ss.str();
  auto bad = [&](const std::string& why) { return Error{path, 0, "", "not a valid quilt replay: " + why}; };
  if (data.size() < 8 + kFooterSize || std::memcmp(data.data(), kMagic, 4) != 0) return bad("wrong magic or too short");
  std::uint32_t version = 0;
  std::memcpy(&version, data.data() + 4, 4);
  if (version != kReplayFormatVersion)
    return bad("format version " + std::to_string(version) + ", this quilt reads version " +
               std::to_string(kReplayFormatVersion) + "; record it again");
  const std::size_t body_end = data.size() - kFooterSize;
  if (std::memcmp(data.data() + body_end, kFooter, 4) != 0) return bad("no footer (truncated?)");
  std::uint64_t frame_count = 0, checksum = 0;
  std::memcpy(&frame_count, data.data() + body_end + 4, 8);
  std::memcpy(&checksum, data.data() + body_end + 12, 8);
  if (fnv(0xcbf29ce484222325ull, data.data(), body_end) != checksum) return bad("checksum mismatch (corrupted)");

  Replay r;
  In in(data.data() + 8, body_end - 8);
  ReplayHeader& h = r.header;
  std::uint32_t n_over = 0, n_bodies = 0;
  std::int32_t threads = 0, rigid_count = 0;
  if (!in.str(h.scene_path) || !in.pod(n_over)) return bad("truncated header");
  if (!in.fits(n_over, 4)) return bad("header declares " + std::to_string(n_over) + " overrides; the file is too short");
  h.overrides.resize(n_over);
  for (auto& s : h.overrides)
    if (!in.str(s)) return bad("truncated header");
  if (!in.pod(h.scene_hash) || !in.pod(h.dt) || !in.pod(threads) || !in.pod(n_bodies)) return bad("truncated header");
  if (!std::isfinite(h.dt) || !(h.dt > 0.0)) return bad("time step " + std::to_string(h.dt) + " is not a positive number");
  if (threads < 0) return bad("negative thread count");
  if (!in.fits(n_bodies, 4 + 1 + 4 + 4))
    return bad("header declares " + std::to_string(n_bodies) + " bodies; the file is too short");
  h.threads = threads;
  h.bodies.resize(n_bodies);
  for (auto& b : h.bodies) {
    std::uint8_t sub = 0;
    std::int32_t verts = 0;
    std::uint32_t nd = 0;
    if (!in.str(b.name) || !in.pod(sub) || !in.pod(verts) || !in.pod(nd)) return bad("truncated header");
    b.subspace = sub != 0;
    b.vertices = verts;
    if (!in.fits(nd, 4)) return bad("body '" + b.name + "' declares " + std::to_string(nd) + " domains; the file is too short");
    b.domain_modes.resize(nd);
    for (int& m : b.domain_modes) {
      std::int32_t x = 0;
      if (!in.pod(x) || x < 0) return bad("bad domain layout");
      m = x;
    }
    if (verts < 0) return bad("bad body layout");
    std::uint32_t n_levels = 0;
    if (!in.pod(n_levels) || n_levels > 64 || !in.fits(static_cast<std::uint64_t>(n_levels) * nd, 4))
      return bad("body '" + b.name + "': bad detail level count");
    if (n_levels > 0 && (!b.subspace || n_levels < 2)) return bad("body '" + b.name + "': bad detail levels");
    b.level_modes.assign(n_levels, std::vector<int>(nd, 0));
    for (auto& level : b.level_modes)
      for (int& m : level) {
        std::int32_t x = 0;
        if (!in.pod(x) || x < 0) return bad("body '" + b.name + "': bad detail level layout");
        m = x;
      }
    if (n_levels > 0 && b.level_modes[0] != b.domain_modes) return bad("body '" + b.name + "': level 0 is not the body's layout");
  }
  if (!in.pod(rigid_count) || rigid_count < 0) return bad("truncated header");
  h.rigid_count = rigid_count;
  // A frame holds at least its cut count, step, time and each body's sleep state: the declared
  // count must fit the file before anything is reserved for it. Sizes are then checked frame
  // by frame, each against the layout its cuts left.
  const std::uint64_t min_frame_bytes = 4 + 16 + static_cast<std::uint64_t>(rigid_count) * 13 * 8 +
                                        h.bodies.size() * (1 + 7 * 8 + island_bytes(rigid_count));
  if (frame_count > in.left() / min_frame_bytes)
    return bad("footer declares " + std::to_string(frame_count) + " frames; the file holds " + std::to_string(in.left()) +
               " bytes of frames");
  ReplayHeader layout = h;  // the current frame's layout

  r.frames.reserve(static_cast<std::size_t>(frame_count));
  r.cuts.reserve(static_cast<std::size_t>(frame_count));
  for (std::uint64_t i = 0; i < frame_count; ++i) {
    std::uint32_t n_cuts = 0;
    if (!in.pod(n_cuts) || !in.fits(n_cuts, 4 + 7 * 8)) return bad("frame " + std::to_string(i) + ": bad cut count");
    std::vector<ReplayCut> cuts(n_cuts);
    for (ReplayCut& c : cuts) {
      std::uint32_t body = 0;
      if (!in.pod(body) || !in.v3(c.point) || !in.v3(c.normal) || !in.pod(c.radius))
        return bad("truncated frame " + std::to_string(i));
      if (body >= h.bodies.size()) return bad("frame " + std::to_string(i) + ": a cut names body " + std::to_string(body));
      if (!c.point.allFinite() || !c.normal.allFinite() || !(c.normal.norm() > 0.0) || !(c.radius >= 0.0) ||
          !std::isfinite(c.radius))
        return bad("frame " + std::to_string(i) + ": a cut is not finite");
      c.body = static_cast<int>(body);
    }
    if (n_cuts > 0)
      for (auto& L : layout.bodies) {
        std::int32_t verts = 0;
        std::uint32_t nd = 0;
        if (!in.pod(verts) || !in.pod(nd) || verts < 0 || (L.subspace ? verts != 0 : nd != 0) || !in.fits(nd, 4))
          return bad("frame " + std::to_string(i) + ": bad layout after its cuts");
        L.vertices = verts;
        L.domain_modes.resize(nd);
        for (int& m : L.domain_modes) {
          std::int32_t x = 0;
          if (!in.pod(x) || x < 0) return bad("frame " + std::to_string(i) + ": bad layout after its cuts");
          m = x;
        }
        // A body with detail levels is never cut: its layout stays level 0's.
        if (!L.level_modes.empty() && L.domain_modes != L.level_modes[0])
          return bad("frame " + std::to_string(i) + ": a cut changed body '" + L.name + "', which has detail levels");
      }
    r.cuts.push_back(std::move(cuts));
    WorldState s;
    std::int64_t step = 0;
    if (!in.pod(step) || !in.pod(s.time)) return bad("truncated frame " + std::to_string(i));
    s.step = step;
    s.bodies.resize(layout.bodies.size());
    for (std::size_t b = 0; b < layout.bodies.size(); ++b) {
      const auto& L = layout.bodies[b];
      auto& B = s.bodies[b];
      bool ok = true;
      if (!L.subspace) {
        ok = in.vec(B.x, 3 * static_cast<Eigen::Index>(L.vertices)) && in.vec(B.v, 3 * static_cast<Eigen::Index>(L.vertices));
      } else {
        std::uint32_t level = 0;
        if (!in.pod(level)) return bad("truncated frame " + std::to_string(i));
        if (level > 0 && level >= L.level_modes.size())
          return bad("frame " + std::to_string(i) + ": body '" + L.name + "' has no detail level " + std::to_string(level));
        B.level = static_cast<int>(level);
        const std::vector<int>& modes = L.level_modes.empty() ? L.domain_modes : L.level_modes[level];
        if (modes.size() != L.domain_modes.size())  // fuzz_replay: a cut's layout gave it other domains
          return bad("frame " + std::to_string(i) + ": body '" + L.name + "': its detail levels do not fit its domains");
        // A domain's frame alone is 21 doubles: the count must fit what is left before it is allocated.
        if (!in.fits(L.domain_modes.size(), (3 + 9 + 3 + 3 + 3) * 8)) return bad("truncated frame " + std::to_string(i));
        B.domains.resize(L.domain_modes.size());
        for (std::size_t d = 0; d < B.domains.size() && ok; ++d) {
          auto& D = B.domains[d];
          ok = in.v3(D.c) && in.doubles(D.R.data(), 9) && in.v3(D.v) && in.v3(D.w) && in.v3(D.w_local_prev) &&
               in.vec(D.q, modes[d]) && in.vec(D.qd, modes[d]);
        }
      }
      std::uint8_t asleep = 0;
      ok = ok && in.pod(asleep) && in.pod(B.quiet_time) && in.v3(B.sleep_lo) && in.v3(B.sleep_hi);
      for (std::size_t k = 0; ok && k < island_bytes(h.rigid_count); ++k) {
        std::uint8_t x = 0;
        ok = in.pod(x);
        for (int bit = 0; bit < 8; ++bit)
          if (x & (1u << bit)) {
            const int rigid = static_cast<int>(8 * k) + bit;
            if (rigid >= h.rigid_count) return bad("frame " + std::to_string(i) + ": island names a rigid body the header lacks");
            B.island.push_back(rigid);
          }
      }
      if (asleep > 1) return bad("frame " + std::to_string(i) + ": bad sleep flag");
      B.asleep = asleep != 0;
      if (!ok) return bad("truncated frame " + std::to_string(i));
    }
    if (!in.fits(static_cast<std::uint64_t>(h.rigid_count), 13 * 8)) return bad("truncated frame " + std::to_string(i));
    s.rigids.resize(static_cast<std::size_t>(h.rigid_count));
    for (auto& rg : s.rigids) {
      double q[4];
      if (!in.v3(rg.position) || !in.doubles(q, 4) || !in.v3(rg.velocity) || !in.v3(rg.angular_velocity))
        return bad("truncated frame " + std::to_string(i));
      rg.orientation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
    }
    bool finite = std::isfinite(s.time) && (r.frames.empty() || s.time >= r.frames.back().time);
    for (const auto& B : s.bodies) {
      finite = finite && B.x.allFinite() && B.v.allFinite() && std::isfinite(B.quiet_time) && B.quiet_time >= 0.0 &&
               B.sleep_lo.allFinite() && B.sleep_hi.allFinite();
      for (const auto& D : B.domains)
        finite = finite && D.c.allFinite() && D.R.allFinite() && D.v.allFinite() && D.w.allFinite() &&
                 D.w_local_prev.allFinite() && D.q.allFinite() && D.qd.allFinite();
    }
    for (const auto& rg : s.rigids)
      finite = finite && rg.position.allFinite() && rg.orientation.coeffs().allFinite() &&
               rg.velocity.allFinite() && rg.angular_velocity.allFinite();
    if (!finite) return bad("frame " + std::to_string(i) + " holds a non-finite value or goes back in time");
    r.frames.push_back(std::move(s));
  }
  if (!in.done()) return bad("trailing bytes after " + std::to_string(frame_count) + " frames");
  return r;
}

}  // namespace quilt
