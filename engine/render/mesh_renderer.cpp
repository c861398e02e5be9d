#include "quilt/engine/render/mesh_renderer.hpp"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <Eigen/Dense>  // cross products, 4×4 inverse

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <utility>

namespace quilt {

namespace {

using Mat4f = Eigen::Matrix4f;

constexpr double kPi = 3.14159265358979323846;
constexpr double kCreaseCos = 0.82;  // cos 35°: smooth shading below, a hard edge above

// --- shaders (GLSL 3.30 core; colours arrive in sRGB, lighting is done in linear) ----------

constexpr const char* kSurfaceVs = R"(#version 330 core
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec3 a_colour;
uniform mat4 u_vp;
out vec3 v_pos;
out vec3 v_normal;
out vec3 v_colour;
void main() {
  v_pos = a_pos;
  v_normal = a_normal;
  v_colour = a_colour;
  gl_Position = u_vp * vec4(a_pos, 1.0);
}
)";

constexpr const char* kSurfaceFs = R"(#version 330 core
in vec3 v_pos;
in vec3 v_normal;
in vec3 v_colour;
uniform vec3 u_eye;
uniform vec3 u_light;
uniform float u_ambient;
uniform vec3 u_sky;
uniform vec3 u_ground;
out vec4 o_colour;
vec3 lin(vec3 c) { return pow(max(c, vec3(0.0)), vec3(2.2)); }
void main() {
  vec3 n = normalize(v_normal);
  if (!gl_FrontFacing) n = -n;  // inside faces of a torn or inverted surface stay lit
  vec3 v = normalize(u_eye - v_pos);
  vec3 l = normalize(u_light);
  vec3 h = normalize(l + v);
  float diffuse = max(dot(n, l), 0.0);
  float specular = diffuse > 0.0 ? 0.30 * pow(max(dot(n, h), 0.0), 64.0) : 0.0;
  vec3 ambient = u_ambient * mix(lin(u_ground), lin(u_sky), 0.5 + 0.5 * n.z);
  vec3 c = lin(v_colour) * (ambient + 0.85 * diffuse) + vec3(specular);
  o_colour = vec4(pow(c, vec3(1.0 / 2.2)), 1.0);
}
)";

// Planar shadow: the surface squashed onto the ground along the key light.
constexpr const char* kShadowVs = R"(#version 330 core
layout(location = 0) in vec3 a_pos;
uniform mat4 u_vp;
uniform vec3 u_light;
uniform float u_ground_z;
void main() {
  float above = max(a_pos.z - u_ground_z, 0.0);
  vec3 p = a_pos - u_light * (above / u_light.z);
  p.z = u_ground_z;
  gl_Position = u_vp * vec4(p, 1.0);
}
)";

constexpr const char* kShadowFs = R"(#version 330 core
out vec4 o_colour;
void main() { o_colour = vec4(0.0, 0.0, 0.0, 0.28); }
)";

constexpr const char* kSkyVs = R"(#version 330 core
out vec2 v_ndc;
void main() {
  vec2 p = vec2(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0);
  v_ndc = p;
  gl_Position = vec4(p, 0.999, 1.0);
}
)";

constexpr const char* kSkyFs = R"(#version 330 core
in vec2 v_ndc;
uniform mat4 u_inv_vp;
uniform vec3 u_eye;
uniform vec3 u_zenith;
uniform vec3 u_horizon;
out vec4 o_colour;
void main() {
  vec4 far = u_inv_vp * vec4(v_ndc, 1.0, 1.0);
  vec3 dir = normalize(far.xyz / far.w - u_eye);
  float t = clamp(dir.z, -1.0, 1.0);
  vec3 c = t >= 0.0 ? mix(u_horizon, u_zenith, pow(t, 0.55))
                    : mix(u_horizon, u_horizon * 0.85, clamp(-t * 4.0, 0.0, 1.0));
  o_colour = vec4(c, 1.0);
}
)";

constexpr const char* kGroundVs = R"(#version 330 core
layout(location = 0) in vec3 a_pos;
uniform mat4 u_vp;
out vec3 v_pos;
void main() {
  v_pos = a_pos;
  gl_Position = u_vp * vec4(a_pos, 1.0);
}
)";

