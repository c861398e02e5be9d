// The single include for embedding quilt.
#pragma once
#include "engine/fixed_step_clock.hpp"
#include "engine/io/scene_toml.hpp"
#include "components/render_surface.hpp"
#include "quilt/world.hpp"
#include "quilt/world_settings.hpp"
