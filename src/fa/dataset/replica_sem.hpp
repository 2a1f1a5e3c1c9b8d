#pragma once
// Reader of Replica with semantic ground truth (format "replica-sem"):
//   rgb/NNNN.png        colour (resized to the depth size when different)
//   depth/NNNN.png      16-bit depth, millimetres (kReplicaSemDepthScale units per metre), 0 = invalid
//   instance/NNNN.png   16-bit per-pixel instance id (0 = none)
//   traj.txt            one row-major 4x4 T_WC per line, line k = k-th depth image
//   info_semantic.json  optional: "classes" [{id, name}], "id_to_label" (instance id -> class
//                       id, negative = void)
// Intrinsics are the dataset.replica_sem_* fields; the image size is that of the first
// depth image. Timestamps are i / cfg.fps seconds.
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "fa/dataset/file_list_dataset.hpp"

namespace fa::dataset {

/// Raw replica-sem depth units per metre (millimetres).
inline constexpr double kReplicaSemDepthScale = 1000.0;

class ReplicaSemDataset : public FileListDataset {
 public:
  /// Opens the folder: lists the images (checking that each frame's rgb, depth and instance
  /// files exist), reads traj.txt and, when present, info_semantic.json. Throws
  /// fa::InputError naming the file on any problem.
  explicit ReplicaSemDataset(const std::filesystem::path& root, const DatasetConfig& cfg = {});

  std::string format() const override { return "replica-sem"; }
  bool hasInstances() const override { return true; }
  /// Instance ids of frame i, CV_32SC1 of the camera size (0 = none).
  cv::Mat loadInstances(std::size_t i) const override;

  /// Whether info_semantic.json was present (otherwise the class maps below are empty).
  bool hasClassInfo() const { return !class_names_.empty(); }
  /// Class id -> class name, from info_semantic.json "classes".
  const std::map<int, std::string>& classNames() const { return class_names_; }
  /// info_semantic.json "id_to_label": element k is the class id of instance k (negative = void).
  const std::vector<int>& instanceToClass() const { return instance_to_class_; }
  /// Class id of an instance; nullopt for void (negative) or unknown instance ids.
  std::optional<int> classOfInstance(int instance_id) const;
  /// Name of a class id; nullopt when unknown.
  std::optional<std::string> className(int class_id) const;

 private:
  void readSemanticInfo(const std::filesystem::path& file);

  std::vector<std::filesystem::path> instance_files_;
  std::map<int, std::string> class_names_;
  std::vector<int> instance_to_class_;
};

}  // namespace fa::dataset
