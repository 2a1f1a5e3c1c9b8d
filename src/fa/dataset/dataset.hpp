#pragma once
// One interface for every RGB-D dataset layout we read.
//
// Formats (chosen from the folder's contents, or forced with dataset.format / --format):
//   replica      NICE-SLAM Replica render: results/frame%06d.jpg, results/depth%06d.png
//                (metres = value / 6553.5), traj.txt, cam_params.json (here or one level up)
//   replica-sem  Replica office0 with instance ground truth: rgb/NNNN.png, depth/NNNN.png
//                (millimetres), instance/NNNN.png, info_semantic.json, traj.txt
//   7scenes      Microsoft 7-Scenes / 3DMatch: frame-NNNNNN.{color.jpg,depth.png,pose.txt},
//                camera-intrinsics.txt
//   tum          TUM RGB-D: rgb.txt, depth.txt, groundtruth.txt (timestamp association), or
//                the keyframe variant rgb/, depth/, groundtruth.txt with line i = image i;
//                intrinsics from a TUM*.yaml in the folder or the dataset.tum_* fields
//   synthetic    our simulator's output (fa sim): the replica layout plus scene.json,
//                semantic/, imu.csv, right/
//   euroc        EuRoC MAV / ASL: mav0/cam0, mav0/cam1 (data.csv, data/, sensor.yaml),
//                mav0/imu0, optional mav0/state_groundtruth_estimate0 and mav0/fa_labels
//                (fa sim --layout asl); a rectified grey stereo pair without depth
// Poses are camera-to-world (T_WC) with OpenCV camera axes.
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/frame.hpp"

namespace fa::dataset {

struct DatasetConfig {
  std::string format = "auto";     ///< auto, replica, replica-sem, 7scenes, tum, synthetic, euroc
  double depth_scale = 0;          ///< raw depth units per metre; 0 = the format's own value
  double tum_max_time_diff = 0.02; ///< s, TUM rgb/depth/pose association tolerance
  double tum_fx = 535.4, tum_fy = 539.2, tum_cx = 320.1, tum_cy = 247.6;  ///< px, TUM fallback intrinsics
  double replica_sem_fx = 600, replica_sem_fy = 600, replica_sem_cx = 599.5, replica_sem_cy = 339.5;
  double fps = 30;                 ///< Hz, frame rate for layouts without timestamps
  int info_depth_samples = 20;     ///< frames sampled by fa info for the depth range

  template <class V>
  void visit(V&& v) {
    v("format", format, "", "dataset layout: auto, replica, replica-sem, 7scenes, tum, synthetic, euroc");
    v("depth_scale", depth_scale, "units/m", "raw depth units per metre (0 = the format's default)");
    v("tum_max_time_diff", tum_max_time_diff, "s", "TUM timestamp association tolerance");
    v("tum_fx", tum_fx, "px", "TUM focal length x when the folder has no TUM*.yaml");
    v("tum_fy", tum_fy, "px", "TUM focal length y when the folder has no TUM*.yaml");
    v("tum_cx", tum_cx, "px", "TUM principal point x when the folder has no TUM*.yaml");
    v("tum_cy", tum_cy, "px", "TUM principal point y when the folder has no TUM*.yaml");
    v("replica_sem_fx", replica_sem_fx, "px", "replica-sem focal length x");
    v("replica_sem_fy", replica_sem_fy, "px", "replica-sem focal length y");
    v("replica_sem_cx", replica_sem_cx, "px", "replica-sem principal point x");
    v("replica_sem_cy", replica_sem_cy, "px", "replica-sem principal point y");
    v("fps", fps, "Hz", "frame rate assumed for layouts without timestamps");
    v("info_depth_samples", info_depth_samples, "frames", "frames sampled by fa info for the depth range");
  }
};

class Dataset {
 public:
  virtual ~Dataset() = default;

  virtual std::string format() const = 0;
  const std::filesystem::path& root() const { return root_; }
  /// Number of frames.
  virtual std::size_t size() const = 0;
  /// Intrinsics of the depth image (colour is registered to it, or close to it).
  virtual const PinholeCamera& camera() const = 0;
  /// Camera pose T_WC of frame i, without loading images; nullopt when frame i has none.
  virtual std::optional<Transform> pose(std::size_t i) const = 0;
  /// Timestamp of frame i in seconds.
  virtual double timestamp(std::size_t i) const = 0;
  /// Loads frame i into `frame`, reusing its buffers when they fit. Throws fa::InputError
  /// naming the file on any problem (missing, truncated, wrong size or type).
  virtual void load(std::size_t i, RgbdFrame& frame) const = 0;
  RgbdFrame load(std::size_t i) const {
    RgbdFrame f;
    load(i, f);
    return f;
  }
  /// Per-pixel ground-truth instance ids (CV_32SC1, 0 = none) when the layout has them.
  virtual bool hasInstances() const { return false; }
  virtual cv::Mat loadInstances(std::size_t i) const;

  /// What the frames provide (depth, stereo, IMU, ground-truth poses, instances) and the
  /// sensors' geometry. The default: depth, poses when frame 0 has one, instances as
  /// hasInstances(); readers with stereo or an IMU override it.
  virtual SensorRig rig() const;
  /// The rectified right image of frame i (SensorFrame::right) when rig().stereo. Throws
  /// fa::InputError naming the file on a problem, or when the layout has no stereo.
  virtual void loadRight(std::size_t i, cv::Mat& right) const;
  /// The IMU samples with timestamps in (t0, t1], in order, into `out` (cleared first);
  /// nothing without an IMU. Frame sources use it to give each frame the samples since the
  /// previous frame they delivered, frames skipped or not.
  virtual void imuBetween(double t0, double t1, std::vector<ImuSample>& out) const { out.clear(); }

 protected:
  explicit Dataset(std::filesystem::path root) : root_(std::move(root)) {}
  std::filesystem::path root_;
};

/// The format name the folder's contents match, checked in this order: results/ (replica,
/// or synthetic when scene.json is there too), depth/ + instance/ (replica-sem), depth.txt
/// or rgb/ + depth/ (tum), frame-NNNNNN.depth.png files (7scenes), mav0/cam0/data.csv or
/// (a mav0 folder) cam0/data.csv (euroc). Only looks at names;
/// the reader checks the files. Throws fa::InputError (listing what was looked for) if
/// none matches, or if the folder does not exist.
std::string detectFormat(const std::filesystem::path& root);
/// Opens a dataset folder with the reader for cfg.format ("auto" = detectFormat); a
/// positive cfg.depth_scale replaces the format's depth scale. Throws fa::InputError naming
/// the file on any problem found while opening, or for an unknown format name.
std::unique_ptr<Dataset> openDataset(const std::filesystem::path& root, const DatasetConfig& cfg = {});

}  // namespace fa::dataset
