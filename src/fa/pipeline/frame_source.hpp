#pragma once
// Frame sources: where the per-frame mapper's frames come from. A source delivers
// fa::SensorFrame one at a time and says what its sensors provide (fa::SensorRig); the
// mapper, the SLAM and the schedulers read only frames, never a concrete reader. A recorded
// dataset is one source (DatasetSource); the simulator's closed loop and a live driver are
// others.
#include <cstddef>
#include <functional>
#include <memory>
#include <vector>

#include "fa/core/camera.hpp"
#include "fa/core/frame.hpp"
#include "fa/dataset/dataset.hpp"

namespace fa::slam {
class StereoDepth;
struct StereoDepthConfig;
}  // namespace fa::slam

namespace fa::pipeline {

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  /// Intrinsics of the frames' (rectified) reference camera.
  virtual const PinholeCamera& camera() const = 0;
  /// What the frames carry (after the source's own processing, e.g. depth from stereo).
  virtual SensorRig rig() const = 0;
  /// Frames the source will deliver in all, 0 when unknown (a live sensor).
  virtual std::size_t size() const = 0;
  /// The next frame into `frame` (its buffers reused); false at the end. Throws
  /// fa::InputError naming the file for a frame that cannot be read.
  virtual bool next(SensorFrame& frame) = 0;
};

/// The frame loop: every frame of `source`, in order, through `step` (buffers kept across
/// frames), with progress (frames done, rate, ETA) on stderr under `label` when `progress`.
/// The schedules (scheduler.hpp) and the SLAM pass (pose_sources.hpp) are written on it; no
/// other loop over frames exists.
void forEachFrame(FrameSource& source, const char* label, bool progress, const std::function<void(const SensorFrame&)>& step);

/// Which frames of a recorded dataset, and what to load with them.
struct DatasetSelection {
  std::size_t max_frames = 0;  ///< 0 = every frame
  std::size_t every = 1;       ///< every n-th frame
  bool right = false;          ///< load the right image of a stereo rig (SensorFrame::right)
};

/// A recorded dataset, frame by frame: every `every`-th frame, with the IMU samples since the
/// previous delivered frame (the skipped frames' samples included). A rig without depth gets
/// depth from its rectified stereo pair (stereo matching, slam::StereoDepth), so every frame
/// the mapper sees has depth.
class DatasetSource : public FrameSource {
 public:
  /// Throws fa::InputError naming the dataset when it has neither depth nor stereo.
  DatasetSource(const dataset::Dataset& ds, const DatasetSelection& sel, const slam::StereoDepthConfig& stereo);
  ~DatasetSource() override;

  const PinholeCamera& camera() const override { return ds_.camera(); }
  SensorRig rig() const override;
  std::size_t size() const override { return total_; }
  bool next(SensorFrame& frame) override;

  const dataset::Dataset& dataset() const { return ds_; }
  /// The dataset index of the k-th delivered frame.
  std::size_t datasetIndex(std::size_t k) const { return k * every_; }
  /// Milliseconds of each stereo depth computation (rigs without depth).
  const std::vector<double>& stereoMs() const { return stereo_ms_; }

 private:
  const dataset::Dataset& ds_;
  std::size_t every_ = 1, total_ = 0, next_ = 0;
  bool right_ = false;
  SensorRig rig_;
  std::unique_ptr<slam::StereoDepth> stereo_;  // rigs without depth
  std::vector<ImuSample> imu_scratch_;
  std::vector<double> stereo_ms_;
};

}  // namespace fa::pipeline
