#pragma once
// Schedules: how frames from a source flow through the per-frame mapper.
//   sequential  every frame through every stage in order (deterministic; offline evaluation)
//   online      frames arrive on a clock; the networks run in their own thread on the newest
//               frame whenever they are free; every frame is placed (the SLAM sees them all),
//               and the frames that come while the networks run are integrated as depth and
//               colour alone at up to pipeline.depth_rate_hz; a frame's segments that come back
//               late go into the submap the frame was selected for, at its pose relative to
//               that submap's keyframe.
// The clock is a parameter: wall time (replay of a recording at pipeline.speed, or a live
// sensor) or simulated time (the simulator's closed loop, and deterministic replays), where
// the networks' latency is pipeline.network_latency_ms spent in simulated time: the same
// input gives the same map.
#include <chrono>
#include <string>

#include "fa/pipeline/frame_source.hpp"
#include "fa/pipeline/semantic_mapper.hpp"

namespace fa::pipeline {

struct PipelineConfig;

/// The schedule's time in seconds (0 at the first frame). A replay at pipeline.speed s has
/// frame k arrive at (t_k - t_0) / s on a wall clock; a simulated clock runs at the
/// sequence's own rate.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual double now() const = 0;
  /// Returns once now() >= t (a simulated clock jumps there).
  virtual void waitUntil(double t) = 0;
  /// Simulated: the networks' results come back at submission + latency, whatever the wall
  /// time (the scheduler waits for them then).
  virtual bool simulated() const = 0;
};

/// Wall time since construction.
class WallClock : public Clock {
 public:
  WallClock() : t0_(std::chrono::steady_clock::now()) {}
  double now() const override { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }
  void waitUntil(double t) override;
  bool simulated() const override { return false; }

 private:
  std::chrono::steady_clock::time_point t0_;
};

/// Simulated time: it stands still until waitUntil() moves it on.
class SimClock : public Clock {
 public:
  double now() const override { return t_; }
  void waitUntil(double t) override { t_ = std::max(t_, t); }
  bool simulated() const override { return true; }

 private:
  double t_ = 0;
};

/// Every frame of `source` through mapper.step(), then mapper.finish().
void runSequential(FrameSource& source, SemanticMapper& mapper, bool progress);
/// The online schedule (see the top of this file) on `clock`, then mapper.finish(). Needs a
/// tracked id source (networks to run). Throws what the networks throw.
void runOnline(FrameSource& source, SemanticMapper& mapper, const PipelineConfig& cfg, Clock& clock, bool progress);
/// The schedule cfg.mode names, with the clock cfg.clock names.
void runSchedule(FrameSource& source, SemanticMapper& mapper, const PipelineConfig& cfg, bool progress);

}  // namespace fa::pipeline
