#pragma once
// The part every file-per-frame reader shares: per-frame colour and depth files, poses,
// timestamps, one camera and one depth scale. A reader's constructor fills the lists; the
// accessors and the frame loading live here once.
#include <filesystem>
#include <optional>
#include <vector>

#include "fa/dataset/dataset.hpp"

namespace fa::dataset {

class FileListDataset : public Dataset {
 public:
  std::size_t size() const override { return depth_files_.size(); }
  const PinholeCamera& camera() const override { return camera_; }
  std::optional<Transform> pose(std::size_t i) const override;
  double timestamp(std::size_t i) const override;
  /// Depth (raw / depth_scale_, size checked against the camera), colour (resized to the
  /// depth size when different) and pose of frame i; no IMU.
  void load(std::size_t i, RgbdFrame& frame) const override;
  using Dataset::load;  // load(i) returning a new frame

 protected:
  explicit FileListDataset(std::filesystem::path root) : Dataset(std::move(root)) {}
  /// Throws std::out_of_range unless i < size().
  void checkIndex(std::size_t i) const;
  /// Timestamps i / fps for layouts that have none.
  void setUniformTimestamps(double fps);

  PinholeCamera camera_;
  double depth_scale_ = 1;  ///< raw depth units per metre
  std::vector<std::filesystem::path> colour_files_;  ///< frame i's colour image
  std::vector<std::filesystem::path> depth_files_;   ///< frame i's depth image
  std::vector<std::optional<Transform>> poses_;      ///< T_WC of frame i
  std::vector<double> timestamps_;                   ///< seconds
};

}  // namespace fa::dataset
