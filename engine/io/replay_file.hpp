// Replay files (.qrp): every recorded step's WorldState, so `quilt replay` and `quilt capture`
// can redraw a run without simulating it.
//
//   "QRP\0" u32 version | header: scene path, overrides, scene hash, dt, threads,
//                          per body: name, kind, vertices, modes per domain, per detail level
//                          (u32 count, 0: none) modes per domain; rigid count
//   frames: u32 cut count, per cut (u32 body, point, normal, radius) and, after any cut, every
//           body's layout again (vertices, modes per domain: a cut changes them);
//           u64 step, f64 time, per body (x, v) or u32 detail level and per domain (c, R, v,
//           ω, ω̂_prev, q, q̇: as many modes as the level has)
//           then its sleep state (u8 asleep, f64 quiet time, bounds lo, hi, one bit per rigid
//           body of its island), per rigid (position, quaternion wxyz, v, ω)
//   footer: "QEND" u64 frame count, u64 FNV-1a of every byte before the footer
//
// Little-endian doubles as stored in memory (x86-64, aarch64). The writer streams to
// FILE.tmp.<pid> and renames it on close(), so an interrupted run never leaves a half-written
// replay under the real name, and a failed one can keep FILE as it was (close_as). The reader
// treats the file as untrusted: every count is checked against the bytes that are left
// before anything is allocated for it, and non-finite values are refused.
#pragma once
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "quilt/engine/error.hpp"
#include "quilt/world_state.hpp"

namespace quilt {

// 2: per body sleep state; 3: cuts between frames; 4: detail levels (header and frames)
inline constexpr std::uint32_t kReplayFormatVersion = 4;

struct ReplayBodyLayout {
  std::string name;
  bool subspace = false;
  int vertices = 0;               ///< full-space bodies: n (x and v are 3n)
  std::vector<int> domain_modes;  ///< subspace bodies: r per domain (with levels: level 0's)
  /// Detail levels ([body.budget] levels): r per domain of each, finest first (empty: none; a
  /// frame's level then is 0 and its modes `domain_modes`).
  std::vector<std::vector<int>> level_modes;
};

struct ReplayHeader {
  std::string scene_path;               ///< absolute path of the scene file at record time
  std::vector<std::string> overrides;   ///< --set strings
  std::uint64_t scene_hash = 0;         ///< SceneDesc::source_hash
  double dt = 0.0;                      ///< s
  int threads = 0;                      ///< OpenMP threads of the recording run
  std::vector<ReplayBodyLayout> bodies;
  int rigid_count = 0;
};

/// A cut made between two frames (World::cut_log): made on the state of the frame before it,
/// it gives the layout of the frame after it.
struct ReplayCut {
  int body = 0;  ///< index among the header's bodies
  Vec3 point = Vec3::Zero(), normal = Vec3::UnitX();
  double radius = 0.0;
};

struct Replay {
  ReplayHeader header;
  std::vector<WorldState> frames;
  std::vector<std::vector<ReplayCut>> cuts;  ///< per frame: the cuts made just before it
};

class ReplayWriter {
 public:
  static Result<ReplayWriter> open(const std::string& path, const ReplayHeader& header);
  ReplayWriter(ReplayWriter&&) noexcept;
  ReplayWriter& operator=(ReplayWriter&&) noexcept;
  ~ReplayWriter();  ///< without close(): removes the temporary file

  /// Appends one frame; it must match the header's layout, or the layout the frame's cuts
  /// (made since the last frame) left.
  Status append(const WorldState& state, const std::vector<ReplayCut>& cuts = {});
  /// Writes the footer and renames the temporary file to FILE.
  Status close();
  /// Same, but to `path` instead (a failed run's partial replay, beside FILE).
  Status close_as(const std::string& path);
  std::int64_t frames() const { return frames_; }
  /// The temporary file being written (for a signal handler that removes it).
  const std::string& temporary_path() const { return tmp_; }

 private:
  ReplayWriter() = default;
  Status write(const std::string& bytes);

  std::FILE* file_ = nullptr;
  std::string path_, tmp_;
  ReplayHeader header_;
  std::uint64_t hash_ = 0xcbf29ce484222325ull;
  std::int64_t frames_ = 0;
};

/// Reads and verifies a replay (magic, version, checksum, layout of every frame).
Result<Replay> read_replay(const std::string& path);

}  // namespace quilt