constexpr const char* kGroundFs = R"(#version 330 core
in vec3 v_pos;
uniform vec2 u_centre;
uniform float u_half;
uniform float u_spacing;
uniform vec3 u_base;
uniform vec3 u_grid;
uniform vec3 u_horizon;
uniform vec3 u_light;
uniform float u_ambient;
out vec4 o_colour;
vec3 lin(vec3 c) { return pow(max(c, vec3(0.0)), vec3(2.2)); }
// Anti-aliased grid lines: 1 on a line, 0 between, thinned out where they get denser than
// a pixel so the far field does not moire.
float grid(vec2 c, float width) {
  vec2 w = fwidth(c);
  vec2 g = abs(fract(c - 0.5) - 0.5) / max(w, vec2(1e-6)) / width;
  float line = 1.0 - min(min(g.x, g.y), 1.0);
  return line * clamp(1.5 - 2.0 * max(w.x, w.y), 0.0, 1.0);
}
void main() {
  vec2 c = v_pos.xy / u_spacing;
  float line = max(0.45 * grid(c, 1.0), grid(c / 5.0, 1.5));
  vec3 col = lin(u_base) * (u_ambient + 0.85 * max(normalize(u_light).z, 0.0));
  col = mix(col, lin(u_grid), line * 0.7);
  float d = length(v_pos.xy - u_centre) / u_half;
  col = mix(col, lin(u_horizon), smoothstep(0.35, 1.0, d));
  o_colour = vec4(pow(col, vec3(1.0 / 2.2)), 1.0);
}
)";

Result<GLuint> compile(GLenum type, const char* source, const char* name) {
  GLuint s = glCreateShader(type);
  glShaderSource(s, 1, &source, nullptr);
  glCompileShader(s);
  GLint ok = 0;
  glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048] = {};
    glGetShaderInfoLog(s, sizeof log, nullptr, log);
    glDeleteShader(s);
    return Error{"", 0, "", std::string("renderer: shader '") + name + "' does not compile: " + log};
  }
  return s;
}

Result<GLuint> link(const char* vs, const char* fs, const char* name) {
  auto v = compile(GL_VERTEX_SHADER, vs, name);
  if (!v.ok()) return v.error();
  auto f = compile(GL_FRAGMENT_SHADER, fs, name);
  if (!f.ok()) {
    glDeleteShader(*v);
    return f.error();
  }
  GLuint p = glCreateProgram();
  glAttachShader(p, *v);
  glAttachShader(p, *f);
  glLinkProgram(p);
  glDeleteShader(*v);
  glDeleteShader(*f);
  GLint ok = 0;
  glGetProgramiv(p, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048] = {};
    glGetProgramInfoLog(p, sizeof log, nullptr, log);
    glDeleteProgram(p);
    return Error{"", 0, "", std::string("renderer: program '") + name + "' does not link: " + log};
  }
  return p;
}

GLint loc(GLuint program, const char* name) { return glGetUniformLocation(program, name); }
void set(GLuint p, const char* n, const Vec3& v) {
  glUniform3f(loc(p, n), static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z()));
}
void set(GLuint p, const char* n, double v) { glUniform1f(loc(p, n), static_cast<float>(v)); }
void set(GLuint p, const char* n, const Mat4f& m) {
  glUniformMatrix4fv(loc(p, n), 1, GL_FALSE, m.data());  // Eigen is column-major, as GL
}

