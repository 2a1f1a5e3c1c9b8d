#pragma once
// Reader of the EuRoC MAV / ASL dataset layout (format "euroc"), as the EuRoC MAV dataset
// documentation describes it, plus our label extension (mav0/fa_labels/, written by
// `fa sim --layout asl`). docs/euroc-layout.md describes the conventions.
//
//   mav0/cam0/sensor.yaml, mav0/cam1/sensor.yaml   T_BS (camera to body), resolution, pinhole
//                  intrinsics [fu, fv, cu, cv], radial-tangential distortion [k1, k2, p1, p2]
//   mav0/cam{0,1}/data.csv  "timestamp [ns],filename"; images in mav0/cam{0,1}/data/ (8-bit grey)
//   mav0/imu0/data.csv      timestamp [ns], gyroscope x y z [rad/s], accelerometer x y z [m/s^2]
//   mav0/imu0/sensor.yaml   T_BS of the IMU (identity in EuRoC); the noise figures are ignored
//   mav0/state_groundtruth_estimate0/data.csv   (optional) timestamp, p_RS_R, q_RS (w x y z), ...:
//                           the pose T_WS of the IMU S in the world, at its own rate
//   mav0/fa_labels/         (optional, ours) data.csv, {instance,class,part,room}/<filename>
//                           16-bit ids in cam0's distorted image geometry, scene.json tables
//
// Frames are the cam0 timestamps that cam1 also has (cam1 rows whose image is missing are
// dropped first). The images are rectified (cv::stereoRectify, zero disparity, alpha 0):
// camera() is the rectified left camera C, point_C = R1 point_cam0, and the right camera sits
// at +baseline along C's x axis. Frames have no depth (SensorRig::depth = false): depth comes
// from stereo matching. Timestamps are integer nanoseconds in the files, seconds (ns / 1e9)
// in the API; ground-truth poses are interpolated to the frame times (linear position,
// slerp rotation) and are nullopt outside the ground truth's span.
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/dataset/dataset.hpp"
#include "fa/dataset/ground_truth.hpp"

namespace fa::dataset {

/// One camera's sensor.yaml.
struct AslCameraCalibration {
  int width = 0, height = 0;           ///< resolution, px
  double fu = 0, fv = 0, cu = 0, cv = 0;  ///< pinhole intrinsics of the distorted image, px
  std::vector<double> distortion;      ///< radial-tangential k1, k2, p1, p2 (and k3 when given)
  Transform T_BS = Transform::Identity();  ///< camera to body
  double rate_hz = 0;                  ///< 0 when the file gives none
};

/// Reads a camera sensor.yaml (a leading "%YAML:1.0" line is skipped). Throws fa::InputError
/// naming the file when it is missing, is not YAML, or lacks or has malformed fields.
AslCameraCalibration readAslCameraYaml(const std::filesystem::path& file);

/// What the reader found while pairing the streams.
struct EurocSummary {
  std::size_t cam0_rows = 0, cam1_rows = 0;  ///< data rows of the two data.csv files
  std::size_t cam1_missing_images = 0;       ///< cam1 rows whose image file does not exist (dropped)
  std::size_t cam0_unpaired = 0;             ///< cam0 frames without a cam1 image at the same time (dropped)
  std::size_t cam1_unpaired = 0;             ///< cam1 images without a cam0 frame at the same time
  std::size_t frames = 0;                    ///< stereo pairs kept
  std::size_t imu_samples = 0;
  std::size_t ground_truth_rows = 0;
  std::size_t frames_with_pose = 0;          ///< frames inside the ground truth's span
  bool labels = false;                       ///< mav0/fa_labels/ was read
};

class EurocDataset : public Dataset {
 public:
  /// Opens the sequence folder (the one holding mav0/, or mav0/ itself); reads the YAML and
  /// CSV files, pairs the frames and computes the rectification maps. Throws fa::InputError
  /// naming the file on a missing or malformed file, unequal resolutions, stereo streams
  /// without shared timestamps, or an IMU that does not cover the frames.
  EurocDataset(const std::filesystem::path& root, const DatasetConfig& cfg = {});

