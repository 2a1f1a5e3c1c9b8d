#include "fa/pipeline/pose_sources.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/eval/trajectory_eval.hpp"
#include "fa/pipeline/frame_source.hpp"

namespace fa::pipeline {

FramePlacement DatasetPoses::place(const SensorFrame& frame) {
  FramePlacement p;
  p.T_WC = frame.T_WC;
  return p;
}

FramePlacement TrajectoryPoses::place(const SensorFrame& frame) {
  FramePlacement p;
  if (frame.index < T_WC_.size()) p.T_WC = T_WC_[frame.index];
  return p;
}

std::vector<std::optional<Transform>> associatePoses(const dataset::Dataset& ds, const std::filesystem::path& file, double max_dt) {
  const auto t = eval::readTrajectory(file);
  std::vector<std::optional<Transform>> poses(ds.size());
  if (t.timestamps.empty()) {
    if (t.T_WC.size() < ds.size())
      throw InputError(file, fmt::format("{} poses for {} frames (a file without timestamps lists one pose per frame)",
                                         t.T_WC.size(), ds.size()));
    for (std::size_t i = 0; i < ds.size(); ++i) poses[i] = t.T_WC[i];
    return poses;
  }
  std::vector<std::size_t> order(t.T_WC.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return t.timestamps[a] < t.timestamps[b]; });
  std::size_t matched = 0;
  for (std::size_t i = 0; i < ds.size(); ++i) {
    const double ts = ds.timestamp(i);
    const auto it = std::lower_bound(order.begin(), order.end(), ts, [&](std::size_t k, double v) { return t.timestamps[k] < v; });
    double best = max_dt;
    for (auto c : {it, it == order.begin() ? order.end() : it - 1})
      if (c != order.end() && std::abs(t.timestamps[*c] - ts) <= best) best = std::abs(t.timestamps[*c] - ts), poses[i] = t.T_WC[*c];
    matched += poses[i].has_value();
  }
  if (matched == 0) throw InputError(file, fmt::format("no pose within {} s of any frame's timestamp", max_dt));
  return poses;
}

bool TrackingStretches::update(double t, bool tracked, std::uint64_t keyframe_id, const std::vector<slam::LoopClosure>& loops) {
  for (const auto& lc : loops) {
    if (lost_ || !tracked) relinked_to_ = std::min(relinked_to_.value_or(lc.from), lc.from);  // during the loss
    std::erase_if(starts_, [&](std::uint64_t b) { return b > lc.from && b <= lc.to; });
  }
  if (!tracked) {
    lost_ = true;
    return false;
  }
  bool after_loss = false;
  if (lost_ && keyframe_id > last_tracked_keyframe_) {
    // Tracked again, from a keyframe the loss started: a new stretch (and submap), unless a
    // relocalisation during the loss already tied it to what came before.
    after_loss = true;
    ++losses_;
    const bool relinked = relinked_to_ && *relinked_to_ < keyframe_id;
    if (!relinked && t - last_tracked_t_ >= min_loss_s_) starts_.push_back(keyframe_id);
  }
  lost_ = false;
  relinked_to_.reset();
  last_tracked_keyframe_ = keyframe_id;
  last_tracked_t_ = t;
  return after_loss;
}

FramePlacement LiveSlamPoses::place(const SensorFrame& frame) {
  const slam::SlamResult r = slam_.track(frame);
  if (first_) {
    first_ = false;
    if (T_NC0_) T_NW_ = *T_NC0_ * r.T_WC.inverse();
  }
  FramePlacement p;
  const Transform T_NC = T_NW_ * r.T_WC;
  last_ = T_NC;
  last_tracked_ = r.odometry.tracked;
  if (r.odometry.tracked) p.T_WC = T_NC;  // the lost-frame rule: a lost frame is not absorbed into the map
  p.after_loss = stretches_.update(frame.timestamp, r.odometry.tracked, r.keyframe_id, r.loops);
  p.keyframe_id = r.keyframe_id;
  p.T_WK = T_NW_ * r.T_WK;
  for (const auto& [id, T_WK] : r.updated) p.updated[id] = T_NW_ * T_WK;
  if (note_)
    for (const auto& lc : r.loops) note_(loopNote(r, lc));
  return p;
}

FramePlacement RecordedPoses::place(const SensorFrame&) {
  if (next_ >= p_.size()) throw std::logic_error("RecordedPoses: more frames than recorded placements");
  return p_[next_++];
}

void SlamTrajectoryReport::addTo(nlohmann::json& extra) const {
  if (S_gt_W) {
    extra["S_gt_W"] = std::vector<double>(S_gt_W->data(), S_gt_W->data() + 16);  // column-major 4x4
    extra["S_gt_W_scale"] = scale;
  }
  if (has_ate) {
    extra["slam"]["ate_rmse_m"] = ate_rmse_m;
    extra["slam"]["path_length_m"] = path_length_m;
  }
}

SlamTrajectoryReport reportSlamTrajectory(const SlamRunner& slam) {
  SlamTrajectoryReport r;
  r.T_WC = slam.slam().trajectory();
  std::vector<Transform> est, gt;
  const auto& frames = slam.frames();
  for (std::size_t k = 0; k < frames.size(); ++k) {
    r.timestamps.push_back(frames[k].timestamp);
    if (k < r.T_WC.size() && frames[k].ground_truth) est.push_back(r.T_WC[k]), gt.push_back(*frames[k].ground_truth);
  }
  if (est.size() >= 3) {
    r.S_gt_W = eval::alignSim3WithAxes(est, gt);
    r.scale = std::cbrt(r.S_gt_W->topLeftCorner<3, 3>().determinant());
    eval::Trajectory e, g;
    e.T_WC = est, g.T_WC = gt;
    const auto err = eval::evaluateTrajectory(e, g);
    r.ate_rmse_m = err.ate_rmse_m;
    r.path_length_m = err.path_length_m;
    r.has_ate = true;
  }
  return r;
}

void runSlamPass(FrameSource& source, SlamRunner& slam, bool progress) {
  forEachFrame(source, "slam", progress, [&](const SensorFrame& frame) {
    const slam::SlamResult r = slam.track(frame);
    for (const auto& lc : r.loops)
      if (progress) std::fprintf(stderr, "\n%s\n", loopNote(r, lc).c_str());
  });
}

std::vector<std::optional<Transform>> finalSlamPoses(const SlamRunner& slam, std::size_t dataset_size) {
  std::vector<std::optional<Transform>> poses(dataset_size);
  const auto T = slam.slam().trajectory();
  const auto& frames = slam.frames();
  for (std::size_t k = 0; k < frames.size() && k < T.size(); ++k)
    if (frames[k].tracked && frames[k].index < dataset_size) poses[frames[k].index] = T[k];
  return poses;
}

}  // namespace fa::pipeline
