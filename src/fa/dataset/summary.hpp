#pragma once
// What `fa info` reports about a dataset: size, intrinsics, depth range, pose coverage,
// duration and trajectory length.
#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "fa/dataset/dataset.hpp"

namespace fa::dataset {

/// Resolution of the reported median depth: the median is that of the depths binned to
/// this width (metres); min and max are exact.
inline constexpr double kSummaryDepthBin_m = 0.001;

struct DatasetSummary {
  std::string format;
  std::size_t frames = 0;
  PinholeCamera camera;
  bool has_instances = false;
  std::size_t depth_frames_sampled = 0;
  std::size_t depth_pixels = 0;        ///< pixels of the sampled frames
  std::size_t depth_valid_pixels = 0;  ///< of which depth > 0 and finite
  std::optional<double> depth_min_m, depth_median_m, depth_max_m;  ///< none without valid pixels
  std::size_t frames_with_pose = 0;
  double pose_coverage = 0;  ///< frames_with_pose / frames
  double duration_s = 0;     ///< timestamp(last) - timestamp(first)
  double path_length_m = 0;  ///< sum of camera-centre distances between consecutive posed frames
};

/// Frame indices spread evenly over [0, frames - 1], first and last included; at most
/// `samples` of them (all frames when there are fewer).
std::vector<std::size_t> evenlySpacedFrames(std::size_t frames, std::size_t samples);

/// Summarises `ds`: reads every pose and timestamp, and loads `depth_samples` evenly spaced
/// frames (evenlySpacedFrames) for the depth statistics over their valid pixels, showing
/// fa::Progress on stderr. Throws fa::InputError from the reader on a bad frame, and when
/// depth_samples < 1.
DatasetSummary summarizeDataset(const Dataset& ds, int depth_samples);

}  // namespace fa::dataset
