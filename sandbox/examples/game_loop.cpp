// A game loop embedding quilt through its public API only, with no scene file: the game builds
// a soft block from its own vertices and tets, then, while the world runs, throws two dynamic
// boxes at it, removes one of them in the middle of its contact, and sweeps a kinematic paddle
// through the block. Every frame it copies float positions and normals into its own vertex
// buffers, as a renderer would. It checks what a player would notice: the boxes' momentum goes
// into the block (total momentum of block + boxes is kept while only they touch), the paddle
// pushes the block along, and no step fails.
// Usage: game_loop [FRAMES]   (exit 0: every check held)
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include "quilt/quilt.hpp"

namespace {

/// The game's own mesh: a box of nx × ny × nz cells, six tets per cell, centred at the origin.
std::shared_ptr<quilt::TetMesh> make_block(const quilt::Vec3& size, int nx, int ny, int nz) {
  auto mesh = std::make_shared<quilt::TetMesh>();
  auto id = [&](int i, int j, int k) { return i + (nx + 1) * (j + (ny + 1) * k); };
  mesh->rest_positions.resize(3, (nx + 1) * (ny + 1) * (nz + 1));
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i)
        mesh->rest_positions.col(id(i, j, k)) =
            quilt::Vec3(size.x() * (double(i) / nx - 0.5), size.y() * (double(j) / ny - 0.5),
                        size.z() * (double(k) / nz - 0.5));
  // Six tets around the cell diagonal 0 → 7 (corners numbered by their x, y, z bits).
  static constexpr int kTets[6][4] = {{0, 1, 3, 7}, {0, 3, 2, 7}, {0, 2, 6, 7},
                                      {0, 6, 4, 7}, {0, 4, 5, 7}, {0, 5, 1, 7}};
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        int c[8];
        for (int b = 0; b < 8; ++b) c[b] = id(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
        for (const auto& t : kTets) mesh->tets.push_back({c[t[0]], c[t[1]], c[t[2]], c[t[3]]});
      }
  return mesh;  // quilt reorients inverted tets and says so in the warnings
}

quilt::Vec3 body_momentum(const quilt::World& world, quilt::BodyId body) {
  return world.linear_momentum(body);
}

quilt::Vec3 box_momentum(const quilt::World& world, int rigid, double mass) {
  auto s = world.rigid_state(rigid);
  return s.ok() ? quilt::Vec3(mass * s->velocity) : quilt::Vec3::Zero();
}

}  // namespace

