// WorldJob (quilt/world_job.hpp): World::create on a std::thread, progress through the bake's
// progress callback, results handed over under a mutex.
//
// Cancellation unwinds: the progress callback throws JobCancelled, which the job's thread
// catches around World::create, so nothing leaves the library as an exception (quilt's API
// never throws). Every progress point is in a serial loop of quilt's own bake code (none
// inside an OpenMP region, which an exception must not cross), the World under construction
// is held by owners that free it as the stack unwinds, and bake files are written through a
// temporary that a rename makes whole, so a cancelled build leaves what was there before.
#include "quilt/world_job.hpp"

#include <algorithm>
#include <atomic>
#include <mutex>
#include <optional>
#include <thread>

namespace quilt {

namespace {
struct JobCancelled {};
}  // namespace

struct WorldJob::Impl {
  SceneDesc scene;
  CreateOptions options;
  std::thread thread;
  std::atomic<bool> done{false};
  std::atomic<bool> cancel{false};
  std::atomic<double> progress{0.0};
  mutable std::mutex mutex;  // guards stage, warnings and result
  std::string stage;
  Warnings warnings;
  std::optional<Result<std::unique_ptr<World>>> result;
  bool taken = false;
};

WorldJob::WorldJob() : impl_(std::make_unique<Impl>()) {}

WorldJob::~WorldJob() {
  if (!impl_) return;
  impl_->cancel.store(true);
  if (impl_->thread.joinable()) impl_->thread.join();
}

void WorldJob::cancel() { impl_->cancel.store(true); }
bool WorldJob::cancelled() const { return impl_->cancel.load(); }

std::unique_ptr<WorldJob> WorldJob::start(const SceneDesc& scene, const CreateOptions& options) {
  std::unique_ptr<WorldJob> job(new WorldJob());
  Impl& j = *job->impl_;
  j.scene = scene;
  j.options = options;
  const auto user_progress = options.bake_progress;
  const int bodies = std::max<int>(1, static_cast<int>(scene.bodies.size()));
  j.options.bake_progress = [&j, user_progress, bodies](const std::string& body, const std::string& stage,
                                                        double fraction) {
    if (j.cancel.load()) throw JobCancelled{};
    int index = 0;
    for (std::size_t i = 0; i < j.scene.bodies.size(); ++i)
      if (j.scene.bodies[i].name == body) index = static_cast<int>(i);
    const double overall = (index + std::clamp(fraction, 0.0, 1.0)) / bodies;
    // Monotone: a later stage of one body may report a smaller fraction of its own.
    double seen = j.progress.load();
    while (overall > seen && !j.progress.compare_exchange_weak(seen, overall)) {
    }
    {
      std::lock_guard<std::mutex> lock(j.mutex);
      j.stage = body + ": " + stage;
    }
    if (user_progress) user_progress(body, stage, fraction);
  };
  j.thread = std::thread([&j] {
    Warnings warnings;
    std::optional<Result<std::unique_ptr<World>>> world;
    try {
      world.emplace(World::create(j.scene, warnings, j.options));
    } catch (const JobCancelled&) {
      world.emplace(Error{"", 0, "", "WorldJob: the build was cancelled"});
    }
    {
      std::lock_guard<std::mutex> lock(j.mutex);
      j.warnings = std::move(warnings);
      j.result.emplace(std::move(*world));
    }
    j.progress.store(1.0);
    j.done.store(true);
  });
  return job;
}

bool WorldJob::done() const { return impl_->done.load(); }
double WorldJob::progress() const { return impl_->progress.load(); }

std::string WorldJob::stage() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->stage;
}

Warnings WorldJob::warnings() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->warnings;
}

Result<std::unique_ptr<World>> WorldJob::take() {
  if (impl_->thread.joinable()) impl_->thread.join();
  std::lock_guard<std::mutex> lock(impl_->mutex);
  if (impl_->taken || !impl_->result) return Error{"", 0, "", "WorldJob::take: the World was taken already"};
  impl_->taken = true;
  return std::move(*impl_->result);
}

}  // namespace quilt
