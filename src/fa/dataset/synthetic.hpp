#pragma once
// Reader of the simulator's output (format "synthetic", written by fa sim): the Replica
// layout (see replica.hpp) plus, per frame, semantic/{instance,class,part,room}%06d.png
// (16-bit ids) and right/frame%06d.jpg, and per sequence timestamps.txt, imu.csv (EuRoC
// columns) and scene.json (class, part, room and instance tables). docs/synthetic-dataset.md
// describes the layout.
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "fa/dataset/replica.hpp"

namespace fa::dataset {

class SyntheticDataset : public ReplicaDataset {
 public:
  /// Opens the folder; reads scene.json, timestamps.txt and imu.csv eagerly. Throws
  /// fa::InputError naming the file on a missing or malformed file.
  SyntheticDataset(const std::filesystem::path& root, const DatasetConfig& cfg);

  /// Colour, depth, pose, and the IMU samples with timestamps in (t_{i-1}, t_i] (frame 0:
  /// every sample up to t_0).
  void load(std::size_t i, RgbdFrame& frame) const override;
  using Dataset::load;

  bool hasInstances() const override { return true; }
  cv::Mat loadInstances(std::size_t i) const override;
  /// Per-pixel ids of one kind: "instance", "class", "part" or "room" (CV_32SC1).
  cv::Mat loadLabels(std::size_t i, const std::string& kind) const;
  /// Depth, poses, instances, and stereo (sim.stereo) and the IMU with their extrinsics.
  SensorRig rig() const override;
  /// Right image of the stereo pair (CV_8UC3 BGR); throws if the sequence has none.
  void loadRight(std::size_t i, cv::Mat& right) const override;
  void imuBetween(double t0, double t1, std::vector<ImuSample>& out) const override;
  bool hasStereo() const { return stereo_; }
  double stereoBaseline() const { return baseline_; }

  const std::vector<std::string>& classNames() const { return class_names_; }
  /// Class id of each instance id (index 0 = none).
  const std::vector<int>& instanceClasses() const { return instance_class_; }
  /// Room id of each instance id (index 0 = none, 0 = not in a room).
  const std::vector<int>& instanceRooms() const { return instance_room_; }
  /// Part id -> part name ("seat") and the class id it belongs to (index 0 = none).
  const std::vector<std::string>& partNames() const { return part_names_; }
  const std::vector<int>& partClasses() const { return part_class_; }
  /// Room id -> room name ("kitchen 1") and type ("kitchen"); index 0 = none.
  const std::vector<std::string>& roomNames() const { return room_names_; }
  const std::vector<std::string>& roomTypes() const { return room_types_; }
  const std::vector<ImuSample>& imu() const { return imu_; }
  /// IMU extrinsics: camera to IMU sensor frame.
  const Transform& T_SC() const { return T_SC_; }

 private:
  std::vector<std::string> class_names_;
  std::vector<int> instance_class_, instance_room_;
  std::vector<std::string> part_names_, room_names_, room_types_;
  std::vector<int> part_class_;
  std::vector<ImuSample> imu_;
  Transform T_SC_ = Transform::Identity();
  bool stereo_ = false;
  double baseline_ = 0;
};

/// Opens a synthetic dataset folder. Throws fa::InputError naming the file on any problem.
std::unique_ptr<Dataset> openSyntheticDataset(const std::filesystem::path& root, const DatasetConfig& cfg);

}  // namespace fa::dataset
