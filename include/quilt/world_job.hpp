// WorldJob: World::create on a thread of its own, for a game that must keep drawing frames while
// a body bakes (partition, bases, cubature training: seconds to minutes). Poll done() and
// progress() once a frame, then take() the World. Bakes shipped with the game load in
// milliseconds instead (CreateOptions::bakes, or a bake folder).
#pragma once
#include <memory>
#include <string>

#include "quilt/world.hpp"

namespace quilt {

class WorldJob {
 public:
  /// Starts building; the scene and options are copied into the job.
  static std::unique_ptr<WorldJob> start(const SceneDesc& scene, const CreateOptions& options = {});
  /// Cancels a build still running (cancel()) and waits for its thread to stop.
  ~WorldJob();
  WorldJob(const WorldJob&) = delete;
  WorldJob& operator=(const WorldJob&) = delete;

  bool done() const;
  /// Fraction of the whole build done, in [0, 1]: bodies in scene order, each by its bake's own
  /// progress; 1 once done.
  double progress() const;
  /// What it is doing now: "<body>: <stage>" (empty before the first bake stage).
  std::string stage() const;
  /// The World (or the Error that stopped it), moved out; waits if not done yet. Once only:
  /// a second call returns an error.
  Result<std::unique_ptr<World>> take();
  /// The build's warnings (complete once done()).
  Warnings warnings() const;
  /// Asks the build to stop: it does so at the bake's next progress point (within one
  /// training pose, basis domain or cubature rule), take() then returns an Error saying it
  /// was cancelled, and no bake file is left half-written (each is written whole or not at
  /// all). A build already finished is not affected.
  void cancel();
  bool cancelled() const;

 private:
  WorldJob();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace quilt
