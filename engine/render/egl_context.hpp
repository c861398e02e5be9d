// Headless OpenGL through EGL (DESIGN §3): a surfaceless GL ≥ 3.3 core context that renders
// into framebuffer objects, on Mesa's llvmpipe where there is no GPU.
//
// Display choice, first that initialises wins:
//   1. eglGetPlatformDisplayEXT(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY)
//   2. each device of eglQueryDevicesEXT through EGL_PLATFORM_DEVICE_EXT
//   3. eglGetDisplay(EGL_DEFAULT_DISPLAY)
// The context is made current without a surface (EGL_KHR_surfaceless_context) or, where that
// extension is missing, on a width × height pbuffer.
//
// GL entry points: quilt links GLVND's libOpenGL, which exports every core function and
// dispatches to the vendor of the current EGL context, so the renderer calls them directly
// (GL_GLEXT_PROTOTYPES with <GL/glcorearb.h>); no loader library is needed.
#pragma once
#include <string>

#include "quilt/engine/error.hpp"

namespace quilt {

/// Owns an EGL display reference, a GL context and (fallback only) a pbuffer. Move-only.
/// Thread-safety: a GL context is current on one thread; create it, render and destroy it on
/// the same thread. Several EglContexts may coexist; make_current() picks the active one.
class EglContext {
 public:
  /// A current OpenGL ≥ 3.3 core context. width, height (pixels, > 0) size the fallback
  /// pbuffer; rendering itself goes to the caller's FBOs. Errors (no EGL, no display, no
  /// GL 3.3 core) come back as an Error that says which step failed; nothing aborts.
  static Result<EglContext> create(int width, int height);

  EglContext(EglContext&& other) noexcept;
  EglContext& operator=(EglContext&& other) noexcept;
  EglContext(const EglContext&) = delete;
  EglContext& operator=(const EglContext&) = delete;
  ~EglContext();

  /// Makes this context current on the calling thread.
  Status make_current() const;
  /// GL_RENDERER and GL_VERSION of the context, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)".
  const std::string& renderer() const { return renderer_; }
  const std::string& gl_version() const { return version_; }
  /// Which display path succeeded: "surfaceless", "device", or "default".
  const std::string& platform() const { return platform_; }
  int width() const { return width_; }
  int height() const { return height_; }

 private:
  EglContext() = default;
  void release();

  void* display_ = nullptr;  // EGLDisplay
  void* context_ = nullptr;  // EGLContext
  void* surface_ = nullptr;  // EGLSurface, only without EGL_KHR_surfaceless_context
  int width_ = 0, height_ = 0;
  std::string renderer_, version_, platform_;
};

}  // namespace quilt
