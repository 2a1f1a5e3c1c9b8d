#pragma once
// The SLAM over a frame source's frames, shared by `fa slam`, `fa map --poses slam|slam-final`,
// `fa bench submaps` and the live pose source (pose_sources.hpp): picks the SLAM's depth
// input (the frame's depth, or depth from the frame's rectified stereo pair with
// slam.input=stereo), runs fa::slam::RgbdSlam on each frame (with the frame's IMU samples when
// the rig has an IMU and imu.enabled), and keeps the per-frame costs the paper's table reports
// (frontend, backend) with the lost frames and loop closures. It reads frames only, never a
// concrete reader.
#include <cstddef>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "fa/core/frame.hpp"
#include "fa/slam/rgbd_odometry.hpp"
#include "fa/slam/rgbd_slam.hpp"
#include "fa/slam/stereo_depth.hpp"

namespace fa::pipeline {

/// The configuration sections the SLAM reads (slam.*, loop.*, ba.*, stereo.*, imu.*).
struct SlamSettings {
  slam::OdometryConfig odometry;
  slam::LoopClosureConfig loop;
  slam::BundleAdjustmentConfig ba;
  slam::StereoDepthConfig stereo;
  slam::ImuConfig imu;
};

/// Per-frame costs and outcomes of a run, in frame order.
struct SlamStats {
  std::vector<double> frontend_ms, backend_ms, stereo_ms;
  std::vector<double> keyframe_backend_ms;  ///< backend_ms of the keyframes
  std::vector<double> ba_ms;                ///< local bundle adjustment per keyframe
  std::vector<double> optimise_ms;          ///< pose-graph optimisations (loop closures)
  std::vector<int> matches, inliers;
  std::vector<double> depth_overlap;        ///< the depth fallback's overlap check per frame (0: not run)
  std::vector<std::size_t> lost_frames;     ///< dataset indices of the frames tracking lost
  std::vector<std::size_t> depth_frames;    ///< dataset indices of the frames tracked by the depth fallback (slam.depth_fallback)
  std::vector<std::size_t> gyro_refused_frames;  ///< dataset indices of the frames whose PnP pose the gyroscope refused (slam.pnp_max_gyro_deviation)
  std::size_t frames = 0, keyframes = 0, loops = 0;
  std::size_t relocalisations = 0;        ///< keyframes relocalised across a tracking loss
  std::size_t gyro_factors = 0;           ///< gyroscope-only factors used (0: no IMU)
  std::size_t imu_factors = 0;            ///< full (accelerometer) factors used
  Vec3 gyro_bias = Vec3::Zero();          ///< final gyroscope bias estimate, rad/s
  Vec3 acc_bias = Vec3::Zero();           ///< final accelerometer bias estimate, m/s^2
  /// The inertial initialisation: the dataset frame at which it succeeded (-1: none), gravity
  /// in the SLAM's world, |g| before rescaling, and (synthetic sequences, whose world is
  /// z-up) the angle between the estimate and the true gravity, deg (-1: unknown).
  long inertial_init_frame = -1;
  Vec3 gravity_W = Vec3::Zero();
  double gravity_unconstrained = 0;
  double gravity_error_deg = -1;

  /// "tracked N frames ...: K keyframes, L loop closures, ..." and the per-frame costs.
  std::string summary() const;
  /// The IMU lines of summary().
  std::string imuSummary() const;
  /// Medians and means of the above (per-frame lists included when `lists`).
  nlohmann::json toJson(bool lists) const;
};

/// The progress note of an accepted loop closure (or relocalisation after a loss) of a frame:
/// "loop closure: keyframe A -> B (I inliers of M matches), K keyframes moved".
std::string loopNote(const slam::SlamResult& r, const slam::LoopClosure& lc);

class SlamRunner {
 public:
  /// `source` names the input in errors (the dataset folder). Throws fa::InputError when
  /// slam.input=stereo and the rig has no stereo pair, and std::invalid_argument for bad
  /// settings.
  SlamRunner(const PinholeCamera& camera, const SensorRig& rig, const SlamSettings& s, std::filesystem::path source);
  ~SlamRunner();

  /// Tracks one frame (frames in order): its IMU samples first, then the frame with its
  /// time. With stereo input (slam.input=stereo) the SLAM runs on depth matched from the
  /// frame's right image. Throws fa::InputError naming the source for a frame the SLAM
  /// rejects.
  slam::SlamResult track(const SensorFrame& frame);
  /// Whether the SLAM needs the frames' right images.
  bool needsRight() const { return stereo_ != nullptr; }

  /// Every frame tracked so far, in order (entry k belongs to the trajectory's pose k): its
  /// time, index, ground-truth pose (where the frame had one) and whether it was tracked.
  struct FrameRecord {
    double timestamp = 0;
    std::size_t index = 0;
    std::optional<Transform> ground_truth;
    bool tracked = false;
  };
  const std::vector<FrameRecord>& frames() const { return frames_; }

  const slam::RgbdSlam& slam() const { return slam_; }
  const SlamStats& stats() const { return stats_; }
  const std::string& input() const { return input_; }
  /// The SLAM reads the frames' IMU samples.
  bool usesImu() const { return use_imu_; }

 private:
  std::filesystem::path source_;
  slam::RgbdSlam slam_;
  std::unique_ptr<slam::StereoDepth> stereo_;
  cv::Mat stereo_depth_;
  bool use_imu_ = false;
  bool first_ = true;
  std::optional<Transform> first_pose_;  // with an IMU and ground truth (a z-up world): frame 0's T_WC
  std::vector<FrameRecord> frames_;
  std::string input_;
  SlamStats stats_;
};

}  // namespace fa::pipeline
