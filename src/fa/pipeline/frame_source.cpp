#include "fa/pipeline/frame_source.hpp"

#include <algorithm>

#include "fa/core/error.hpp"
#include "fa/core/progress.hpp"
#include "fa/slam/stereo_depth.hpp"

namespace fa::pipeline {

void forEachFrame(FrameSource& source, const char* label, bool progress, const std::function<void(const SensorFrame&)>& step) {
  Progress bar(label, source.size());
  SensorFrame frame;  // buffers kept across frames
  std::size_t done = 0;
  while (source.next(frame)) {
    step(frame);
    if (progress) bar.update(++done);
  }
  if (progress) bar.finish();
}

DatasetSource::DatasetSource(const dataset::Dataset& ds, const DatasetSelection& sel, const slam::StereoDepthConfig& stereo)
    : ds_(ds), every_(std::max<std::size_t>(1, sel.every)), right_(sel.right), rig_(ds.rig()) {
  total_ = (ds.size() + every_ - 1) / every_;
  if (sel.max_frames) total_ = std::min(total_, sel.max_frames);
  if (!rig_.depth) {
    if (!rig_.stereo) throw InputError(ds.root(), "the frames have neither depth nor a stereo pair to compute it from");
    stereo_ = std::make_unique<slam::StereoDepth>(stereo, ds.camera(), rig_.stereo_baseline);
    right_ = true;
  }
  if (right_ && !rig_.stereo) throw InputError(ds.root(), "stereo input needs a dataset with right images (fa sim with sim.stereo=true, or a stereo layout)");
}

DatasetSource::~DatasetSource() = default;

SensorRig DatasetSource::rig() const {
  SensorRig r = rig_;
  r.depth = true;  // computed from the stereo pair where the dataset has none
  return r;
}

bool DatasetSource::next(SensorFrame& frame) {
  if (next_ >= total_) return false;
  const std::size_t i = next_ * every_;
  ds_.load(i, frame);
  frame.index = i;
  if (every_ > 1 && rig_.imu) {
    // The samples since the previous delivered frame, across the skipped ones.
    ds_.imuBetween(next_ > 0 ? ds_.timestamp(i - every_) : -1e300, frame.timestamp, imu_scratch_);
    frame.imu.swap(imu_scratch_);
  }
  if (right_) ds_.loadRight(i, frame.right);
  else frame.right.release();
  if (stereo_) {
    Stopwatch sw;
    stereo_->compute(frame.colour, frame.right, frame.depth);
    stereo_ms_.push_back(sw.lap());
  }
  ++next_;
  return true;
}

}  // namespace fa::pipeline
