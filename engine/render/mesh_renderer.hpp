// MeshRenderer: draws deformed triangle surfaces (the boundary of each tet body) with
// Blinn-Phong lighting over a sky gradient and a ground grid, into an offscreen multisampled
// framebuffer, and reads the frame back as RGB8 (DESIGN §3 capture).
//
//   sky gradient (full-screen triangle, no depth)
//   ground grid  (quad at ground_z, polygon offset back, fades into the horizon)
//   shadows      (surfaces projected onto the ground along the key light, stencilled so
//                 each pixel darkens once)
//   surfaces     (per-frame vertex normals, key light + hemisphere ambient, two-sided)
//   ──► 4× MSAA colour+depth FBO ──blit──► resolve FBO ──glReadPixels──► RgbImage (top-down)
//
// Surfaces are expanded to three vertices per triangle each frame, so a highlighted triangle
// can carry its own colour while normals stay smooth (area-weighted over the mesh vertices,
// recomputed from the current positions; a corner more than 35° off its face's normal takes
// the face normal, so box edges stay sharp).
#pragma once
#include <array>
#include <optional>
#include <vector>

#include "quilt/engine/error.hpp"
#include "quilt/engine/math/types.hpp"
#include "quilt/engine/render/egl_context.hpp"
#include "quilt/engine/render/image.hpp"

namespace quilt {

/// A pinhole camera, z up by default. Positions in metres, fov in degrees.
struct Camera {
  Vec3 position = Vec3(2.0, -3.0, 1.5);
  Vec3 target = Vec3::Zero();
  Vec3 up = Vec3::UnitZ();
  double fov_y_deg = 35.0;  ///< vertical field of view
};

/// A camera that sees the box [lo, hi] whole from a 3/4 view (in front, to the right, above:
/// azimuth −60° from +x, elevation 25°), with ~8% margin, for an image of `aspect` = w/h.
Camera frame_bounds(const Vec3& lo, const Vec3& hi, double aspect = 16.0 / 9.0,
                    double fov_y_deg = 35.0);

/// One surface to draw. Borrowed pointers: they must stay valid for the render() call only.
struct SurfaceView {
  const Mat3X* positions = nullptr;                    ///< (3 × n) current vertex positions, m
  const std::vector<std::array<int, 3>>* faces = nullptr;  ///< outward-wound triangles
  Vec3 colour = Vec3(0.8, 0.5, 0.3);                   ///< sRGB in [0,1]
  const Mat3X* vertex_colours = nullptr;  ///< optional (3 × n) sRGB per vertex; replaces colour
  const std::vector<int>* highlighted = nullptr;  ///< optional indices into *faces
  Vec3 highlight_colour = Vec3(1.0, 0.85, 0.1);   ///< sRGB, for the highlighted triangles
};

struct RenderSettings {
  int width = 640, height = 360;  ///< pixels
  int msaa_samples = 4;           ///< clamped to GL_MAX_SAMPLES; ≤ 1 disables multisampling
  Vec3 sky_zenith = Vec3(0.36, 0.55, 0.82);   ///< sRGB
  Vec3 sky_horizon = Vec3(0.86, 0.90, 0.95);  ///< sRGB
  Vec3 ground_colour = Vec3(0.72, 0.72, 0.70);
  Vec3 grid_colour = Vec3(0.45, 0.45, 0.45);
  /// Direction towards the key light in camera space (x right, y up, z towards the viewer),
  /// so lighting follows the camera: upper left, in front.
  Vec3 light_dir_camera = Vec3(-0.4, 0.85, 0.35);
  /// When set, the key light is fixed in the world instead (direction towards the light).
  std::optional<Vec3> light_dir_world;
  double ambient = 0.22;  ///< ambient strength relative to the key light
};

/// What one frame shows.
struct FrameDesc {
  Camera camera;
  std::vector<SurfaceView> surfaces;
  std::optional<double> ground_z;  ///< height of the ground grid (m); none: no ground
  double grid_spacing = 0.0;       ///< m between grid lines; ≤ 0: chosen from the scene size
};

/// Owns the GL objects (shaders, buffers, framebuffers) of one context. Move-only; use and
/// destroy it while its EglContext is alive and current (same thread).
class MeshRenderer {
 public:
  static Result<MeshRenderer> create(const EglContext& context, const RenderSettings& settings);
  MeshRenderer(MeshRenderer&&) noexcept;
  MeshRenderer& operator=(MeshRenderer&&) noexcept;
  MeshRenderer(const MeshRenderer&) = delete;
  MeshRenderer& operator=(const MeshRenderer&) = delete;
  ~MeshRenderer();

  /// Renders `frame` and reads it back. Fails (without drawing) on non-finite positions, face
  /// indices out of range, or a GL error.
  Result<RgbImage> render(const FrameDesc& frame);

  const RenderSettings& settings() const { return settings_; }
  int samples() const { return samples_; }  ///< MSAA samples in use (1: none)

 private:
  MeshRenderer() = default;
  void release();

  RenderSettings settings_;
  int samples_ = 1;
  unsigned surface_program_ = 0, sky_program_ = 0, ground_program_ = 0, shadow_program_ = 0;
  unsigned vao_ = 0, vbo_ = 0, ground_vao_ = 0, ground_vbo_ = 0, empty_vao_ = 0;
  unsigned draw_fbo_ = 0, draw_colour_ = 0, draw_depth_ = 0;  // multisampled when samples_ > 1
  unsigned resolve_fbo_ = 0, resolve_colour_ = 0;             // only when samples_ > 1
  std::vector<float> vertices_;  // scratch: 9 floats per vertex (position, normal, colour)
  bool alive_ = false;
};

}  // namespace quilt
