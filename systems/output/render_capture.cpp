#include "systems/output/render_capture.hpp"

#include <limits>

#include "components/tet_mesh.hpp"
#include "engine/ecs/registry.hpp"
#include "engine/render/boundary_faces.hpp"

namespace quilt {

namespace {

// Body colours by BodyId (sRGB): terracotta, teal, violet, ochre, slate blue, olive.
const Vec3 kPalette[] = {Vec3(0.86, 0.45, 0.25), Vec3(0.20, 0.62, 0.62), Vec3(0.58, 0.42, 0.75),
                         Vec3(0.85, 0.68, 0.24), Vec3(0.36, 0.48, 0.76), Vec3(0.52, 0.62, 0.28)};

}  // namespace

Result<RenderCapture> RenderCapture::create(World& world, const CaptureSettings& settings) {
  auto context = EglContext::create(settings.render.width, settings.render.height);
  if (!context.ok()) return context.error();
  auto renderer = MeshRenderer::create(*context, settings.render);
  if (!renderer.ok()) return renderer.error();
  RenderCapture cap(std::move(context.value()), std::move(renderer.value()));

  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 hi = -lo;
  for (BodyId b = 0; b < world.body_count(); ++b) {
    const TetMesh& mesh = world.registry().get<TetMesh>(world.entity(b));
    cap.faces_.push_back(compute_boundary_faces(mesh));
    cap.vertex_counts_.push_back(mesh.vertex_count());
    cap.colours_.push_back(kPalette[static_cast<std::size_t>(b) % std::size(kPalette)]);
    if (mesh.vertex_count() > 0) {
      lo = lo.cwiseMin(mesh.rest_positions.rowwise().minCoeff());
      hi = hi.cwiseMax(mesh.rest_positions.rowwise().maxCoeff());
    }
  }
  if (!(lo.x() <= hi.x())) lo = hi = Vec3::Zero();
  if (settings.ground) cap.ground_z_ = settings.ground_z ? *settings.ground_z : lo.z();
  if (settings.camera) cap.camera_ = *settings.camera;
  else cap.frame(lo, hi);
  return cap;
}

RenderCapture::~RenderCapture() {
  // The renderer deletes its GL objects in the context that made them.
  (void)context_.make_current();
}

void RenderCapture::frame(const Vec3& lo, const Vec3& hi) {
  const auto& s = renderer_.settings();
  camera_ = frame_bounds(lo, hi, static_cast<double>(s.width) / s.height, camera_.fov_y_deg);
}

void RenderCapture::set_body_colour(BodyId body, const Vec3& srgb) { colours_.at(body) = srgb; }

Result<RgbImage> RenderCapture::render(const World& world) {
  std::vector<Mat3X> positions;
  positions.reserve(static_cast<std::size_t>(world.body_count()));
  for (BodyId b = 0; b < world.body_count(); ++b) positions.push_back(world.positions(b));
  return render(positions);
}

Result<RgbImage> RenderCapture::render(const std::vector<Mat3X>& positions) {
  if (positions.size() != faces_.size())
    return Error{"", 0, "", "capture: " + std::to_string(positions.size()) + " position sets for " +
                                std::to_string(faces_.size()) + " bodies"};
  if (auto st = context_.make_current(); !st.ok()) return st.error();
  FrameDesc frame;
  frame.camera = camera_;
  frame.ground_z = ground_z_;
  for (std::size_t b = 0; b < faces_.size(); ++b) {
    if (positions[b].cols() != vertex_counts_[b])
      return Error{"", 0, "", "capture: body " + std::to_string(b) + " has " +
                                  std::to_string(positions[b].cols()) + " positions for " +
                                  std::to_string(vertex_counts_[b]) + " vertices"};
    SurfaceView view;
    view.positions = &positions[b];
    view.faces = &faces_[b];
    view.colour = colours_[b];
    frame.surfaces.push_back(view);
  }
  return renderer_.render(frame);
}

}  // namespace quilt
