// SceneDesc: a parsed, validated scene file (plain data; the World is built from it).
// The TOML schema is documented key by key in assets/README.md.
#pragma once
#include <array>
#include <string>
#include <vector>

#include "components/basis.hpp"
#include "components/body.hpp"
#include "components/cubature.hpp"
#include "components/fem_model.hpp"
#include "components/material.hpp"
#include "components/partition.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

struct MeshSource {
  std::string path;                    ///< resolved file path; empty when generated
  bool generated_box = false;          ///< mesh = { box = [..], cells = [..] }
  Vec3 box_size = Vec3::Ones();        ///< m
  std::array<int, 3> box_cells = {1, 1, 1};
  Vec3 box_origin = Vec3::Zero();      ///< m, where the box's low corner sits
};

struct PinDesc {
  Vec3 box_min = Vec3::Zero();  ///< m; every vertex inside [min, max] is pinned
  Vec3 box_max = Vec3::Zero();
};

struct ProbeDesc {
  std::string name;
  Vec3 point = Vec3::Zero();    ///< m; tracks the vertex nearest this rest point
};

struct BodyDesc {
  std::string name;
  MeshSource mesh;
  BodyMethod method = BodyMethod::Full;
  Material material;
  RayleighDamping damping;
  std::vector<PinDesc> pins;
  std::vector<ProbeDesc> probes;
  bool has_domains = false;        ///< [body.domains] present: the body is baked into domains
  PartitionSettings partition;     ///< [body.domains]
  BasisSettings basis;             ///< [body] modes, [body.basis]
  double spring_stiffness = 0.0;   ///< [body.coupling] spring_stiffness, N/m (method springs)
  CubatureSettingsDesc cubature;   ///< [body.cubature]
};

struct SceneDesc {
  std::string path;             ///< scene file (for messages)
  WorldSettings settings;
  std::string bake_dir;         ///< where bake caches live ([simulation] bake_dir, relative to the scene)
  std::vector<BodyDesc> bodies;
};

}  // namespace quilt