Mat4f look_at(const Vec3& eye, const Vec3& target, const Vec3& up) {
  const Vec3 f = (target - eye).normalized();
  Vec3 s = f.cross(up);
  if (s.norm() < 1e-9) s = f.cross(std::abs(f.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY());
  s.normalize();
  const Vec3 u = s.cross(f);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<1, 3>(0, 0) = s.transpose();
  m.block<1, 3>(1, 0) = u.transpose();
  m.block<1, 3>(2, 0) = -f.transpose();
  m(0, 3) = -s.dot(eye);
  m(1, 3) = -u.dot(eye);
  m(2, 3) = f.dot(eye);
  return m.cast<float>();
}

Mat4f perspective(double fov_y_deg, double aspect, double near, double far) {
  const double t = 1.0 / std::tan(0.5 * fov_y_deg * kPi / 180.0);
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m(0, 0) = t / aspect;
  m(1, 1) = t;
  m(2, 2) = (far + near) / (near - far);
  m(2, 3) = 2.0 * far * near / (near - far);
  m(3, 2) = -1.0;
  return m.cast<float>();
}

// 1, 2 or 5 × 10^k, the nearest at or below x.
double nice_step(double x) {
  const double p = std::pow(10.0, std::floor(std::log10(x)));
  const double m = x / p;
  return p * (m >= 5.0 ? 5.0 : (m >= 2.0 ? 2.0 : 1.0));
}

Error gl_failure(const char* what, GLenum e) {
  char buf[64];
  std::snprintf(buf, sizeof buf, " (GL error 0x%04X)", static_cast<unsigned>(e));
  return Error{"", 0, "", std::string("renderer: ") + what + buf};
}

}  // namespace

Camera frame_bounds(const Vec3& lo, const Vec3& hi, double aspect, double fov_y_deg) {
  const double az = -60.0 * kPi / 180.0, el = 25.0 * kPi / 180.0;
  const Vec3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));  // to eye
  const Vec3 centre = 0.5 * (lo + hi);
  const Vec3 right = (-d).cross(Vec3::UnitZ()).normalized();
  const Vec3 up = right.cross(-d);
  const double margin = 0.92;
  const double tan_y = std::tan(0.5 * fov_y_deg * kPi / 180.0) * margin;
  const double tan_x = std::tan(0.5 * fov_y_deg * kPi / 180.0) * aspect * margin;
  // For each corner c (relative to the centre) the eye distance D must satisfy
  // |c·right| ≤ (D − c·d)·tan_x and |c·up| ≤ (D − c·d)·tan_y.
  double dist = 1e-3;
  for (int i = 0; i < 8; ++i) {
    const Vec3 c = Vec3(i & 1 ? hi.x() : lo.x(), i & 2 ? hi.y() : lo.y(), i & 4 ? hi.z() : lo.z()) - centre;
    dist = std::max(dist, c.dot(d) + std::abs(c.dot(right)) / tan_x);
    dist = std::max(dist, c.dot(d) + std::abs(c.dot(up)) / tan_y);
  }
  Camera cam;
  cam.target = centre;
  cam.position = centre + dist * d;
  cam.up = Vec3::UnitZ();
  cam.fov_y_deg = fov_y_deg;
  return cam;
}

