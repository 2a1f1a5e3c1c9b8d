#pragma once
// Reader of the NICE-SLAM Replica layout (format "replica"):
//   results/frame%06d.jpg   colour (any size; resized to the depth size when different)
//   results/depth%06d.png   16-bit depth, metres = value / scale
//   traj.txt                one row-major 4x4 T_WC per line, line k = k-th depth image
//   cam_params.json         {"camera": {"w", "h", "fx", "fy", "cx", "cy", "scale"}} (pixels;
//                           scale = raw depth units per metre), in the folder or one level up
// Frames are the depth images found, in numeric order; frame i has the colour image with
// the same number. Timestamps are i / cfg.fps seconds. cfg.depth_scale > 0 replaces the
// cam_params.json scale.
//
// Derived readers (the simulator's "synthetic" layout) reuse the constructor that takes a
// format name and may extend the protected members after it has run.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "fa/dataset/file_list_dataset.hpp"

namespace fa::dataset {

/// Raw Replica depth units per metre when cam_params.json gives no "scale".
inline constexpr double kReplicaDepthScale = 6553.5;

class ReplicaDataset : public FileListDataset {
 public:
  /// Opens the folder; reads cam_params.json and traj.txt and lists the images (files are
  /// checked to exist, images are decoded only by load()). Throws fa::InputError naming the
  /// file on a missing or malformed file, or when traj.txt has fewer poses than frames.
  explicit ReplicaDataset(const std::filesystem::path& root, const DatasetConfig& cfg = {});

  std::string format() const override { return format_; }

  /// Raw depth units per metre in use.
  double depthScale() const { return depth_scale_; }
  /// The cam_params.json that was read (in the folder or its parent).
  const std::filesystem::path& camParamsFile() const { return cam_params_file_; }

 protected:
  /// Reads the Replica layout of `root` and reports `format` as its format name.
  ReplicaDataset(const std::filesystem::path& root, const DatasetConfig& cfg, std::string format);
  std::string format_;
  std::filesystem::path cam_params_file_;
  std::filesystem::path trajectory_file_;
};

}  // namespace fa::dataset
