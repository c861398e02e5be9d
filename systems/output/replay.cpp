#include "systems/output/replay.hpp"

#include <omp.h>

#include <algorithm>
#include <filesystem>

#include "quilt/engine/io/scene_toml.hpp"

namespace quilt {

ReplayHeader make_replay_header(const World& world) {
  ReplayHeader h;
  const SceneDesc& scene = world.scene();
  std::error_code ec;
  const auto abs = std::filesystem::absolute(scene.path, ec);
  h.scene_path = ec ? scene.path : abs.lexically_normal().string();
  h.overrides = scene.overrides;
  h.scene_hash = scene.source_hash;
  h.dt = world.settings().dt;
  h.threads = omp_get_max_threads();
  const WorldState s = world.state();
  for (BodyId b = 0; b < world.body_count(); ++b) {
    ReplayBodyLayout L;
    L.name = world.body_name(b);
    const auto& rec = s.bodies[static_cast<std::size_t>(b)];
    L.subspace = !rec.domains.empty();
    L.vertices = L.subspace ? 0 : static_cast<int>(rec.x.size() / 3);
    for (const auto& d : rec.domains) L.domain_modes.push_back(static_cast<int>(d.q.size()));
    for (int k = 0; k < world.level_count(b); ++k) L.level_modes.push_back(world.level_info(b, k)->modes);
    if (!L.level_modes.empty()) L.domain_modes = L.level_modes.front();  // the layout a fresh load has
    h.bodies.push_back(std::move(L));
  }
  h.rigid_count = static_cast<int>(s.rigids.size());
  return h;
}

Result<std::unique_ptr<World>> load_replay_world(const ReplayHeader& header, Warnings& warnings) {
  auto scene = load_scene(header.scene_path, header.overrides);
  if (!scene.ok()) {
    Error e = scene.error();
    e.message = "replay's scene: " + e.message;
    return e;
  }
  if (scene->source_hash != header.scene_hash)
    return Error{header.scene_path, 0, "",
                 "the scene file changed since the replay was recorded; record it again (a replay is "
                 "only meaningful with the scene, bases and cubature it was made with)"};
  auto world = World::create(scene.value(), warnings);
  if (!world.ok()) return world.error();
  const ReplayHeader now = make_replay_header(*world.value());
  bool same = now.bodies.size() == header.bodies.size() && now.rigid_count == header.rigid_count;
  for (std::size_t i = 0; same && i < now.bodies.size(); ++i)
    same = now.bodies[i].name == header.bodies[i].name && now.bodies[i].subspace == header.bodies[i].subspace &&
           now.bodies[i].vertices == header.bodies[i].vertices &&
           now.bodies[i].domain_modes == header.bodies[i].domain_modes &&
           now.bodies[i].level_modes == header.bodies[i].level_modes;
  if (!same)
    return Error{header.scene_path, 0, "", "the scene now builds bodies of another layout than the replay's"};
  return std::move(world.value());
}

std::vector<ReplayCut> replay_cuts_since(const World& world, std::size_t& seen) {
  std::vector<ReplayCut> out;
  const auto& log = world.cut_log();
  const std::vector<BodyId> ids = world.body_ids();
  for (; seen < log.size(); ++seen) {
    const CutEvent& c = log[seen];
    const auto it = std::find(ids.begin(), ids.end(), c.body);
    if (it == ids.end()) continue;  // the body was removed since
    out.push_back({static_cast<int>(it - ids.begin()), c.point, c.normal, c.radius});
  }
  return out;
}

Status restore_replay_frame(World& world, const Replay& replay, std::size_t frame, std::size_t& made) {
  if (frame >= replay.frames.size()) return Error{"", 0, "", "the replay has no frame " + std::to_string(frame)};
  if (frame + 1 < made) return Error{"", 0, "", "replay frames are restored in order"};
  for (; made <= frame; ++made) {
    if (made >= replay.cuts.size() || replay.cuts[made].empty()) continue;
    if (made == 0) return Error{"", 0, "", "a replay cut before its first frame"};
    if (auto st = world.restore(replay.frames[made - 1]); !st.ok()) return st;
    const std::vector<BodyId> ids = world.body_ids();
    for (const ReplayCut& c : replay.cuts[made]) {
      if (c.body < 0 || c.body >= static_cast<int>(ids.size())) return Error{"", 0, "", "a replay cut names no body"};
      auto r = world.cut(ids[static_cast<std::size_t>(c.body)], c.point, c.normal, c.radius);
      if (!r.ok()) return r.error();
    }
  }
  return world.restore(replay.frames[frame]);
}

}  // namespace quilt
