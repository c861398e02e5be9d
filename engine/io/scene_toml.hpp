// Scene files (TOML) to SceneDesc, with `--set key=value` overrides applied before
// validation. Every error names the file, line and dotted key; unknown keys are errors.
#pragma once
#include <string>
#include <vector>

#include "quilt/engine/error.hpp"
#include "quilt/engine/io/load_limits.hpp"
#include "quilt/engine/io/scene_desc.hpp"

namespace quilt {

/// Reads and validates a scene. `overrides` are "dotted.key=value" strings; bodies are
/// addressed by name: "body.beam.material.youngs_modulus=2e6". Values are TOML literals
/// (numbers, booleans, arrays, quoted strings); a bare word is taken as a string.
/// Sizes beyond `limits` (nesting, scene size, generated-box cells) are refused.
Result<SceneDesc> load_scene(const std::string& path, const std::vector<std::string>& overrides = {},
                             const LoadLimits& limits = {});

/// Same, from text (`name` is used in messages and to resolve relative mesh paths).
Result<SceneDesc> parse_scene(const std::string& text, const std::string& name,
                              const std::vector<std::string>& overrides = {},
                              const LoadLimits& limits = {});

/// A cut event from the command line, "TIME:BODY:px,py,pz:nx,ny,nz[:radius]" (quilt run --cut),
/// added to `scene` in time order; refused, naming what is wrong, for a malformed spec, a body
/// the scene lacks or one without full-space domains.
Status add_cut_event(SceneDesc& scene, const std::string& spec);

}  // namespace quilt
