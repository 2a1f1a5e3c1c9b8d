#pragma once
// Reader of Microsoft 7-Scenes / 3DMatch sequences (format "7scenes"):
//   frame-NNNNNN.color.jpg   colour (resized to the depth size when different; 7-Scenes
//                            colour and depth are both 640x480 but not exactly registered)
//   frame-NNNNNN.depth.png   16-bit depth, millimetres; 0 and 65535 are invalid (-> 0)
//   frame-NNNNNN.pose.txt    4x4 T_WC; a matrix with non-finite entries means "no pose"
//   camera-intrinsics.txt    3x3 K of the depth camera
// The image size is that of the first depth image. Timestamps are i / cfg.fps seconds.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "fa/dataset/file_list_dataset.hpp"

namespace fa::dataset {

/// Raw 7-Scenes depth units per metre (millimetres).
inline constexpr double kSevenScenesDepthScale = 1000.0;
/// Raw 7-Scenes depth value the Kinect writes for "no measurement" besides 0.
inline constexpr unsigned kSevenScenesInvalidDepth = 65535;

class SevenScenesDataset : public FileListDataset {
 public:
  /// Opens the folder: lists the frames, checks that each frame's colour image exists,
  /// reads every pose file and the intrinsics. Throws fa::InputError naming the file.
  explicit SevenScenesDataset(const std::filesystem::path& root, const DatasetConfig& cfg = {});

  std::string format() const override { return "7scenes"; }
  /// The shared loading, then the Kinect's invalid code (65535) becomes 0 as well.
  void load(std::size_t i, RgbdFrame& frame) const override;
  using Dataset::load;  // load(i) returning a new frame
};

}  // namespace fa::dataset
