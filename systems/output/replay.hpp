// Recording and replaying a World (DESIGN §3 replays): the header that describes a world's
// layout, and rebuilding the world a replay was recorded from. Not a pipeline stage: it reads
// World state between steps and writes it only through World::restore.
#pragma once
#include <memory>

#include "quilt/engine/io/replay_file.hpp"
#include "quilt/world.hpp"

namespace quilt {

/// Layout and provenance of `world` for a replay header (absolute scene path, overrides,
/// source hash, dt, OpenMP thread count).
ReplayHeader make_replay_header(const World& world);

/// Loads the replay's scene with its overrides and checks that the scene file has not changed
/// since the recording (source hash) and that the layout matches.
Result<std::unique_ptr<World>> load_replay_world(const ReplayHeader& header, Warnings& warnings);

/// The cuts of world.cut_log() from `seen` on, as replay records; advances `seen`. A recorder
/// passes them with the next frame (ReplayWriter::append).
std::vector<ReplayCut> replay_cuts_since(const World& world, std::size_t& seen);

/// Restores `frame` of a replay into a world load_replay_world built, first making the cuts
/// recorded up to it, each on the state of the frame before it, as the run made them. `made`
/// counts the frames whose cuts are made (start at 0; frames may be skipped, never revisited).
Status restore_replay_frame(World& world, const Replay& replay, std::size_t frame, std::size_t& made);

}  // namespace quilt