Result<MeshRenderer> MeshRenderer::create(const EglContext& context, const RenderSettings& settings) {
  if (settings.width <= 0 || settings.height <= 0)
    return Error{"", 0, "", "renderer: image size must be positive"};
  if (auto st = context.make_current(); !st.ok()) return st.error();
  while (glGetError() != GL_NO_ERROR) {
  }
  GLint max_size = 0, max_samples = 0;
  glGetIntegerv(GL_MAX_RENDERBUFFER_SIZE, &max_size);
  glGetIntegerv(GL_MAX_SAMPLES, &max_samples);
  if (settings.width > max_size || settings.height > max_size)
    return Error{"", 0, "", "renderer: " + std::to_string(settings.width) + " × " +
                                std::to_string(settings.height) + " exceeds GL_MAX_RENDERBUFFER_SIZE " +
                                std::to_string(max_size)};

  MeshRenderer r;
  r.settings_ = settings;
  r.alive_ = true;  // from here on release() cleans up whatever was created
  r.samples_ = std::max(1, std::min(settings.msaa_samples, static_cast<int>(max_samples)));

  auto surface = link(kSurfaceVs, kSurfaceFs, "surface");
  if (!surface.ok()) return surface.error();
  r.surface_program_ = *surface;
  auto sky = link(kSkyVs, kSkyFs, "sky");
  if (!sky.ok()) return sky.error();
  r.sky_program_ = *sky;
  auto ground = link(kGroundVs, kGroundFs, "ground");
  if (!ground.ok()) return ground.error();
  r.ground_program_ = *ground;
  auto shadow = link(kShadowVs, kShadowFs, "shadow");
  if (!shadow.ok()) return shadow.error();
  r.shadow_program_ = *shadow;

  glGenVertexArrays(1, &r.vao_);
  glGenBuffers(1, &r.vbo_);
  glBindVertexArray(r.vao_);
  glBindBuffer(GL_ARRAY_BUFFER, r.vbo_);
  constexpr GLsizei stride = 9 * sizeof(float);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(0));
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(3 * sizeof(float)));
  glEnableVertexAttribArray(2);
  glVertexAttribPointer(2, 3, GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(6 * sizeof(float)));
  glGenVertexArrays(1, &r.ground_vao_);
  glGenBuffers(1, &r.ground_vbo_);
  glBindVertexArray(r.ground_vao_);
  glBindBuffer(GL_ARRAY_BUFFER, r.ground_vbo_);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 3 * sizeof(float), reinterpret_cast<void*>(0));
  glGenVertexArrays(1, &r.empty_vao_);
  glBindVertexArray(0);

  // Draw target: multisampled when samples_ > 1 (then resolved by a blit), else read directly.
  auto make_fbo = [&](unsigned& fbo, unsigned& colour, unsigned* depth, int samples) {
    glGenFramebuffers(1, &fbo);
    glBindFramebuffer(GL_FRAMEBUFFER, fbo);
    glGenRenderbuffers(1, &colour);
    glBindRenderbuffer(GL_RENDERBUFFER, colour);
    glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples > 1 ? samples : 0, GL_RGBA8,
                                     settings.width, settings.height);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, colour);
    if (depth) {
      glGenRenderbuffers(1, depth);
      glBindRenderbuffer(GL_RENDERBUFFER, *depth);
      glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples > 1 ? samples : 0,
                                       GL_DEPTH24_STENCIL8, settings.width, settings.height);
      glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_STENCIL_ATTACHMENT, GL_RENDERBUFFER, *depth);
    }
    return glCheckFramebufferStatus(GL_FRAMEBUFFER);
  };
  GLenum status = make_fbo(r.draw_fbo_, r.draw_colour_, &r.draw_depth_, r.samples_);
  if (status != GL_FRAMEBUFFER_COMPLETE && r.samples_ > 1) {
    // Some drivers refuse a multisampled depth-stencil format: fall back to no MSAA.
    glDeleteFramebuffers(1, &r.draw_fbo_);
    glDeleteRenderbuffers(1, &r.draw_colour_);
    glDeleteRenderbuffers(1, &r.draw_depth_);
    r.draw_fbo_ = r.draw_colour_ = r.draw_depth_ = 0;
    r.samples_ = 1;
    status = make_fbo(r.draw_fbo_, r.draw_colour_, &r.draw_depth_, 1);
  }
  if (status != GL_FRAMEBUFFER_COMPLETE) return gl_failure("draw framebuffer incomplete", status);
  if (r.samples_ > 1) {
    status = make_fbo(r.resolve_fbo_, r.resolve_colour_, nullptr, 1);
    if (status != GL_FRAMEBUFFER_COMPLETE) return gl_failure("resolve framebuffer incomplete", status);
  }
  glBindFramebuffer(GL_FRAMEBUFFER, 0);
  if (GLenum e = glGetError(); e != GL_NO_ERROR) return gl_failure("setup failed", e);
  return r;
}

MeshRenderer::MeshRenderer(MeshRenderer&& o) noexcept { *this = std::move(o); }

MeshRenderer& MeshRenderer::operator=(MeshRenderer&& o) noexcept {
  if (this != &o) {
    release();
    settings_ = o.settings_;
    samples_ = o.samples_;
    surface_program_ = std::exchange(o.surface_program_, 0);
    sky_program_ = std::exchange(o.sky_program_, 0);
    ground_program_ = std::exchange(o.ground_program_, 0);
    shadow_program_ = std::exchange(o.shadow_program_, 0);
    vao_ = std::exchange(o.vao_, 0);
    vbo_ = std::exchange(o.vbo_, 0);
    ground_vao_ = std::exchange(o.ground_vao_, 0);
    ground_vbo_ = std::exchange(o.ground_vbo_, 0);
    empty_vao_ = std::exchange(o.empty_vao_, 0);
    draw_fbo_ = std::exchange(o.draw_fbo_, 0);
    draw_colour_ = std::exchange(o.draw_colour_, 0);
    draw_depth_ = std::exchange(o.draw_depth_, 0);
    resolve_fbo_ = std::exchange(o.resolve_fbo_, 0);
    resolve_colour_ = std::exchange(o.resolve_colour_, 0);
    vertices_ = std::move(o.vertices_);
    alive_ = std::exchange(o.alive_, false);
  }
  return *this;
}

