#pragma once
// Reader of TUM RGB-D sequences (format "tum"), in two layouts:
//
//   Standard (the folder has depth.txt):
//     rgb.txt, depth.txt   "timestamp path" per line ('#' comments), paths relative to the folder
//     groundtruth.txt      optional TUM trajectory "t tx ty tz qx qy qz qw" (T_WC)
//   Frame i is the i-th depth image (in time order) that has an rgb image within
//   cfg.tum_max_time_diff seconds (the nearest one); depth images without one are skipped.
//   Its pose is interpolated (linear translation, slerp rotation) between the two
//   groundtruth samples bracketing the depth timestamp when both are within
//   tum_max_time_diff, else the nearest sample within it, else none.
//
//   Keyframes (rgb/ and depth/ folders, no depth.txt):
//     rgb/*.{jpg,png} and depth/*.png, each sorted by file name, image i = frame i
//     groundtruth.txt      line i = pose and timestamp of frame i
//
// Depth: 16-bit, kTumDepthScale units per metre (or the yaml's DepthMapFactor). Intrinsics
// come from the first TUM*.yaml in the folder (OpenCV-style "Camera.fx: 535.4" lines), else
// from the dataset.tum_* fields; the image size is that of the first depth image.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "fa/dataset/file_list_dataset.hpp"
#include "fa/dataset/trajectory_io.hpp"

namespace fa::dataset {

/// Raw TUM depth units per metre.
inline constexpr double kTumDepthScale = 5000.0;

/// Index of the value in time-sorted `sorted_times` nearest to t, when within max_dt seconds.
std::optional<std::size_t> nearestTime(const std::vector<double>& sorted_times, double t, double max_dt);

/// T_WC at time t from a time-sorted trajectory: interpolated between the two samples that
/// bracket t when both are within max_dt seconds of t (translation linearly, rotation by
/// slerp), else the nearest sample within max_dt, else nullopt.
std::optional<Transform> interpolatePose(const std::vector<StampedPose>& sorted, double t, double max_dt);

class TumDataset : public FileListDataset {
 public:
  /// Opens the folder (either layout): reads the lists and trajectory, checks that every
  /// listed image exists. Throws fa::InputError naming the file on any problem.
  explicit TumDataset(const std::filesystem::path& root, const DatasetConfig& cfg = {});

  std::string format() const override { return "tum"; }

  /// True for the rgb/ + depth/ + groundtruth.txt keyframe layout.
  bool keyframeLayout() const { return keyframes_; }
  /// The TUM*.yaml the intrinsics came from; empty when they came from the configuration.
  const std::filesystem::path& intrinsicsFile() const { return yaml_file_; }
  /// Raw depth units per metre in use.
  double depthScale() const { return depth_scale_; }
  /// Depth images of depth.txt skipped for lack of an rgb image within tum_max_time_diff.
  std::size_t skippedDepthImages() const { return skipped_; }

 private:
  void openStandard(const DatasetConfig& cfg);
  void openKeyframes();
  bool keyframes_ = false;
  std::filesystem::path yaml_file_;
  std::size_t skipped_ = 0;
};

}  // namespace fa::dataset
