#include "fa/pipeline/map_builder.hpp"

#include <algorithm>

#include <fmt/format.h>

#include "fa/dataset/ground_truth.hpp"
#include "fa/pipeline/frame_source.hpp"
#include "fa/pipeline/id_sources.hpp"
#include "fa/pipeline/scheduler.hpp"
#include "fa/pipeline/semantic_mapper.hpp"

namespace fa::pipeline {

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

void PipelineConfig::validate() const {
  if (mode != "sequential" && mode != "online")
    throw std::invalid_argument(fmt::format("pipeline.mode must be sequential or online, not '{}'", mode));
  if (!(speed > 0)) throw std::invalid_argument("pipeline.speed must be positive");
  if (!(depth_rate_hz > 0)) throw std::invalid_argument("pipeline.depth_rate_hz must be positive");
  if (clock != "wall" && clock != "sim")
    throw std::invalid_argument(fmt::format("pipeline.clock must be wall or sim, not '{}'", clock));
  if (!(network_latency_ms >= 0)) throw std::invalid_argument("pipeline.network_latency_ms must be >= 0");
  if (snapshot_every < 0) throw std::invalid_argument("pipeline.snapshot_every must be >= 0");
}

const submap::Submap& MapBuildResult::single() const {
  if (submaps.size() != 1)
    throw std::logic_error(fmt::format("MapBuildResult: a map of {} submaps has no single map; use its submaps", submaps.size()));
  return submaps.submap(0);
}

MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts,
                        const SemanticConfig& sem) {
  // Settings first, before any model loads.
  sem.pipeline.validate();
  opts.submap.validate();
  DatasetPoses dataset_poses;
  PoseSource& poses = opts.poses ? *opts.poses : dataset_poses;
  if (sem.pipeline.mode == "online" && (opts.segmenter == "gt" || opts.segmenter == "none"))
    throw std::invalid_argument("pipeline.mode=online runs the networks in their own thread: it needs a segmenter other than gt or none");
  const auto gt = dataset::openGroundTruth(ds);
  const auto ids = makeIdSource(opts.segmenter, opts.encoder, sem, ds, gt.get());
  DatasetSource source(ds, {opts.max_frames, opts.every, opts.load_right}, opts.stereo);
  MapperOptions mo;
  mo.colour = opts.colour;
  mo.dense_baseline = opts.dense_baseline;
  mo.dense = opts.dense;
  mo.snapshot_every = std::size_t(std::max(0, sem.pipeline.snapshot_every));
  SemanticMapper mapper(ds.camera(), cfg, opts.submap, sem.fusion, poses, *ids, mo);
  if (opts.on_mapper) opts.on_mapper(&mapper);
  try {
    runSchedule(source, mapper, sem.pipeline, opts.progress);
  } catch (...) {
    if (opts.on_mapper) opts.on_mapper(nullptr);
    throw;
  }
  if (opts.on_mapper) opts.on_mapper(nullptr);
  auto r = mapper.takeResult();
  r->segmenter = opts.segmenter;
  r->encoder = opts.encoder;
  return std::move(*r);
}

}  // namespace fa::pipeline
