#include "fa/pipeline/map_builder.hpp"

#include <algorithm>

#include "fa/core/progress.hpp"

namespace fa::pipeline {

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts) {
  MapBuildResult r{map::OccupancyMap(cfg)};
  const std::size_t every = std::max<std::size_t>(1, opts.every);
  std::size_t total = (ds.size() + every - 1) / every;
  if (opts.max_frames) total = std::min(total, opts.max_frames);
  Progress bar("map", total);
  RgbdFrame frame;
  cv::Mat ids;
  Vec3 down_sum = Vec3::Zero();
  const bool use_ids = opts.instance_segments && ds.hasInstances();
  for (std::size_t k = 0; k < total; ++k) {
    const std::size_t i = k * every;
    ds.load(i, frame);
    if (!frame.T_WC) {
      ++r.skipped_no_pose;
      continue;
    }
    map::IntegrationInput in;
    in.depth = &frame.depth;
    in.depth_camera = ds.camera();
    in.T_KC = *frame.T_WC;
    if (opts.colour) {
      in.colour = &frame.colour;
      in.colour_camera = ds.camera();
    }
    if (use_ids) {
      ids = ds.loadInstances(i);
      in.segments = &ids;
      in.segment_camera = ds.camera();
    }
    r.stats.push_back(r.map.integrate(in));
    down_sum += frame.T_WC->linear().col(1);  // camera y points down in OpenCV axes
    ++r.frames;
    if (opts.progress) bar.update(k + 1);
  }
  if (opts.progress) bar.finish();
  if (down_sum.norm() > 0) r.up_K = -down_sum.normalized();
  return r;
}

}  // namespace fa::pipeline
