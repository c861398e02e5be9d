#include "quilt/engine/render/egl_context.hpp"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <cstdio>
#include <cstring>
#include <map>
#include <mutex>
#include <utility>
#include <vector>

namespace quilt {

namespace {

bool has_extension(const char* list, const char* name) {
  if (!list) return false;
  const std::size_t n = std::strlen(name);
  for (const char* p = list; (p = std::strstr(p, name)) != nullptr; p += n)
    if ((p == list || p[-1] == ' ') && (p[n] == ' ' || p[n] == '\0')) return true;
  return false;
}

std::string egl_error_name(EGLint e) {
  switch (e) {
    case EGL_SUCCESS: return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS: return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    case EGL_BAD_SURFACE: return "EGL_BAD_SURFACE";
    default: return "EGL error 0x" + [&] {
      char buf[16];
      std::snprintf(buf, sizeof buf, "%04X", static_cast<unsigned>(e));
      return std::string(buf);
    }();
  }
}

Error egl_failure(const std::string& what) {
  return Error{"", 0, "", "EGL: " + what + " failed (" + egl_error_name(eglGetError()) + ")"};
}

// eglTerminate releases a display for every user in the process at once, so displays are
// reference-counted across EglContexts. When the last one goes the display is left
// initialised rather than terminated: Mesa unloads its driver on eglTerminate, which costs a
// reload per capture and strands the driver's process-lifetime allocations (LeakSanitizer
// reported 112 bytes in "<unknown module>" per test); resident, they stay reachable.
struct DisplayRefs {
  std::mutex mutex;
  std::map<EGLDisplay, int> count;
};
DisplayRefs& display_refs() {
  static DisplayRefs refs;
  return refs;
}
void acquire_display(EGLDisplay d) {
  auto& r = display_refs();
  std::lock_guard lock(r.mutex);
  ++r.count[d];
}
void release_display(EGLDisplay d) {
  auto& r = display_refs();
  std::lock_guard lock(r.mutex);
  if (--r.count[d] <= 0) r.count.erase(d);
}

struct Display {
  EGLDisplay display = EGL_NO_DISPLAY;
  std::string platform;
};

// Initialises the first display that works, in the order documented in the header.
Result<Display> open_display() {
  std::string tried;
  const char* client_ext = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  auto get_platform_display = reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(
      eglGetProcAddress("eglGetPlatformDisplayEXT"));
  auto try_init = [&](EGLDisplay d, const char* name) -> bool {
    if (d == EGL_NO_DISPLAY) {
      tried += std::string(tried.empty() ? "" : "; ") + name + ": no display";
      return false;
    }
    EGLint major = 0, minor = 0;
    if (eglInitialize(d, &major, &minor) == EGL_TRUE) return true;
    tried += std::string(tried.empty() ? "" : "; ") + name + ": eglInitialize " +
             egl_error_name(eglGetError());
    return false;
  };

  if (get_platform_display && has_extension(client_ext, "EGL_MESA_platform_surfaceless")) {
    EGLDisplay d = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    if (try_init(d, "surfaceless")) return Display{d, "surfaceless"};
  }
  auto query_devices =
      reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(eglGetProcAddress("eglQueryDevicesEXT"));
  if (get_platform_display && query_devices && has_extension(client_ext, "EGL_EXT_platform_device")) {
    EGLint n = 0;
    if (query_devices(0, nullptr, &n) == EGL_TRUE && n > 0) {
      std::vector<EGLDeviceEXT> devices(static_cast<std::size_t>(n));
      if (query_devices(n, devices.data(), &n) == EGL_TRUE) {
        for (EGLint i = 0; i < n; ++i) {
          EGLDisplay d = get_platform_display(EGL_PLATFORM_DEVICE_EXT, devices[i], nullptr);
          if (try_init(d, "device")) return Display{d, "device"};
        }
      }
    }
  }
  EGLDisplay d = eglGetDisplay(EGL_DEFAULT_DISPLAY);
  if (try_init(d, "default")) return Display{d, "default"};
  return Error{"", 0, "", "EGL: no usable display (" + (tried.empty() ? std::string("none found") : tried) +
                              "); is libegl-mesa0 installed?"};
}

}  // namespace

Result<EglContext> EglContext::create(int width, int height) {
  if (width <= 0 || height <= 0)
    return Error{"", 0, "", "EGL: image size must be positive, got " + std::to_string(width) +
                                " × " + std::to_string(height)};
  auto disp = open_display();
  if (!disp.ok()) return disp.error();
  EglContext ctx;
  ctx.display_ = disp->display;
  ctx.platform_ = disp->platform;
  ctx.width_ = width;
  ctx.height_ = height;
  acquire_display(disp->display);  // released by ~EglContext from here on
  EGLDisplay dpy = disp->display;

  if (eglBindAPI(EGL_OPENGL_API) != EGL_TRUE) return egl_failure("eglBindAPI(EGL_OPENGL_API)");
  const char* ext = eglQueryString(dpy, EGL_EXTENSIONS);
  const bool surfaceless = has_extension(ext, "EGL_KHR_surfaceless_context");

  // The default framebuffer is never drawn to, so the config only has to allow a GL context
  // (and a pbuffer on the fallback path).
  const EGLint config_attribs[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT,
                                   EGL_SURFACE_TYPE, surfaceless ? 0 : EGL_PBUFFER_BIT,
                                   EGL_RED_SIZE, 8, EGL_GREEN_SIZE, 8, EGL_BLUE_SIZE, 8,
                                   EGL_NONE};
  EGLConfig config = nullptr;
  EGLint n_configs = 0;
  if (eglChooseConfig(dpy, config_attribs, &config, 1, &n_configs) != EGL_TRUE || n_configs < 1)
    return egl_failure("eglChooseConfig (no OpenGL-renderable RGB8 config)");

  const EGLint context_attribs[] = {EGL_CONTEXT_MAJOR_VERSION, 3, EGL_CONTEXT_MINOR_VERSION, 3,
                                    EGL_CONTEXT_OPENGL_PROFILE_MASK,
                                    EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL_NONE};
  EGLContext gl = eglCreateContext(dpy, config, EGL_NO_CONTEXT, context_attribs);
  if (gl == EGL_NO_CONTEXT) return egl_failure("eglCreateContext (OpenGL 3.3 core)");
  ctx.context_ = gl;

  EGLSurface surface = EGL_NO_SURFACE;
  if (!surfaceless) {
    const EGLint pbuffer_attribs[] = {EGL_WIDTH, width, EGL_HEIGHT, height, EGL_NONE};
    surface = eglCreatePbufferSurface(dpy, config, pbuffer_attribs);
    if (surface == EGL_NO_SURFACE) return egl_failure("eglCreatePbufferSurface");
    ctx.surface_ = surface;
  }
  if (auto st = ctx.make_current(); !st.ok()) return st.error();

  GLint major = 0, minor = 0;
  glGetIntegerv(GL_MAJOR_VERSION, &major);
  glGetIntegerv(GL_MINOR_VERSION, &minor);
  auto gl_string = [](GLenum name) {
    const auto* s = reinterpret_cast<const char*>(glGetString(name));
    return std::string(s ? s : "?");
  };
  ctx.renderer_ = gl_string(GL_RENDERER);
  ctx.version_ = gl_string(GL_VERSION);
  if (major * 10 + minor < 33)
    return Error{"", 0, "", "EGL: OpenGL 3.3 core needed, context reports " + ctx.version_ +
                                " (" + ctx.renderer_ + ")"};
  return ctx;
}

EglContext::EglContext(EglContext&& o) noexcept
    : display_(std::exchange(o.display_, nullptr)),
      context_(std::exchange(o.context_, nullptr)),
      surface_(std::exchange(o.surface_, nullptr)),
      width_(o.width_),
      height_(o.height_),
      renderer_(std::move(o.renderer_)),
      version_(std::move(o.version_)),
      platform_(std::move(o.platform_)) {}

EglContext& EglContext::operator=(EglContext&& o) noexcept {
  if (this != &o) {
    release();
    display_ = std::exchange(o.display_, nullptr);
    context_ = std::exchange(o.context_, nullptr);
    surface_ = std::exchange(o.surface_, nullptr);
    width_ = o.width_;
    height_ = o.height_;
    renderer_ = std::move(o.renderer_);
    version_ = std::move(o.version_);
    platform_ = std::move(o.platform_);
  }
  return *this;
}

EglContext::~EglContext() { release(); }

void EglContext::release() {
  if (!display_) return;
  EGLDisplay dpy = display_;
  if (eglGetCurrentContext() == context_) eglMakeCurrent(dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
  if (surface_) eglDestroySurface(dpy, surface_);
  if (context_) eglDestroyContext(dpy, context_);
  release_display(dpy);
  display_ = context_ = surface_ = nullptr;
}

Status EglContext::make_current() const {
  if (!display_ || !context_) return Error{"", 0, "", "EGL: context was moved from or not created"};
  EGLSurface s = surface_ ? static_cast<EGLSurface>(surface_) : EGL_NO_SURFACE;
  if (eglMakeCurrent(display_, s, s, context_) != EGL_TRUE) return egl_failure("eglMakeCurrent");
  return Ok{};
}

}  // namespace quilt
