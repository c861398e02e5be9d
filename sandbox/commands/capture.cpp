// quilt capture (SCENE.toml | FILE.qrp) --out DIR [--mp4 FILE.mp4] [--width W] [--height H]
//               [--fps F] [--steps N] [--set k=v]... [--ground-z Z] [--domains] [--coupling] [-q]
// Simulates the scene (or reads a recorded replay), then renders DIR/frame_00000.png …
// headless (EGL) and optionally encodes them with ffmpeg. Image size, fps, camera, light and
// colouring default to the scene's [capture], [camera] and [light] tables. Exit codes: 0 ok, 2 bad input, 3 simulation failed (the frames
// simulated so far are still written), 4 output failed, 5 no headless GL (EGL).
#include <spawn.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <optional>
#include <regex>

#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/engine/render/png_writer.hpp"
#include "systems/output/render_capture.hpp"
#include "systems/output/replay.hpp"

extern char** environ;

namespace quilt::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// "\r<label> [#####-----] i/n" on stderr, redrawn only when the bar or count changes enough.
class ProgressBar {
 public:
  ProgressBar(const char* label, long total, bool quiet) : label_(label), total_(total), quiet_(quiet) {}
  void update(long done) {
    if (quiet_ || total_ <= 0) return;
    const int filled = static_cast<int>(kWidth * done / total_);
    if (filled == last_filled_ && done != total_) return;
    last_filled_ = filled;
    std::fprintf(stderr, "\r%-10s [%s%s] %ld/%ld", label_, std::string(filled, '#').c_str(),
                 std::string(kWidth - filled, '-').c_str(), done, total_);
    if (done == total_) std::fprintf(stderr, "\n");
    std::fflush(stderr);
  }
  void finish_early() {
    if (!quiet_ && last_filled_ >= 0) std::fprintf(stderr, "\n");
  }

 private:
  static constexpr int kWidth = 30;
  const char* label_;
  long total_;
  bool quiet_;
  int last_filled_ = -1;
};

std::string frame_path(const std::string& dir, int i) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%05d.png", i);
  return (fs::path(dir) / name).string();
}

/// Runs argv[0] found on PATH; returns its exit status, -1 if it died of a signal, or -2 if
/// it could not be started (errno_out set).
int run_process(const std::vector<std::string>& args, int& errno_out) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = 0;
  errno_out = posix_spawnp(&pid, argv[0], nullptr, nullptr, argv.data(), environ);
  if (errno_out != 0) return -2;
  int status = 0;
  if (waitpid(pid, &status, 0) < 0) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace

