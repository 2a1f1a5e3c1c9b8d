#include "fa/dataset/file_list_dataset.hpp"

#include <stdexcept>

#include <fmt/format.h>

#include "fa/dataset/reader_util.hpp"

namespace fa::dataset {

void FileListDataset::checkIndex(std::size_t i) const {
  if (i >= size()) throw std::out_of_range(fmt::format("frame {} of {} ({})", i, size(), root_.string()));
}

void FileListDataset::setUniformTimestamps(double fps) {
  timestamps_.resize(depth_files_.size());
  for (std::size_t i = 0; i < timestamps_.size(); ++i) timestamps_[i] = double(i) / fps;
}

std::optional<Transform> FileListDataset::pose(std::size_t i) const {
  checkIndex(i);
  return poses_[i];
}

double FileListDataset::timestamp(std::size_t i) const {
  checkIndex(i);
  return timestamps_[i];
}

void FileListDataset::load(std::size_t i, RgbdFrame& frame) const {
  checkIndex(i);
  frame.index = i;
  frame.timestamp = timestamps_[i];
  frame.T_WC = poses_[i];
  frame.imu.clear();
  detail::loadDepthChecked(depth_files_[i], depth_scale_, camera_, frame.depth);
  detail::loadColourResized(colour_files_[i], camera_.width, camera_.height, frame.colour);
}

}  // namespace fa::dataset