  std::string format() const override { return "euroc"; }
  std::size_t size() const override { return frames_.size(); }
  /// The rectified left camera (same resolution as cam0).
  const PinholeCamera& camera() const override { return camera_; }
  std::optional<Transform> pose(std::size_t i) const override;
  double timestamp(std::size_t i) const override;
  /// The frame's timestamp as written (nanoseconds).
  std::int64_t timestampNs(std::size_t i) const;
  /// Rectified left image (CV_8UC3, the grey value in all three channels), no depth,
  /// the interpolated ground-truth pose, and the IMU samples in (t_{i-1}, t_i] (frame 0:
  /// every sample up to t_0). frame.right is left as it is (see loadRight).
  void load(std::size_t i, RgbdFrame& frame) const override;
  using Dataset::load;
  /// Rectified right image of frame i (CV_8UC3 grey).
  void loadRight(std::size_t i, cv::Mat& right) const override;
  void imuBetween(double t0, double t1, std::vector<ImuSample>& out) const override;

  /// True when mav0/fa_labels/ exists (the simulator's export).
  bool hasInstances() const override { return has_labels_; }
  cv::Mat loadInstances(std::size_t i) const override { return loadLabels(i, "instance"); }
  /// Per-pixel ids of one kind ("instance", "class", "part" or "room"), rectified like the
  /// left image (nearest neighbour; 0 outside cam0's view), CV_32SC1.
  cv::Mat loadLabels(std::size_t i, const std::string& kind) const;
  /// The label tables of mav0/fa_labels/scene.json (empty without labels).
  const GroundTruthTables& labelTables() const { return tables_; }

  /// No depth; stereo; the IMU when imu0/data.csv exists; poses when the ground truth covers
  /// a frame; instances with fa_labels; the rectified baseline and T_SC.
  SensorRig rig() const override;

  /// The mav0 folder that was read.
  const std::filesystem::path& mav0() const { return mav0_; }
  const EurocSummary& summary() const { return summary_; }
  const AslCameraCalibration& cam0() const { return cam0_; }
  const AslCameraCalibration& cam1() const { return cam1_; }
  /// The IMU's T_BS (identity when imu0/sensor.yaml is absent).
  const Transform& T_BS_imu() const { return T_BS_imu_; }
  /// Rectifying rotations: point_C = R1 point_cam0 (left), R2 point_cam1 (right).
  const Mat3& R1() const { return R1_; }
  const Mat3& R2() const { return R2_; }
  /// m, |P2(0,3) / P2(0,0)| of the rectified pair.
  double stereoBaseline() const { return baseline_; }
  /// Rectified left camera to IMU sensor: T_BS_imu^-1 T_BS0 R1^T.
  const Transform& T_SC() const { return T_SC_; }
  const std::vector<ImuSample>& imu() const { return imu_; }

 private:
  struct Frame {
    std::int64_t ns = 0;
    std::filesystem::path left, right;
    std::string label_file;  // file name inside fa_labels/<kind>/, when labelled
  };
  void checkIndex(std::size_t i) const;
  /// Decodes a grey camera image, checks its size and rectifies it with the given maps.
  void loadRectified(const std::filesystem::path& file, const cv::Mat& map_x, const cv::Mat& map_y,
                     cv::Mat& out) const;

  std::filesystem::path mav0_;
  AslCameraCalibration cam0_, cam1_;
  Transform T_BS_imu_ = Transform::Identity();
  PinholeCamera camera_;
  Mat3 R1_ = Mat3::Identity(), R2_ = Mat3::Identity();
  double baseline_ = 0;
  Transform T_SC_ = Transform::Identity();
  cv::Mat map0x_, map0y_, map1x_, map1y_;  // CV_32FC1 rectification maps
  std::vector<Frame> frames_;
  std::vector<std::optional<Transform>> poses_;
  std::vector<ImuSample> imu_;
  bool has_labels_ = false;
  GroundTruthTables tables_;
  EurocSummary summary_;
};

/// Opens an EuRoC / ASL sequence. Throws fa::InputError naming the file on any problem.
std::unique_ptr<Dataset> openEurocDataset(const std::filesystem::path& root, const DatasetConfig& cfg);

}  // namespace fa::dataset
