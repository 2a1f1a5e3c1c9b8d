#include "fa/dataset/seven_scenes.hpp"

#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/dataset/reader_util.hpp"
#include "fa/dataset/trajectory_io.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

namespace {

constexpr std::size_t kIntrinsicNumbers = 9;  // 3x3 K, row-major

// "frame-000012.depth.png" -> "frame-000012.<suffix>"
fs::path sibling(const fs::path& depth_file, std::string_view suffix) {
  const std::string name = depth_file.filename().string();
  const std::string stem = name.substr(0, name.size() - std::string_view(".depth.png").size());
  return depth_file.parent_path() / (stem + std::string(suffix));
}

}  // namespace

SevenScenesDataset::SevenScenesDataset(const fs::path& root, const DatasetConfig& cfg) : FileListDataset(root) {
  if (!(cfg.fps > 0)) throw InputError(root, fmt::format("dataset.fps must be positive, got {}", cfg.fps));
  depth_scale_ = detail::effectiveDepthScale(cfg, kSevenScenesDepthScale);

  const fs::path intrinsics = root / "camera-intrinsics.txt";
  std::vector<double> K;
  for (const auto& line : detail::readDataLines(intrinsics)) {
    const auto row = detail::parseNumbers(line.text, intrinsics, line.number);
    K.insert(K.end(), row.begin(), row.end());
  }
  if (K.size() != kIntrinsicNumbers)
    throw InputError(intrinsics, fmt::format("expected {} numbers (a 3x3 matrix K), got {}", kIntrinsicNumbers, K.size()));

  for (const auto& f : detail::listNumbered(root, "frame-", ".depth.png")) {
    depth_files_.push_back(f.path);
    colour_files_.push_back(sibling(f.path, ".color.jpg"));
    detail::requireFile(colour_files_.back());
    const fs::path pose_file = sibling(f.path, ".pose.txt");
    const Mat4 M = readMatrix4File(pose_file);
    if (!M.allFinite()) {
      poses_.push_back(std::nullopt);
    } else {
      if (!isRigidMatrix(M)) throw InputError(pose_file, "not a rigid transform");
      poses_.push_back(fromMatrix(M));
    }
  }
  if (depth_files_.empty()) throw InputError(root, "no depth images (frame-NNNNNN.depth.png) found");

  const cv::Size size = detail::depthImageSize(depth_files_.front());
  camera_ = {size.width, size.height, K[0], K[4], K[2], K[5]};
  if (!camera_.valid()) throw InputError(intrinsics, "invalid intrinsics: " + camera_.toString());
  setUniformTimestamps(cfg.fps);
}

void SevenScenesDataset::load(std::size_t i, RgbdFrame& frame) const {
  FileListDataset::load(i, frame);
  // Raw values are integers, so everything above the last valid value is the invalid code.
  const float invalid_m = float((kSevenScenesInvalidDepth - 0.5) / depth_scale_);
  for (int r = 0; r < frame.depth.rows; ++r) {
    float* row = frame.depth.ptr<float>(r);
    for (int c = 0; c < frame.depth.cols; ++c)
      if (row[c] > invalid_m) row[c] = 0;
  }
}

}  // namespace fa::dataset
