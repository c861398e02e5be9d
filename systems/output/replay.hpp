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

}  // namespace quilt