void add_capture_command(CLI::App& app, int& exit_code) {
  struct Opts {
    std::string scene, out, mp4;
    std::vector<std::string> sets, cuts;
    int width = -1, height = -1, steps = -1;  // -1: the scene's [capture]
    double fps = -1.0;
    double ground_z = std::numeric_limits<double>::quiet_NaN();  // NaN: automatic
    bool quiet = false, domains = false, coupling = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("capture", "simulate a scene and render it to PNG frames (and MP4)");
  cmd->add_option("scene", o->scene, "scene file (TOML) or replay (.qrp, from quilt run --record)")->required();
  cmd->add_option("--out", o->out, "directory for frame_00000.png ...")->required();
  cmd->add_option("--mp4", o->mp4, "also encode the frames to this MP4 file with ffmpeg");
  cmd->add_option("--width", o->width, "image width in pixels (default: [capture] width, 640)")->check(CLI::Range(1, 16384));
  cmd->add_option("--height", o->height, "image height in pixels (default: [capture] height, 360)")->check(CLI::Range(1, 16384));
  cmd->add_option("--fps", o->fps, "frames per simulated second (default: [capture] fps, 30)")->check(CLI::Range(1e-6, 1e6));
  cmd->add_option("--steps", o->steps, "number of steps (default: [simulation] steps; a replay: all)")->check(CLI::Range(0, 2147483647));
  cmd->add_flag("--domains", o->domains, "colour subspace bodies by domain");
  cmd->add_flag("--coupling", o->coupling, "highlight the faces of coupling elements");
  cmd->add_option("--set", o->sets, "override a scene key, e.g. body.beam.material.youngs_modulus=2e6");
  cmd->add_option("--cut", o->cuts, "cut a body at a time, TIME:BODY:px,py,pz:nx,ny,nz[:radius] (as quilt run --cut)");
  cmd->add_option("--ground-z", o->ground_z, "ground grid height in m (default: lowest point reached)");
  cmd->add_flag("--quiet,-q", o->quiet, "no progress output");
  cmd->callback([o, &exit_code] {
    const bool bad_w = o->width != -1 && (o->width < 1 || o->width > 16384);
    const bool bad_h = o->height != -1 && (o->height < 1 || o->height > 16384);
    if (bad_w || bad_h) {
      std::fprintf(stderr, "error: --width and --height must be in 1..16384, got %d × %d\n", o->width, o->height);
      exit_code = 2;
      return;
    }
    if (o->fps != -1.0 && (!(o->fps > 0.0) || !std::isfinite(o->fps))) {
      std::fprintf(stderr, "error: --fps must be positive, got %g\n", o->fps);
      exit_code = 2;
      return;
    }
    // A replay, told by its extension, or a scene.
    const bool from_replay = fs::path(o->scene).extension() == ".qrp";
    std::optional<Replay> replay;
    std::unique_ptr<World> world;
    if (from_replay) {
      if (!o->sets.empty() || !o->cuts.empty()) {
        std::fprintf(stderr, "error: --set and --cut do not apply to a replay (it replays what was recorded)\n");
        exit_code = 2;
        return;
      }
      auto r = read_replay(o->scene);
      if (!r.ok()) {
        std::fprintf(stderr, "error: %s\n", r.error().to_string().c_str());
        exit_code = 2;
        return;
      }
      Warnings warnings;
      auto w = load_replay_world(r->header, warnings);
      print_warnings(warnings);
      if (!w.ok()) {
        std::fprintf(stderr, "error: %s: %s\n", o->scene.c_str(), w.error().to_string().c_str());
        exit_code = 2;
        return;
      }
      world = std::move(w.value());
      replay.emplace(std::move(r.value()));
    } else {
      world = load_world(o->scene, o->sets, o->cuts);
      if (!world) {
        exit_code = 2;
        return;
      }
    }
    CaptureSettings cs = capture_settings_from_scene(world->scene());
    if (o->width > 0) cs.render.width = o->width;
    if (o->height > 0) cs.render.height = o->height;
    if (o->domains) cs.domain_colours = true;
    if (o->coupling) cs.highlight_coupling = true;
    const double fps = o->fps > 0.0 ? o->fps : world->scene().capture.fps;
    const int steps = from_replay ? static_cast<int>(replay->frames.size()) - 1
                                  : (o->steps >= 0 ? o->steps : world->settings().steps);
    const double dt = world->settings().dt;
    const long stride = std::max(1L, std::lround(1.0 / (fps * dt)));

    // Headless GL first: no point simulating if nothing can be drawn.
    auto capture = RenderCapture::create(*world, cs);
    if (!capture.ok()) {
      std::fprintf(stderr, "error: cannot render headless: %s\n", capture.error().to_string().c_str());
      exit_code = 5;
      return;
    }
    if (!o->quiet)
      std::fprintf(stderr, "renderer: %s (%s, %s display, %d× MSAA), %d × %d, a frame every %ld steps\n",
                   capture->context().renderer().c_str(), capture->context().gl_version().c_str(),
                   capture->context().platform().c_str(), capture->renderer().samples(), cs.render.width,
                   cs.render.height, stride);

    // Output directory, without frames from an earlier, longer capture (ffmpeg would pick
    // them up as a continuation of the numbered sequence).
    std::error_code ec;
    fs::create_directories(o->out, ec);
    if (ec || !fs::is_directory(o->out)) {
      std::fprintf(stderr, "error: %s: cannot create directory (%s)\n", o->out.c_str(), ec.message().c_str());
      exit_code = 4;
      return;
    }
    static const std::regex kFrameName(R"(frame_\d{5}\.png)");
    for (const auto& entry : fs::directory_iterator(o->out, ec))
      if (entry.is_regular_file() && std::regex_match(entry.path().filename().string(), kFrameName))
        fs::remove(entry.path(), ec);

    // Simulate (or restore recorded states), keeping the surface positions of every captured
    // step (floats: 12 bytes per surface vertex and frame), so the camera and ground can be
    // fitted to the whole motion.
    // DEVIATION(brief: ground at the lowest rest z): a clamped beam sags below its rest
    // shape, and a ground it passes through reads as a collision; the ground goes at the
    // lowest z any body reaches during the capture (the rest z when nothing falls).
    const int bodies = world->body_count();
    std::vector<std::vector<Eigen::Matrix3Xf>> frames;
    // A cut changes a body's surface: each body's surfaces in order, and per frame which one.
    std::vector<std::vector<RenderSurface>> surfaces(static_cast<std::size_t>(bodies));
    std::vector<std::vector<int>> frame_surface;
    Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
    Mat3X x;
    std::vector<Mat3X> rigid;
    auto keep = [&] {
      std::vector<Eigen::Matrix3Xf> f;
      std::vector<int> which;
      for (BodyId b = 0; b < bodies; ++b) {
        auto& list = surfaces[static_cast<std::size_t>(b)];
        const RenderSurface& now = world->surface(b);
        if (list.empty() || list.back().point_count != now.point_count || list.back().triangles != now.triangles)
          list.push_back(now);
        which.push_back(static_cast<int>(list.size()) - 1);
        world->surface_positions(b, x);
        if (x.cols() > 0) {
          lo = lo.cwiseMin(x.rowwise().minCoeff());
          hi = hi.cwiseMax(x.rowwise().maxCoeff());
        }
        f.push_back(x.cast<float>());
      }
      rigid.clear();
      capture->rigid_positions(*world, rigid);
      for (const Mat3X& r : rigid) f.push_back(r.cast<float>());
      frames.push_back(std::move(f));
      frame_surface.push_back(std::move(which));
    };
    const auto t_sim = Clock::now();
    ProgressBar sim_bar(from_replay ? "replaying" : "simulating", steps, o->quiet);
    if (from_replay) {
      std::size_t cuts_made = 0;
      for (int s = 0; s <= steps; ++s) {
        if (s % stride != 0) continue;
        if (auto st = restore_replay_frame(*world, *replay, static_cast<std::size_t>(s), cuts_made); !st.ok()) {
          sim_bar.finish_early();
          std::fprintf(stderr, "error: %s: frame %d: %s\n", o->scene.c_str(), s, st.error().to_string().c_str());
          exit_code = 2;
          return;
        }
        keep();
        sim_bar.update(s);
      }
    } else {
      keep();
      for (int s = 1; s <= steps; ++s) {
        const StepStatus st = world->step();
        if (st.failed()) {
          sim_bar.finish_early();
          std::fprintf(stderr, "error: step %d (t = %.6g s) failed: %s; rendering the %zu frames before it\n",
                       s, world->time(), st.message.c_str(), frames.size());
          exit_code = 3;
          break;
        }
        if (s % stride == 0) keep();
        sim_bar.update(s);
      }
    }
    const double sim_s = seconds_since(t_sim);
    if (!(lo.x() <= hi.x())) lo = hi = Vec3::Zero();
    if (!cs.camera) capture->frame(lo, hi);
    if (!std::isnan(o->ground_z)) capture->set_ground_z(o->ground_z);
    else if (capture->ground_z() && !cs.ground_z) capture->set_ground_z(std::min(*capture->ground_z(), lo.z()));

    // Render and write the frames.
    const auto t_render = Clock::now();
    double render_s = 0.0;
    ProgressBar render_bar("rendering", static_cast<long>(frames.size()), o->quiet);
    std::vector<Mat3X> positions(frames.empty() ? 0 : frames[0].size());
    std::vector<int> drawn(static_cast<std::size_t>(bodies), 0);  // the capture starts with surface 0
    for (std::size_t i = 0; i < frames.size(); ++i) {
      for (BodyId b = 0; b < bodies; ++b)
        if (const int k = frame_surface[i][static_cast<std::size_t>(b)]; k != drawn[static_cast<std::size_t>(b)]) {
          capture->set_surface(b, surfaces[static_cast<std::size_t>(b)][static_cast<std::size_t>(k)]);
          drawn[static_cast<std::size_t>(b)] = k;
        }
      for (std::size_t b = 0; b < positions.size(); ++b) positions[b] = frames[i][b].cast<double>();
      const auto t0 = Clock::now();
      auto image = capture->render(positions);
      render_s += seconds_since(t0);
      if (!image.ok()) {
        render_bar.finish_early();
        std::fprintf(stderr, "error: frame %zu: %s\n", i, image.error().to_string().c_str());
        exit_code = 4;
        return;
      }
      if (auto st = save_png(frame_path(o->out, static_cast<int>(i)), *image); !st.ok()) {
        render_bar.finish_early();
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
        return;
      }
      render_bar.update(static_cast<long>(i) + 1);
    }
    const double write_s = seconds_since(t_render);
    if (!o->quiet)
      std::fprintf(stderr, "%zu frames in %s: simulation %.2f s, render %.1f ms/frame, render+PNG %.1f ms/frame\n",
                   frames.size(), o->out.c_str(), sim_s, 1e3 * render_s / std::max<std::size_t>(1, frames.size()),
                   1e3 * write_s / std::max<std::size_t>(1, frames.size()));

    if (!o->mp4.empty()) {
      // The frames sample simulated time every stride·dt, which need not be 1/fps exactly
      // (dt = 0.01 s at 30 fps samples at 33.3 Hz): read them at that rate and let ffmpeg
      // resample to --fps, so the video plays in real time. Written to a temporary name and
      // renamed, like every other output.
      char in_rate[32], out_rate[32];
      std::snprintf(in_rate, sizeof in_rate, "%.9g", 1.0 / (static_cast<double>(stride) * dt));
      std::snprintf(out_rate, sizeof out_rate, "%.9g", fps);
      const std::string tmp = o->mp4 + ".tmp";
      const std::string pattern = (fs::path(o->out) / "frame_%05d.png").string();
      const std::vector<std::string> args = {
          "ffmpeg", "-y", "-loglevel", "error", "-framerate", in_rate, "-i", pattern,
          "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-r", out_rate, "-c:v", "libx264",
          "-pix_fmt", "yuv420p", "-f", "mp4", tmp};
      const auto t_enc = Clock::now();
      int err = 0;
      const int rc = run_process(args, err);
      if (rc == -2) {
        std::fprintf(stderr, "error: cannot run ffmpeg (%s); install it (Debian: apt-get install ffmpeg) "
                             "or leave out --mp4\n", std::strerror(err));
        exit_code = 4;
        return;
      }
      if (rc != 0) {
        fs::remove(tmp, ec);
        std::fprintf(stderr, "error: ffmpeg failed (%s %d) writing %s\n", rc < 0 ? "signal" : "exit code",
                     rc, o->mp4.c_str());
        exit_code = 4;
        return;
      }
      fs::rename(tmp, o->mp4, ec);
      if (ec) {
        std::fprintf(stderr, "error: %s: cannot rename temporary file: %s\n", o->mp4.c_str(), ec.message().c_str());
        exit_code = 4;
        return;
      }
      if (!o->quiet) std::fprintf(stderr, "wrote %s (ffmpeg %.2f s)\n", o->mp4.c_str(), seconds_since(t_enc));
    }
  });
}

}  // namespace quilt::cli
