#include "fa/pipeline/slam_runner.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/core/progress.hpp"
#include "fa/pipeline/map_builder.hpp"

namespace fa::pipeline {
namespace {
double mean(const std::vector<double>& v) {
  double sum = 0;
  for (double x : v) sum += x;
  return v.empty() ? 0.0 : sum / double(v.size());
}
}  // namespace

SlamRunner::SlamRunner(const PinholeCamera& camera, const SensorRig& rig, const SlamSettings& s, std::filesystem::path source)
    : source_(std::move(source)), slam_(s.odometry, s.loop, camera, s.ba, s.imu), input_(s.odometry.input) {
  if (rig.imu && s.imu.enabled) {
    use_imu_ = true;
    slam_.setImuExtrinsics(rig.T_SC);
  }
  if (input_ == "stereo") {
    if (!rig.stereo) throw InputError(source_, "slam.input=stereo needs a sequence with right images (fa sim with sim.stereo=true, or a stereo layout)");
    // A rig without depth has its frames' depth matched from the same pair already
    // (DatasetSource): the SLAM uses that one instead of matching again.
    if (rig.depth) stereo_ = std::make_unique<slam::StereoDepth>(s.stereo, camera, rig.stereo_baseline);
  }
}

SlamRunner::~SlamRunner() = default;

slam::SlamResult SlamRunner::track(const SensorFrame& frame) {
  slam::SlamResult r;
  const std::size_t index = frame.index;
  if (first_) {
    first_ = false;
    if (use_imu_) first_pose_ = frame.T_WC;
  }
  try {
    if (stereo_) {
      if (frame.right.empty()) throw std::invalid_argument("slam.input=stereo: the frame has no right image");
      Stopwatch sw;
      stereo_->compute(frame.colour, frame.right, stereo_depth_);
      stats_.stereo_ms.push_back(sw.lap());
    }
    const cv::Mat& depth = stereo_ ? stereo_depth_ : frame.depth;
    if (use_imu_) {
      // The IMU samples up to this frame's time, then the frame with its time.
      for (const ImuSample& m : frame.imu) slam_.addImu(m);
      r = slam_.track(frame.colour, depth, frame.timestamp);
    } else {
      r = slam_.track(frame.colour, depth);
    }
  } catch (const std::invalid_argument& e) {
    throw InputError(source_, fmt::format("frame {}: {}", index, e.what()));
  }
  frames_.push_back({frame.timestamp, index, frame.T_WC, r.odometry.tracked});
  SlamStats& st = stats_;
  st.frontend_ms.push_back(r.frontend_ms), st.backend_ms.push_back(r.backend_ms);
  if (r.odometry.keyframe) st.keyframe_backend_ms.push_back(r.backend_ms), st.ba_ms.push_back(r.ba_ms);
  if (r.loop_closed) st.optimise_ms.push_back(r.optimise_ms);
  st.matches.push_back(r.odometry.matches), st.inliers.push_back(r.odometry.inliers);
  st.depth_overlap.push_back(r.odometry.overlap);
  if (!r.odometry.tracked) st.lost_frames.push_back(index);
  if (r.odometry.depth_tracked) st.depth_frames.push_back(index);
  if (r.odometry.gyro_refused) st.gyro_refused_frames.push_back(index);
  ++st.frames;
  st.keyframes = slam_.keyframes();
  st.loops = slam_.loops().size();
  st.gyro_factors = slam_.gyroFactors();
  st.relocalisations = slam_.relocalisations();
  st.gyro_bias = slam_.gyroBias();
  st.imu_factors = slam_.imuFactors();
  st.acc_bias = slam_.accBias();
  if (slam_.inertialInitialised() && st.inertial_init_frame < 0) {
    st.inertial_init_frame = long(index);
    st.gravity_W = slam_.gravityW();
    st.gravity_unconstrained = slam_.initResult().gravity_unconstrained;
    // The SLAM's world is the first frame's camera: the true gravity there is R_WC0^T (0, 0, -1)
    // for a z-up ground-truth world (the simulator's, EuRoC's).
    if (first_pose_) {
      const Vec3 g_true = first_pose_->linear().transpose() * Vec3(0, 0, -1);
      st.gravity_error_deg = std::acos(std::clamp(g_true.dot(st.gravity_W.normalized()), -1.0, 1.0)) * 180.0 / M_PI;
    }
  }
  return r;
}

std::string loopNote(const slam::SlamResult& r, const slam::LoopClosure& lc) {
  return fmt::format("{}: keyframe {} -> {} ({} inliers of {} matches), {} keyframes moved",
                     r.relocalised ? "relocalised after a loss" : "loop closure", lc.from, lc.to, lc.inliers, lc.matches,
                     r.updated.size());
}

std::string SlamStats::summary() const {
  return fmt::format("{} frames: {} keyframes, {} loop closures, {} frames lost{}, {} relocalised after a loss, {} tracked by the "
                     "depth fallback, {} PnP poses refused by the gyroscope\n"
                     "  per frame: frontend median {:.1f} ms; backend mean {:.2f} ms (median {:.2f} ms per keyframe){}{}",
                     frames, keyframes, loops, lost_frames.size(),
                     lost_frames.empty() ? "" : fmt::format(" (first at frame {})", lost_frames.front()), relocalisations,
                     depth_frames.size(), gyro_refused_frames.size(),
                     median(frontend_ms),
                     mean(backend_ms), median(keyframe_backend_ms),
                     stereo_ms.empty() ? "" : fmt::format("; stereo depth median {:.1f} ms", median(stereo_ms)),
                     gyro_factors + imu_factors ? imuSummary() : "");
}

std::string SlamStats::imuSummary() const {
  std::string s = fmt::format("\n  IMU: {} gyroscope factors, {} full factors; bias estimates ({:.5f}, {:.5f}, {:.5f}) rad/s, "
                              "({:.4f}, {:.4f}, {:.4f}) m/s^2",
                              gyro_factors, imu_factors, gyro_bias.x(), gyro_bias.y(), gyro_bias.z(), acc_bias.x(), acc_bias.y(),
                              acc_bias.z());
  if (inertial_init_frame < 0) return s + "\n  inertial initialisation: not done (imu.accelerometer off, or too few tracked keyframes)";
  return s + fmt::format("\n  inertial initialisation at frame {}: |g| {:.3f} m/s^2 before rescaling{}", inertial_init_frame,
                         gravity_unconstrained,
                         gravity_error_deg >= 0 ? fmt::format(", direction {:.2f} deg from the truth", gravity_error_deg) : "");
}

nlohmann::json SlamStats::toJson(bool lists) const {
  nlohmann::json j;
  j["frames"] = frames;
  j["keyframes"] = keyframes;
  j["loop_closures"] = loops;
  j["relocalisations"] = relocalisations;
  j["frames_lost"] = lost_frames.size();
  j["lost_frames"] = lost_frames;
  j["frames_depth_tracked"] = depth_frames.size();
  j["depth_tracked_frames"] = depth_frames;
  j["pnp_gyro_refused_frames"] = gyro_refused_frames;
  j["frontend_ms_median"] = median(frontend_ms);
  j["backend_ms_mean"] = mean(backend_ms);
  j["backend_ms_median_per_keyframe"] = median(keyframe_backend_ms);
  j["ba_ms_median_per_keyframe"] = median(ba_ms);
  j["gyro_factors"] = gyro_factors;
  j["gyro_bias"] = {gyro_bias.x(), gyro_bias.y(), gyro_bias.z()};
  j["imu_factors"] = imu_factors;
  j["acc_bias"] = {acc_bias.x(), acc_bias.y(), acc_bias.z()};
  j["inertial_init_frame"] = inertial_init_frame;
  if (inertial_init_frame >= 0) {
    j["gravity_W"] = {gravity_W.x(), gravity_W.y(), gravity_W.z()};
    j["gravity_unconstrained"] = gravity_unconstrained;
    if (gravity_error_deg >= 0) j["gravity_error_deg"] = gravity_error_deg;
  }
  if (!stereo_ms.empty()) j["stereo_depth_ms_median"] = median(stereo_ms);
  if (lists) {
    j["frontend_ms"] = frontend_ms;
    j["backend_ms"] = backend_ms;
    j["optimise_ms"] = optimise_ms;
    j["matches"] = matches;
    j["inliers"] = inliers;
    j["depth_overlap"] = depth_overlap;
  }
  return j;
}

}  // namespace fa::pipeline
