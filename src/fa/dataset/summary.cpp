#include "fa/dataset/summary.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/core/progress.hpp"

namespace fa::dataset {

std::vector<std::size_t> evenlySpacedFrames(std::size_t frames, std::size_t samples) {
  std::vector<std::size_t> out;
  if (frames == 0 || samples == 0) return out;
  const std::size_t n = std::min(frames, samples);
  if (n == 1) return {0};
  for (std::size_t k = 0; k < n; ++k)
    out.push_back(std::size_t(std::llround(double(k) * double(frames - 1) / double(n - 1))));
  return out;
}

DatasetSummary summarizeDataset(const Dataset& ds, int depth_samples) {
  if (depth_samples < 1)
    throw InputError("dataset.info_depth_samples", fmt::format("must be at least 1, got {}", depth_samples));
  DatasetSummary s;
  s.format = ds.format();
  s.frames = ds.size();
  s.camera = ds.camera();
  s.has_instances = ds.hasInstances();

  std::optional<Vec3> previous_centre_W;
  for (std::size_t i = 0; i < s.frames; ++i) {
    const auto T_WC = ds.pose(i);
    if (!T_WC) continue;
    ++s.frames_with_pose;
    const Vec3 centre_W = T_WC->translation();
    if (previous_centre_W) s.path_length_m += (centre_W - *previous_centre_W).norm();
    previous_centre_W = centre_W;
  }
  s.pose_coverage = s.frames ? double(s.frames_with_pose) / double(s.frames) : 0.0;
  s.duration_s = s.frames ? ds.timestamp(s.frames - 1) - ds.timestamp(0) : 0.0;

  // Depth histogram with kSummaryDepthBin_m bins, grown as deeper values appear.
  std::vector<std::size_t> histogram;
  double min_m = std::numeric_limits<double>::infinity(), max_m = 0;
  const auto indices = evenlySpacedFrames(s.frames, std::size_t(depth_samples));
  Progress progress("info: depth", indices.size());
  RgbdFrame frame;
  for (std::size_t k = 0; k < indices.size(); ++k) {
    ds.load(indices[k], frame);
    s.depth_pixels += frame.depth.total();
    for (int r = 0; r < frame.depth.rows; ++r) {
      const float* row = frame.depth.ptr<float>(r);
      for (int c = 0; c < frame.depth.cols; ++c) {
        const double d = row[c];
        if (!(d > 0) || !std::isfinite(d)) continue;
        ++s.depth_valid_pixels;
        min_m = std::min(min_m, d);
        max_m = std::max(max_m, d);
        const auto bin = std::size_t(d / kSummaryDepthBin_m);
        if (bin >= histogram.size()) histogram.resize(bin + 1, 0);
        ++histogram[bin];
      }
    }
    progress.update(k + 1);
  }
  progress.finish();
  s.depth_frames_sampled = indices.size();

  if (s.depth_valid_pixels > 0) {
    s.depth_min_m = min_m;
    s.depth_max_m = max_m;
    const std::size_t half = (s.depth_valid_pixels + 1) / 2;
    std::size_t cumulative = 0;
    for (std::size_t b = 0; b < histogram.size(); ++b) {
      cumulative += histogram[b];
      if (cumulative >= half) {
        s.depth_median_m = std::clamp((double(b) + 0.5) * kSummaryDepthBin_m, min_m, max_m);
        break;
      }
    }
  }
  return s;
}

}  // namespace fa::dataset
