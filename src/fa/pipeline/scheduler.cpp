#include "fa/pipeline/scheduler.hpp"

#include <memory>
#include <stdexcept>
#include <thread>

#include "fa/pipeline/map_builder.hpp"

namespace fa::pipeline {

void WallClock::waitUntil(double t) {
  while (now() < t) std::this_thread::sleep_for(std::chrono::microseconds(500));
}

void runSequential(FrameSource& source, SemanticMapper& mapper, bool progress) {
  forEachFrame(source, "map", progress, [&](const SensorFrame& frame) { mapper.step(frame); });
  mapper.finish();
}

void runOnline(FrameSource& source, SemanticMapper& mapper, const PipelineConfig& cfg, Clock& clock, bool progress) {
  if (!mapper.ids().tracked())
    throw std::invalid_argument("pipeline.mode=online runs the networks in their own thread: it needs a segmenter other than gt or none");
  MapBuildResult& r = mapper.result();
  InferenceWorker worker(mapper.ids());
  bool in_flight = false;
  // The networks' result, once back, goes through tracking, fusion and integration here.
  auto collect = [&](bool wait) {
    if (!in_flight) return;
    const bool back = clock.simulated() ? (wait || clock.now() >= worker.slot().ready_s) : (wait || worker.finished());
    if (!back) return;
    PendingFrame& p = worker.take();
    // Simulated: the configured latency (collected at the first frame after it); wall: as measured.
    const double back_s = clock.simulated() ? std::max(clock.now(), p.ready_s) : clock.now();
    r.timing_ms["inference_latency"].push_back((back_s - p.submitted_s) * 1e3);
    mapper.integrateLate(p);
    worker.release();
    in_flight = false;
  };
  std::size_t done = 0;
  double first_ts = 0, prev_ts = 0, last_depth_only = -1e300;
  const double latency_s = cfg.network_latency_ms * 1e-3;
  const double speed = clock.simulated() ? 1.0 : cfg.speed;  // a simulated clock runs at the sequence's rate
  forEachFrame(source, "map", progress, [&](const SensorFrame& frame) {
    if (done == 0) first_ts = prev_ts = frame.timestamp;
    const double arrival = (frame.timestamp - first_ts) / speed, period = (frame.timestamp - prev_ts) / speed;
    prev_ts = frame.timestamp;
    // Behind the clock by more than a frame: a live driver would have dropped it. The SLAM
    // still sees it (its pose is kept); the map does not.
    const bool stale = !clock.simulated() && done > 0 && clock.now() > arrival + std::max(period, 1e-3);
    clock.waitUntil(arrival);
    ++done;
    const auto placed = mapper.place(frame);
    collect(false);
    if (placed) {
      if (stale) {
        mapper.skip();
        ++r.frames_late;
      } else if (!in_flight) {
        // The newest frame to the networks, with the map's ids as they are now.
        PendingFrame& p = worker.slot();
        mapper.prepare(frame, *placed, p);
        p.submitted_s = clock.now();
        p.ready_s = p.submitted_s + latency_s;
        worker.submit();
        in_flight = true;
      } else if (clock.now() - last_depth_only >= 1.0 / cfg.depth_rate_hz) {
        // The networks are busy: geometry (and colour) goes in without segments.
        mapper.integrateDepthOnly(frame, *placed);
        last_depth_only = clock.now();
      } else {
        mapper.skip();
      }
    }
    mapper.endFrame();
  });
  if (in_flight && clock.simulated()) clock.waitUntil(worker.slot().ready_s);
  collect(true);  // the last frame the networks took
  mapper.finish();
}

void runSchedule(FrameSource& source, SemanticMapper& mapper, const PipelineConfig& cfg, bool progress) {
  cfg.validate();
  if (cfg.mode == "sequential") return runSequential(source, mapper, progress);
  std::unique_ptr<Clock> clock;
  if (cfg.clock == "sim") clock = std::make_unique<SimClock>();
  else clock = std::make_unique<WallClock>();
  runOnline(source, mapper, cfg, *clock, progress);
}

}  // namespace fa::pipeline
