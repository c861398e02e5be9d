#include "systems/output/render_capture.hpp"

#include <algorithm>
#include <limits>

#include "quilt/components/render_surface.hpp"

namespace quilt {

namespace {

// Body colours by BodyId (sRGB): terracotta, teal, violet, ochre, slate blue, olive.
const Vec3 kPalette[] = {Vec3(0.86, 0.45, 0.25), Vec3(0.20, 0.62, 0.62), Vec3(0.58, 0.42, 0.75),
                         Vec3(0.85, 0.68, 0.24), Vec3(0.36, 0.48, 0.76), Vec3(0.52, 0.62, 0.28)};

}  // namespace

Vec3 RenderCapture::domain_colour(int d) {
  // Golden-angle hues: neighbouring ids get distant hues, and any count stays distinct.
  const double h = std::fmod(0.08 + 0.381966 * d, 1.0) * 6.0;
  const double s = d % 2 == 0 ? 0.55 : 0.40, v = d % 3 == 2 ? 0.70 : 0.85;
  const int i = static_cast<int>(h);
  const double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  switch (i % 6) {
    case 0: return {v, t, p};
    case 1: return {q, v, p};
    case 2: return {p, v, t};
    case 3: return {p, q, v};
    case 4: return {t, p, v};
    default: return {v, p, q};
  }
}

CaptureSettings capture_settings_from_scene(const SceneDesc& scene) {
  CaptureSettings cs;
  cs.render.width = scene.capture.width;
  cs.render.height = scene.capture.height;
  cs.render.msaa_samples = scene.capture.msaa;
  cs.render.ambient = scene.light.ambient;
  if (scene.light.has_direction) cs.render.light_dir_world = scene.light.direction;
  cs.ground = scene.capture.ground;
  if (scene.capture.has_ground_z) cs.ground_z = scene.capture.ground_z;
  cs.domain_colours = scene.capture.domain_colours;
  cs.highlight_coupling = scene.capture.highlight_coupling;
  if (scene.camera.given) {
    Camera c;
    c.position = scene.camera.position;
    c.target = scene.camera.target;
    c.up = scene.camera.up;
    c.fov_y_deg = scene.camera.fov_deg;
    cs.camera = c;
  }
  return cs;
}

Result<RenderCapture> RenderCapture::create(World& world, const CaptureSettings& settings) {
  auto context = EglContext::create(settings.render.width, settings.render.height);
  if (!context.ok()) return context.error();
  auto renderer = MeshRenderer::create(*context, settings.render);
  if (!renderer.ok()) return renderer.error();
  RenderCapture cap(std::move(context.value()), std::move(renderer.value()));

  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 hi = -lo;
  Mat3X x;
  cap.domain_colours_ = settings.domain_colours;
  cap.highlight_coupling_ = settings.highlight_coupling;
  const std::size_t bodies = static_cast<std::size_t>(world.body_count());
  cap.faces_.resize(bodies);
  cap.point_counts_.resize(bodies);
  cap.vertex_colours_.resize(bodies);
  cap.highlighted_.resize(bodies);
  for (BodyId b = 0; b < world.body_count(); ++b) {
    cap.colours_.push_back(kPalette[static_cast<std::size_t>(b) % std::size(kPalette)]);
    cap.set_surface(b, world.surface(b));
    world.surface_positions(b, x);
    if (x.cols() > 0) {
      lo = lo.cwiseMin(x.rowwise().minCoeff());
      hi = hi.cwiseMax(x.rowwise().maxCoeff());
    }
  }
  if (!(lo.x() <= hi.x())) lo = hi = Vec3::Zero();
  // Rigid scenery: a horizontal plane becomes the ground (its grid and shadows); the rest are
  // drawn as grey meshes. Planes are squares a few scene sizes across.
  std::optional<double> plane_ground;
  cap.plane_extent_ = std::max(4.0 * (hi - lo).norm(), 1.0);
  cap.plane_centre_ = 0.5 * (lo + hi);
  std::vector<std::array<int, 3>> tris;
  // Every live rigid body, added ones too (the scene's list holds only its own).
  for (RigidId r : world.rigid_ids()) {
    world.rigid_surface(r, x, tris, cap.plane_extent_, cap.plane_centre_);
    const RigidDesc& d = *world.rigid_desc(r);
    if (d.shape == RigidShape::Plane && d.normal.z() > 1.0 - 1e-9) {
      if (!plane_ground) plane_ground = d.offset;
      continue;
    }
    cap.rigid_ids_.push_back(r);
    cap.rigid_faces_.push_back(tris);
    cap.rigid_point_counts_.push_back(static_cast<int>(x.cols()));
    if (d.shape != RigidShape::Plane && x.cols() > 0) {
      lo = lo.cwiseMin(x.rowwise().minCoeff());
      hi = hi.cwiseMax(x.rowwise().maxCoeff());
    }
  }
  if (settings.ground) cap.ground_z_ = settings.ground_z ? *settings.ground_z : plane_ground ? *plane_ground : lo.z();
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

void RenderCapture::set_surface(BodyId b, const RenderSurface& surf) {
  const std::size_t i = static_cast<std::size_t>(b);
  faces_.at(i) = surf.triangles;
  point_counts_.at(i) = surf.point_count;
  Mat3X vc;
  if (domain_colours_ && !surf.vertex_domain.empty()) {
    vc.resize(3, surf.point_count);
    for (int k = 0; k < surf.point_count; ++k) vc.col(k) = domain_colour(surf.vertex_domain[k]);
  }
  vertex_colours_.at(i) = std::move(vc);
  std::vector<int> hl;
  if (highlight_coupling_)
    for (std::size_t f = 0; f < surf.coupling_triangle.size(); ++f)
      if (surf.coupling_triangle[f]) hl.push_back(static_cast<int>(f));
  highlighted_.at(i) = std::move(hl);
}

void RenderCapture::rigid_positions(const World& world, std::vector<Mat3X>& out) const {
  std::vector<std::array<int, 3>> tris;
  for (int r : rigid_ids_) {
    out.emplace_back();
    world.rigid_surface(r, out.back(), tris, plane_extent_, plane_centre_);
  }
}

Result<RgbImage> RenderCapture::render(const World& world) {
  std::vector<Mat3X> positions(static_cast<std::size_t>(world.body_count()));
  for (BodyId b = 0; b < world.body_count(); ++b) world.surface_positions(b, positions[b]);
  rigid_positions(world, positions);
  return render(positions);
}

Result<RgbImage> RenderCapture::render(const std::vector<Mat3X>& positions) {
  if (positions.size() != faces_.size() + rigid_faces_.size())
    return Error{"", 0, "", "capture: " + std::to_string(positions.size()) + " position sets for " +
                                std::to_string(faces_.size()) + " bodies and " +
                                std::to_string(rigid_faces_.size()) + " rigid bodies"};
  if (auto st = context_.make_current(); !st.ok()) return st.error();
  FrameDesc frame;
  frame.camera = camera_;
  frame.ground_z = ground_z_;
  for (std::size_t b = 0; b < faces_.size(); ++b) {
    if (positions[b].cols() != point_counts_[b])
      return Error{"", 0, "", "capture: body " + std::to_string(b) + " has " +
                                  std::to_string(positions[b].cols()) + " surface positions for " +
                                  std::to_string(point_counts_[b]) + " surface vertices"};
    SurfaceView view;
    view.positions = &positions[b];
    view.faces = &faces_[b];
    view.colour = colours_[b];
    if (vertex_colours_[b].cols() > 0) view.vertex_colours = &vertex_colours_[b];
    if (!highlighted_[b].empty()) view.highlighted = &highlighted_[b];
    frame.surfaces.push_back(view);
  }
  for (std::size_t r = 0; r < rigid_faces_.size(); ++r) {
    const Mat3X& x = positions[faces_.size() + r];
    if (x.cols() != rigid_point_counts_[r])
      return Error{"", 0, "", "capture: rigid body " + std::to_string(rigid_ids_[r]) + " has " +
                                  std::to_string(x.cols()) + " positions for " + std::to_string(rigid_point_counts_[r])};
    SurfaceView view;
    view.positions = &x;
    view.faces = &rigid_faces_[r];
    view.colour = Vec3(0.62, 0.63, 0.66);
    frame.surfaces.push_back(view);
  }
  return renderer_.render(frame);
}

}  // namespace quilt