MeshRenderer::~MeshRenderer() { release(); }

void MeshRenderer::release() {
  if (!alive_) return;
  // Deleting name 0 is a no-op in GL, so partially created renderers release cleanly.
  for (GLuint p : {surface_program_, sky_program_, ground_program_, shadow_program_})
    if (p) glDeleteProgram(p);
  GLuint vaos[] = {vao_, ground_vao_, empty_vao_};
  glDeleteVertexArrays(3, vaos);
  GLuint buffers[] = {vbo_, ground_vbo_};
  glDeleteBuffers(2, buffers);
  GLuint fbos[] = {draw_fbo_, resolve_fbo_};
  glDeleteFramebuffers(2, fbos);
  GLuint rbs[] = {draw_colour_, draw_depth_, resolve_colour_};
  glDeleteRenderbuffers(3, rbs);
  alive_ = false;
}

Result<RgbImage> MeshRenderer::render(const FrameDesc& frame) {
  if (!alive_) return Error{"", 0, "", "renderer: moved from"};
  const int w = settings_.width, h = settings_.height;

  // --- validate, and find the scene's bounding sphere (for clip planes and the ground) ----
  Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300);
  std::size_t triangles = 0;
  for (std::size_t s = 0; s < frame.surfaces.size(); ++s) {
    const SurfaceView& sv = frame.surfaces[s];
    if (!sv.positions || !sv.faces) return Error{"", 0, "", "renderer: surface without positions or faces"};
    const Mat3X& x = *sv.positions;
    if (!x.allFinite())
      return Error{"", 0, "", "renderer: surface " + std::to_string(s) + " has non-finite positions"};
    if (sv.vertex_colours && sv.vertex_colours->cols() != x.cols())
      return Error{"", 0, "", "renderer: surface " + std::to_string(s) + " has " +
                                  std::to_string(sv.vertex_colours->cols()) + " vertex colours for " +
                                  std::to_string(x.cols()) + " vertices"};
    for (const auto& f : *sv.faces)
      for (int v : f)
        if (v < 0 || v >= x.cols())
          return Error{"", 0, "", "renderer: surface " + std::to_string(s) + " face index " +
                                      std::to_string(v) + " out of range"};
    if (sv.highlighted)
      for (int t : *sv.highlighted)
        if (t < 0 || static_cast<std::size_t>(t) >= sv.faces->size())
          return Error{"", 0, "", "renderer: highlighted triangle " + std::to_string(t) + " out of range"};
    if (x.cols() > 0) {
      lo = lo.cwiseMin(x.rowwise().minCoeff());
      hi = hi.cwiseMax(x.rowwise().maxCoeff());
    }
    triangles += sv.faces->size();
  }
  if (lo.x() > hi.x()) lo = hi = frame.camera.target;
  const Vec3 centre = 0.5 * (lo + hi);
  const double radius = std::max(0.5 * (hi - lo).norm(), 1e-3);
  const Camera& cam = frame.camera;
  if (!cam.position.allFinite() || !cam.target.allFinite() || (cam.position - cam.target).norm() < 1e-12)
    return Error{"", 0, "", "renderer: camera position and target must be finite and distinct"};

  // --- build the vertex stream: 3 vertices per triangle, smooth normals per mesh vertex ----
  vertices_.resize(triangles * 3 * 9);
  std::size_t k = 0;
  Mat3X normals;
  std::vector<char> marked;
  for (const SurfaceView& sv : frame.surfaces) {
    const Mat3X& x = *sv.positions;
    normals.setZero(3, x.cols());
    for (const auto& f : *sv.faces) {
      const Vec3 n = (x.col(f[1]) - x.col(f[0])).cross(x.col(f[2]) - x.col(f[0]));  // area-weighted
      for (int v : f) normals.col(v) += n;
    }
    for (Eigen::Index v = 0; v < normals.cols(); ++v) {
      const double len = normals.col(v).norm();
      normals.col(v) = len > 0 ? Vec3(normals.col(v) / len) : Vec3::UnitZ();
    }
    marked.assign(sv.faces->size(), 0);
    if (sv.highlighted)
      for (int t : *sv.highlighted) marked[static_cast<std::size_t>(t)] = 1;
    for (std::size_t t = 0; t < sv.faces->size(); ++t) {
      const auto& f = (*sv.faces)[t];
      Vec3 face_normal = (x.col(f[1]) - x.col(f[0])).cross(x.col(f[2]) - x.col(f[0]));
      face_normal = face_normal.norm() > 0 ? Vec3(face_normal.normalized()) : Vec3::UnitZ();
      for (int v : f) {
        const Vec3 c = marked[t] ? sv.highlight_colour
                                 : (sv.vertex_colours ? Vec3(sv.vertex_colours->col(v)) : sv.colour);
        // Crease: where the smooth normal is far from this face's (a box edge or corner),
        // the corner takes the face normal, so sharp edges stay sharp.
        const Vec3 n = normals.col(v).dot(face_normal) > kCreaseCos ? Vec3(normals.col(v)) : face_normal;
        float* o = vertices_.data() + k;
        for (int i = 0; i < 3; ++i) {
          o[i] = static_cast<float>(x(i, v));
          o[3 + i] = static_cast<float>(n(i));
          o[6 + i] = static_cast<float>(c(i));
        }
        k += 9;
      }
    }
  }

  // --- matrices and lights -------------------------------------------------------------------
  const double dist = (cam.position - centre).norm();
  const double ground_half = 6.0 * radius;
  const double far = dist + radius + 1.5 * ground_half;
  const double near = std::max({0.5 * (dist - radius), 1e-3 * far, 1e-4});
  const Mat4f view = look_at(cam.position, cam.target, cam.up);
  const Mat4f proj = perspective(cam.fov_y_deg, static_cast<double>(w) / h, near, far);
  const Mat4f vp = proj * view;
  const Mat4f inv_vp = vp.inverse();
  // Key light: fixed relative to the camera (camera-space x right, y up, z back).
  const Eigen::Matrix3d cam_to_world = view.block<3, 3>(0, 0).cast<double>().transpose();
  const Vec3 light = settings_.light_dir_world ? settings_.light_dir_world->normalized()
                                               : (cam_to_world * settings_.light_dir_camera).normalized();

  glBindFramebuffer(GL_FRAMEBUFFER, draw_fbo_);
  glViewport(0, 0, w, h);
  if (samples_ > 1) glEnable(GL_MULTISAMPLE);
  glClearColor(0.f, 0.f, 0.f, 1.f);
  glClearDepth(1.0);
  glClearStencil(0);
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT | GL_STENCIL_BUFFER_BIT);

  // Sky: behind everything, no depth.
  glDisable(GL_DEPTH_TEST);
  glDepthMask(GL_FALSE);
  glUseProgram(sky_program_);
  set(sky_program_, "u_inv_vp", inv_vp);
  set(sky_program_, "u_eye", cam.position);
  set(sky_program_, "u_zenith", settings_.sky_zenith);
  set(sky_program_, "u_horizon", settings_.sky_horizon);
  glBindVertexArray(empty_vao_);
  glDrawArrays(GL_TRIANGLES, 0, 3);

  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  glDepthMask(GL_TRUE);
  if (frame.ground_z) {
    const double gz = *frame.ground_z;
    const double spacing = frame.grid_spacing > 0 ? frame.grid_spacing : nice_step(radius / 2.0);
    const float cx = static_cast<float>(centre.x()), cy = static_cast<float>(centre.y());
    const float g = static_cast<float>(ground_half), z = static_cast<float>(gz);
    const float quad[] = {cx - g, cy - g, z, cx + g, cy - g, z, cx + g, cy + g, z,
                          cx - g, cy - g, z, cx + g, cy + g, z, cx - g, cy + g, z};
    glBindVertexArray(ground_vao_);
    glBindBuffer(GL_ARRAY_BUFFER, ground_vbo_);
    glBufferData(GL_ARRAY_BUFFER, sizeof quad, quad, GL_DYNAMIC_DRAW);
    glUseProgram(ground_program_);
    set(ground_program_, "u_vp", vp);
    glUniform2f(loc(ground_program_, "u_centre"), cx, cy);
    set(ground_program_, "u_half", ground_half);
    set(ground_program_, "u_spacing", spacing);
    set(ground_program_, "u_base", settings_.ground_colour);
    set(ground_program_, "u_grid", settings_.grid_colour);
    set(ground_program_, "u_horizon", settings_.sky_horizon);
    set(ground_program_, "u_light", light);
    set(ground_program_, "u_ambient", settings_.ambient);
    glEnable(GL_POLYGON_OFFSET_FILL);
    glPolygonOffset(1.0f, 4.0f);
    glDrawArrays(GL_TRIANGLES, 0, 6);
    glDisable(GL_POLYGON_OFFSET_FILL);
  }

  if (triangles > 0) {
    glBindVertexArray(vao_);
    glBindBuffer(GL_ARRAY_BUFFER, vbo_);
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(vertices_.size() * sizeof(float)),
                 vertices_.data(), GL_STREAM_DRAW);
    const GLsizei count = static_cast<GLsizei>(triangles * 3);
    // Planar shadow on the ground, each pixel darkened once (stencil), when the key light
    // comes from above.
    if (frame.ground_z && light.z() > 0.2) {
      glUseProgram(shadow_program_);
      set(shadow_program_, "u_vp", vp);
      set(shadow_program_, "u_light", light);
      set(shadow_program_, "u_ground_z", *frame.ground_z);
      glEnable(GL_BLEND);
      glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
      glEnable(GL_STENCIL_TEST);
      glStencilFunc(GL_EQUAL, 0, 0xFF);
      glStencilOp(GL_KEEP, GL_KEEP, GL_INCR);
      glDepthMask(GL_FALSE);
      glDepthFunc(GL_LEQUAL);
      glDrawArrays(GL_TRIANGLES, 0, count);
      glDepthFunc(GL_LESS);
      glDepthMask(GL_TRUE);
      glDisable(GL_STENCIL_TEST);
      glDisable(GL_BLEND);
    }
    glUseProgram(surface_program_);
    set(surface_program_, "u_vp", vp);
    set(surface_program_, "u_eye", cam.position);
    set(surface_program_, "u_light", light);
    set(surface_program_, "u_ambient", settings_.ambient);
    set(surface_program_, "u_sky", settings_.sky_zenith);
    set(surface_program_, "u_ground", settings_.ground_colour);
    glDrawArrays(GL_TRIANGLES, 0, count);
  }
  glBindVertexArray(0);

  // --- resolve and read back ----------------------------------------------------------------
  GLuint read_fbo = draw_fbo_;
  if (samples_ > 1) {
    glBindFramebuffer(GL_READ_FRAMEBUFFER, draw_fbo_);
    glBindFramebuffer(GL_DRAW_FRAMEBUFFER, resolve_fbo_);
    glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL_COLOR_BUFFER_BIT, GL_NEAREST);
    read_fbo = resolve_fbo_;
  }
  glBindFramebuffer(GL_READ_FRAMEBUFFER, read_fbo);
  glReadBuffer(GL_COLOR_ATTACHMENT0);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  RgbImage img;
  img.width = w;
  img.height = h;
  img.pixels.resize(static_cast<std::size_t>(w) * h * 3);
  std::vector<std::uint8_t> bottom_up(img.pixels.size());
  glReadPixels(0, 0, w, h, GL_RGB, GL_UNSIGNED_BYTE, bottom_up.data());
  glBindFramebuffer(GL_FRAMEBUFFER, 0);
  if (GLenum e = glGetError(); e != GL_NO_ERROR) return gl_failure("drawing the frame failed", e);
  const std::size_t row = static_cast<std::size_t>(w) * 3;
  for (int y = 0; y < h; ++y)
    std::memcpy(img.pixels.data() + y * row, bottom_up.data() + (h - 1 - y) * row, row);
  return img;
}

}  // namespace quilt
