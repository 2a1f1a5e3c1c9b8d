#pragma once
// One RGB-D frame as every dataset reader returns it.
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

struct RgbdFrame {
  std::size_t index = 0;  ///< position in the sequence
  double timestamp = 0;   ///< seconds
  cv::Mat colour;         ///< CV_8UC3, OpenCV BGR order, colour camera
  cv::Mat depth;          ///< CV_32FC1, metres along the optical axis, 0 = invalid
  std::optional<Transform> T_WC;  ///< camera pose (camera to world), when the dataset has one
  /// IMU samples with timestamps in (previous frame, this frame]; empty without IMU.
  std::vector<ImuSample> imu;
};

}  // namespace fa
