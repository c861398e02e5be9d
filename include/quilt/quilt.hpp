// The single include for embedding quilt.
#pragma once
#include "quilt/engine/fixed_step_clock.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/abi.hpp"
#include "quilt/world.hpp"
#include "quilt/world_job.hpp"
#include "quilt/world_settings.hpp"
