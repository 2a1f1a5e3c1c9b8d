#pragma once
// The networks of one frame (an id source's segmenter and image encoder) run in their own
// thread, so that the mapping thread keeps placing frames (the SLAM sees every one) and
// integrating depth while they run: the paper's robot integrates depth at 3 Hz while its
// networks take longer than a frame (the online scheduler, scheduler.hpp).
//
// One job slot, handed back and forth: the mapping thread fills it while the worker is idle
// and submits it; the worker runs IdSource::infer on it; the mapping thread reads the results
// between take() and release(), and fills the slot again only after release(). The slot's
// images are copies kept between jobs (no per-frame allocation once they have grown). Only
// the worker calls the networks; an exception there is rethrown in the mapping thread by take().
#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>

#include <opencv2/core.hpp>

#include "fa/core/transform.hpp"
#include "fa/pipeline/id_sources.hpp"

namespace fa::pipeline {

/// A frame handed to the networks, with where its result goes.
struct PendingFrame {
  NetworkJob job;
  cv::Mat map_ids;             ///< the map's ids looked up from this frame's depth at hand-off
  std::size_t submap_id = 0;   ///< the submap the frame was selected for
  Transform T_KC = Transform::Identity();  ///< the frame's pose relative to that submap's anchor
  Transform T_WC = Transform::Identity();  ///< its pose in W at hand-off (the dense baseline)
  double submitted_s = 0;      ///< scheduler clock at submission
  double ready_s = 0;          ///< simulated clock: when the result counts as back
};

class InferenceWorker {
 public:
  explicit InferenceWorker(IdSource& ids);
  ~InferenceWorker();  ///< waits for a running job (a whole network call), then stops the thread
  InferenceWorker(const InferenceWorker&) = delete;
  InferenceWorker& operator=(const InferenceWorker&) = delete;

  /// The slot, to fill while idle() (and to read after take()).
  PendingFrame& slot() { return job_; }
  bool idle() const;
  /// Starts the networks on the filled slot; requires idle().
  void submit();
  /// Whether the submitted job has finished (non-blocking).
  bool finished() const;
  /// Blocks until the submitted job has finished; rethrows the worker's exception. After
  /// take() the slot holds the results; release() makes the worker idle again.
  PendingFrame& take();
  void release();

 private:
  enum class State { Idle, Running, Done };
  void run();

  IdSource& ids_;
  PendingFrame job_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  State state_ = State::Idle;
  bool stop_ = false;
  std::exception_ptr error_;
  std::thread thread_;
};

}  // namespace fa::pipeline
