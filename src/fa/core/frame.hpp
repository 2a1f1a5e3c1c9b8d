#pragma once
// One sensor frame, as every frame source (dataset reader, simulator, live driver) delivers
// it, and the description of what a source's sensors provide (SensorRig).
#include <cstddef>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/core/transform.hpp"

namespace fa {

/// One IMU measurement in the sensor frame S.
struct ImuSample {
  double timestamp = 0;  ///< seconds
  Vec3 acc_S = Vec3::Zero();  ///< specific force (accelerometer), m/s^2
  Vec3 gyr_S = Vec3::Zero();  ///< angular velocity (gyroscope), rad/s
};

/// One frame of every source. Images are those of the (rectified) reference camera C; what a
/// source does not provide stays empty (see SensorRig).
struct SensorFrame {
  std::size_t index = 0;  ///< position in the source's sequence
  double timestamp = 0;   ///< seconds
  cv::Mat colour;         ///< CV_8UC3, OpenCV BGR order (a grey camera: the grey value in all three)
  cv::Mat depth;          ///< CV_32FC1, metres along the optical axis, 0 = invalid; empty without depth
  /// CV_8UC3 right image of a rectified stereo pair (same intrinsics, the right camera at
  /// +baseline along C's x axis); empty unless the source has stereo and it was asked for.
  cv::Mat right;
  std::optional<Transform> T_WC;  ///< ground-truth camera pose (camera to world), where known
  /// IMU samples with timestamps in (previous frame, this frame]; frame 0: every sample up to
  /// its time. Empty without IMU.
  std::vector<ImuSample> imu;
};
/// The name the readers used before frames carried stereo and IMU.
using RgbdFrame = SensorFrame;

/// What a frame source provides, and the geometry of its sensors.
struct SensorRig {
  bool depth = true;       ///< frames carry a depth image (false: depth must come from stereo)
  bool stereo = false;     ///< a rectified right image can be loaded (SensorFrame::right)
  bool imu = false;        ///< frames carry IMU samples
  bool poses = false;      ///< frames carry ground-truth poses T_WC
  bool instances = false;  ///< per-pixel ground-truth instance ids exist
  double stereo_baseline = 0;  ///< m, rectified pair: right camera at +baseline along C's x
  Transform T_SC = Transform::Identity();  ///< camera to IMU sensor (with imu)
};

}  // namespace fa
