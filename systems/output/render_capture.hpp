// RenderCapture: renders a World's bodies (each body's render surface at its current
// positions) headless to RGB8 images (DESIGN §3 capture). Owns the EGL context and renderer.
// Not a pipeline stage: it reads World state between steps and never writes it.
#pragma once
#include "quilt/components/render_surface.hpp"
#include <array>
#include <optional>
#include <vector>

#include "quilt/engine/error.hpp"
#include "quilt/engine/render/egl_context.hpp"
#include "quilt/engine/render/image.hpp"
#include "quilt/engine/render/mesh_renderer.hpp"
#include "quilt/world.hpp"

namespace quilt {

struct CaptureSettings {
  RenderSettings render;            ///< image size (pixels), MSAA, colours, light
  std::optional<double> ground_z;   ///< ground grid height (m); default: lowest rest z
  bool ground = true;               ///< draw the ground grid at all
  std::optional<Camera> camera;     ///< default: frame_bounds of the rest meshes
  bool domain_colours = false;      ///< colour subspace bodies by domain (paper Fig. 4a)
  bool highlight_coupling = false;  ///< draw the faces of coupling elements in the highlight colour
};

/// The capture settings a scene's [camera], [light] and [capture] tables ask for.
CaptureSettings capture_settings_from_scene(const SceneDesc& scene);

/// Move-only. Thread-safety: create, render and destroy on one thread (the GL context's).
class RenderCapture {
 public:
  /// Creates the EGL context and renderer. An Error whose message starts with "EGL:" means no
  /// headless GL is available.
  static Result<RenderCapture> create(World& world, const CaptureSettings& settings);
  RenderCapture(RenderCapture&&) noexcept = default;
  RenderCapture& operator=(RenderCapture&&) = delete;  // would free GL objects in the wrong order
  ~RenderCapture();

  /// The world's current state.
  Result<RgbImage> render(const World& world);
  /// Given surface positions, one (3 × World::surface(b).point_count) matrix per body in
  /// BodyId order (e.g. stored frames from World::surface_positions), then one per drawn
  /// rigid body (rigid_positions).
  Result<RgbImage> render(const std::vector<Mat3X>& surface_positions);
  /// Appends the current vertex positions of the drawn rigid bodies to `out`.
  void rigid_positions(const World& world, std::vector<Mat3X>& out) const;

  /// Points the camera at the box [lo, hi] (frame_bounds with the image's aspect ratio).
  void frame(const Vec3& lo, const Vec3& hi);
  void set_camera(const Camera& camera) { camera_ = camera; }
  const Camera& camera() const { return camera_; }
  void set_ground_z(std::optional<double> z) { ground_z_ = z; }
  std::optional<double> ground_z() const { return ground_z_; }
  /// Per-body sRGB colour (defaults from a fixed palette by BodyId).
  void set_body_colour(BodyId body, const Vec3& srgb);
  /// Draws body `b` with this surface from now on (its triangles changed: a cut).
  void set_surface(BodyId b, const RenderSurface& surface);
  /// The sRGB colour of domain d under domain_colours.
  static Vec3 domain_colour(int d);

  int body_count() const { return static_cast<int>(faces_.size()); }
  const std::vector<std::array<int, 3>>& faces(BodyId body) const { return faces_.at(body); }
  const EglContext& context() const { return context_; }
  const MeshRenderer& renderer() const { return renderer_; }

 private:
  RenderCapture(EglContext context, MeshRenderer renderer)
      : context_(std::move(context)), renderer_(std::move(renderer)) {}

  // Declared in this order so the renderer's GL objects go before the context.
  EglContext context_;
  MeshRenderer renderer_;
  std::vector<std::vector<std::array<int, 3>>> faces_;
  std::vector<int> point_counts_;
  std::vector<Vec3> colours_;
  std::vector<Mat3X> vertex_colours_;       // per body; empty: uniform colour
  std::vector<std::vector<int>> highlighted_;
  bool domain_colours_ = false, highlight_coupling_ = false;
  // Rigid scenery drawn as meshes (a horizontal plane is the ground grid instead).
  std::vector<int> rigid_ids_;
  std::vector<std::vector<std::array<int, 3>>> rigid_faces_;
  std::vector<int> rigid_point_counts_;
  double plane_extent_ = 10.0;
  Vec3 plane_centre_ = Vec3::Zero();
  Camera camera_;
  std::optional<double> ground_z_;
};

}  // namespace quilt
