#pragma once
// The networks of one frame (segmenter, image encoder) run in their own thread, so that the
// mapping thread keeps integrating depth while they run: the paper's robot integrates depth
// at 3 Hz while its networks take longer than a frame (MapBuildOptions / PipelineConfig,
// "online" mode).
//
// One job slot, handed back and forth: the mapping thread fills it while the worker is idle
// and submits it; the worker runs the networks; the mapping thread reads the results between
// take() and release(), and fills the slot again only after release(). The slot's images are copies
// kept between jobs (no per-frame allocation once they have grown). Only the worker calls the
// segmenter and the encoder; an exception there is rethrown in the mapping thread by take().
#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>

#include <opencv2/core.hpp>

#include "fa/core/transform.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/features/encoder.hpp"
#include "fa/segments/segmenter.hpp"

namespace fa::pipeline {

class InferenceWorker {
 public:
  struct Job {
    std::size_t index = 0;  ///< dataset frame index
    cv::Mat colour, depth;  ///< the frame's images (copies)
    dataset::FrameLabels labels;
    bool has_labels = false;
    Transform T_KC = Transform::Identity();
    cv::Mat map_ids;           ///< the map's ids looked up from this frame's depth at hand-off
    double submitted_s = 0;    ///< steady-clock seconds at submission
    // Results.
    segments::MaskSet masks;
    features::PatchFeatures patches;
    double segment_ms = 0, encode_ms = 0;
  };

  /// encoder may have dim() 0 (no features).
  InferenceWorker(segments::Segmenter& segmenter, features::ImageEncoder& encoder);
  ~InferenceWorker();  ///< waits for a running job (a whole network call), then stops the thread
  InferenceWorker(const InferenceWorker&) = delete;
  InferenceWorker& operator=(const InferenceWorker&) = delete;

  /// The slot, to fill while idle() (and to read after take()).
  Job& slot() { return job_; }
  bool idle() const;
  /// Starts the networks on the filled slot; requires idle().
  void submit();
  /// Whether the submitted job has finished (non-blocking).
  bool finished() const;
  /// Blocks until the submitted job has finished; rethrows the worker's exception. After
  /// take() the slot holds the results; release() makes the worker idle again.
  Job& take();
  void release();

 private:
  enum class State { Idle, Running, Done };
  void run();

  segments::Segmenter& segmenter_;
  features::ImageEncoder& encoder_;
  Job job_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  State state_ = State::Idle;
  bool stop_ = false;
  std::exception_ptr error_;
  std::thread thread_;
};

}  // namespace fa::pipeline