int main(int argc, char** argv) {
  const int frames = argc > 1 ? std::atoi(argv[1]) : 150;
  if (const std::string abi = quilt::check_abi(); !abi.empty()) {
    std::fprintf(stderr, "%s\n", abi.c_str());
    return 1;
  }

  // 1. A world with no scene file: settings in code, no bodies yet, room for rigid bodies.
  quilt::SceneDesc scene;
  scene.settings.dt = 1.0 / 60.0;
  scene.settings.gravity = quilt::Vec3::Zero();  // floating in space: momentum is easy to check
  quilt::CreateOptions options;
  options.rigid_scenery = true;
  quilt::Warnings warnings;
  auto created = quilt::World::create(scene, warnings, options);
  if (!created.ok()) {
    std::fprintf(stderr, "error: %s\n", created.error().to_string().c_str());
    return 1;
  }
  quilt::World& world = *created.value();

  // 2. The block, from the game's own vertices and tets, in two domains.
  quilt::BodyDesc block;
  block.name = "block";
  block.mesh.tets = make_block(quilt::Vec3(0.4, 0.2, 0.2), 8, 4, 4);
  block.method = quilt::BodyMethod::Multidomain;
  block.has_domains = true;
  block.partition.method = quilt::PartitionMethod::Planes;
  block.partition.planes = {Eigen::Vector4d(1.0, 0.0, 0.0, 0.0)};
  block.basis.modes = 12;
  block.material.youngs_modulus = 2e5;
  block.material.density = 1000.0;
  block.contact.friction = 0.3;
  warnings.clear();
  auto added = world.add_body(block, warnings);
  if (!added.ok()) {
    std::fprintf(stderr, "error: %s\n", added.error().to_string().c_str());
    return 1;
  }
  const quilt::BodyId body = added.value();
  const double block_mass = world.mass(body);

  // The game's vertex and index buffers, sized once.
  std::vector<float> positions(3 * static_cast<std::size_t>(world.surface_vertex_count(body)));
  std::vector<float> normals(positions.size());
  std::vector<std::uint32_t> indices(3 * static_cast<std::size_t>(world.surface_triangle_count(body)));
  if (!world.copy_surface_indices(body, indices).ok()) return 1;

  int failures = 0;
  auto check = [&](bool ok, const char* what) {
    if (!ok) {
      std::fprintf(stderr, "FAILED: %s\n", what);
      ++failures;
    }
  };

  const double box_mass = 1.0;
  int box_a = -1, box_b = -1, paddle = -1;
  bool removed_mid_contact = false;
  double momentum_error = 0.0, momentum_scale = 0.0;
  quilt::Vec3 block_before_paddle = quilt::Vec3::Zero();
  int max_contacts = 0;
  for (int frame = 0; frame < frames; ++frame) {
    // 3. Gameplay: boxes thrown at frame 5, one removed while it touches, the paddle at 60.
    if (frame == 5) {
      quilt::RigidDesc box;
      box.shape = quilt::RigidShape::Box;
      box.half_extents = quilt::Vec3::Constant(0.05);
      box.mass = box_mass;
      box.name = "box_a";
      box.position = quilt::Vec3(-0.6, 0.0, 0.0);
      box.velocity = quilt::Vec3(3.0, 0.0, 0.0);
      auto a = world.add_rigid(box, warnings);
      box.name = "box_b";
      box.position = quilt::Vec3(0.7, 0.03, 0.0);
      box.velocity = quilt::Vec3(-3.0, 0.0, 0.0);
      auto b = world.add_rigid(box, warnings);
      check(a.ok() && b.ok(), "boxes added");
      box_a = a.ok() ? a.value() : -1;
      box_b = b.ok() ? b.value() : -1;
    }
    if (!removed_mid_contact && box_b >= 0 && frame > 5) {
      std::vector<quilt::ContactPoint> touching(64);
      const int n = world.contacts(body, touching);
      for (int i = 0; i < std::min<int>(n, 64); ++i)
        if (touching[static_cast<std::size_t>(i)].rigid == box_b) {
          check(world.remove_rigid(box_b).ok(), "box removed mid-contact");
          check(!world.rigid_state(box_b).ok(), "a removed box's index names nothing");
          removed_mid_contact = true;
          break;
        }
    }
    if (frame == 60) {
      block_before_paddle = body_momentum(world, body) + box_momentum(world, box_a, box_mass);
      quilt::RigidDesc pad;
      pad.name = "paddle";
      pad.shape = quilt::RigidShape::Box;
      pad.half_extents = quilt::Vec3(0.3, 0.02, 0.3);
      pad.kinematic = true;
      const quilt::Vec3 centre = world.positions(body).rowwise().mean();
      pad.position = centre + quilt::Vec3(0.0, -0.2, 0.0);
      pad.velocity = quilt::Vec3(0.0, 1.0, 0.0);
      auto p = world.add_rigid(pad, warnings);
      check(p.ok(), "kinematic paddle added");
      paddle = p.ok() ? p.value() : -1;
    }
    if (frame == 90 && paddle >= 0) check(world.move_kinematic(paddle, quilt::Vec3::Zero(), quilt::Vec3::Zero()).ok(), "paddle stopped");

    // 4. Physics: one fixed step per 60 Hz frame here (advance() takes the frame's wall time).
    const quilt::Vec3 before = body_momentum(world, body) + box_momentum(world, box_a, box_mass) +
                               (removed_mid_contact ? quilt::Vec3::Zero() : box_momentum(world, box_b, box_mass));
    const quilt::StepStatus status = world.advance(1.0 / 60.0);
    check(!status.failed(), "step");
    if (status.failed()) std::fprintf(stderr, "frame %d: %s\n", frame, status.message.c_str());
    const quilt::Vec3 after = body_momentum(world, body) + box_momentum(world, box_a, box_mass) +
                              (removed_mid_contact ? quilt::Vec3::Zero() : box_momentum(world, box_b, box_mass));
    max_contacts = std::max(max_contacts, world.contact_count(body));
    if (frame > 5 && frame < 60) {
      // Only the block and the boxes interact before the paddle: momentum is exchanged, not made.
      momentum_error = std::max(momentum_error, (after - before).norm());
      momentum_scale = box_mass * 3.0;
    }

    // 5. Render: float positions and normals into the game's buffers.
    check(world.write_surface_positions(body, positions).ok(), "positions read back");
    check(world.write_surface_normals(body, normals).ok(), "normals read back");
    if (frame % 30 == 0)
      std::printf("frame %3d  t = %.3f s  block p = (%+.3f, %+.3f, %+.3f) kg·m/s  %d contacts\n", frame,
                  world.time(), after.x(), after.y(), after.z(), world.contact_count(body));
  }
  for (float f : positions) check(std::isfinite(f), "finite positions");
  for (std::size_t i = 0; i + 2 < normals.size(); i += 3)
    check(std::abs(std::hypot(normals[i], normals[i + 1], normals[i + 2]) - 1.0) < 1e-4, "unit normals");

  const quilt::Vec3 block_p = body_momentum(world, body);
  const bool paddle_ran = frames > 90;
  if (frames > 60) {
    check(removed_mid_contact, "box_b touched the block and was removed");
    check(momentum_error <= 1e-6 * momentum_scale, "momentum kept between block and boxes");
  }
  if (paddle_ran) check(block_p.y() - block_before_paddle.y() > 0.1 * block_mass * 0.1, "the paddle pushed the block");
  std::printf("%d frames, %lld steps, block %.3f kg, most contacts %d, momentum error %.2e kg·m/s, "
              "block p_y %+.4f after the paddle (%+.4f before), %d failures\n",
              frames, static_cast<long long>(world.stats().steps), block_mass, max_contacts, momentum_error,
              block_p.y(), block_before_paddle.y(), failures);
  return failures == 0 ? 0 : 1;
}
