#include "fa/bench/integration_bench.hpp"

#include <algorithm>
#include <chrono>
#include <functional>
#include <numeric>
#include <stdexcept>

#include <fmt/format.h>
#include <tbb/task_arena.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/bench/octomap_peer.hpp"
#include "fa/map/occupancy_map.hpp"

#ifndef FA_BUILD_TYPE
#define FA_BUILD_TYPE "unknown"
#endif

namespace fa::eval {

namespace {

constexpr double kBytesPerMiB = 1024.0 * 1024.0;

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + std::ptrdiff_t(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  if (v.size() % 2) return *mid;
  return 0.5 * (*mid + *std::max_element(v.begin(), mid));
}

void summarise(MethodTimes& m) {
  if (m.frame_ms.empty()) return;
  m.median_ms = median(m.frame_ms);
  m.mean_ms = std::accumulate(m.frame_ms.begin(), m.frame_ms.end(), 0.0) / double(m.frame_ms.size());
  const auto [lo, hi] = std::minmax_element(m.frame_ms.begin(), m.frame_ms.end());
  m.min_ms = *lo;
  m.max_ms = *hi;
}

/// Runs f and returns its wall time in milliseconds.
template <class F>
double timeMs(F&& f) {
  const auto start = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

/// The camera of an image of `image`'s size taken with the same optics as `cam`.
PinholeCamera cameraFor(const PinholeCamera& cam, const cv::Mat& image) {
  return (image.cols == cam.width && image.rows == cam.height) ? cam : cam.resized(image.cols, image.rows);
}

nlohmann::json optionalNumber(const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(); }

}  // namespace

BenchPeer parseBenchPeer(const std::string& name) {
  if (name == "octomap") return BenchPeer::Octomap;
  if (name == "none") return BenchPeer::None;
  throw std::invalid_argument("unknown benchmark peer '" + name + "' (expected octomap or none)");
}

std::optional<double> IntegrationBenchResult::speedRatio() const {
  if (!octomap || fa.median_ms <= 0) return std::nullopt;
  return octomap->median_ms / fa.median_ms;
}

std::optional<double> IntegrationBenchResult::speedRatioDiscrete() const {
  if (!octomap_discrete || fa.median_ms <= 0) return std::nullopt;
  return octomap_discrete->median_ms / fa.median_ms;
}

IntegrationBenchResult runIntegrationBench(const dataset::Dataset& ds, const map::MapConfig& cfg,
                                           const IntegrationBenchOptions& opts) {
  const PinholeCamera& cam = ds.camera();
  const std::size_t n = opts.max_frames > 0 ? std::min(opts.max_frames, ds.size()) : ds.size();

  IntegrationBenchResult r;
  r.dataset = ds.root().string();
  r.format = ds.format();
  r.build_type = FA_BUILD_TYPE;
  r.width = cam.width;
  r.height = cam.height;
  r.voxel_size_m = cfg.voxel_size;
  r.near_plane_m = cfg.near_plane;
  r.far_plane_m = cfg.far_plane;
  r.threads = cfg.threads > 0 ? cfg.threads : tbb::this_task_arena::max_concurrency();
  r.segment_ids = ds.hasInstances();
  r.peer = opts.peer;
  r.fa.name = "fa";

  map::OccupancyMap fa_map(cfg);
  std::optional<OctomapPeer> octomap, octomap_discrete;
  if (opts.peer == BenchPeer::Octomap) {
    octomap.emplace(OctomapPeerConfig{cfg.voxel_size, cfg.far_plane, false});
    octomap_discrete.emplace(OctomapPeerConfig{cfg.voxel_size, cfg.far_plane, true});
    r.octomap.emplace().name = octomap->name();
    r.octomap_discrete.emplace().name = octomap_discrete->name();
  }

  RgbdFrame frame;
  cv::Mat segments;
  OctomapScan scan;
  std::vector<double> pyramid_ms, carve_ms, update_ms, propagate_ms, cloud_points;
  Transform T_WC = Transform::Identity();
  bool scan_ready = false;

  // The methods of one frame, run in an order rotated by the frame count.
  std::vector<std::function<void()>> methods;
  methods.emplace_back([&] {
    map::IntegrationInput in;
    in.depth = &frame.depth;
    in.depth_camera = cam;
    if (!frame.colour.empty()) {
      in.colour = &frame.colour;
      in.colour_camera = cameraFor(cam, frame.colour);
    }
    if (r.segment_ids) {
      in.segments = &segments;
      in.segment_camera = cameraFor(cam, segments);
    }
    in.T_KC = T_WC;  // K = W
    map::IntegrationStats stats;
    r.fa.frame_ms.push_back(timeMs([&] { stats = fa_map.integrate(in); }));
    pyramid_ms.push_back(stats.pyramid_ms);
    carve_ms.push_back(stats.carve_ms);
    update_ms.push_back(stats.update_ms);
    propagate_ms.push_back(stats.propagate_ms);
  });
  // The cloud is built (untimed) by whichever OctoMap method runs first in a frame.
  const auto prepareScan = [&] {
    if (scan_ready) return;
    scan.build(frame.depth, cam, T_WC, cfg.near_plane);
    cloud_points.push_back(double(scan.size()));
    scan_ready = true;
  };
  if (octomap) {
    methods.emplace_back([&] {
      prepareScan();
      r.octomap->frame_ms.push_back(timeMs([&] { octomap->insert(scan); }));
    });
    methods.emplace_back([&] {
      prepareScan();
      r.octomap_discrete->frame_ms.push_back(timeMs([&] { octomap_discrete->insert(scan); }));
    });
  }

  Progress progress("bench integrate", n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto pose = ds.pose(i);
    if (!pose) {
      ++r.frames_without_pose;
      continue;
    }
    T_WC = *pose;
    ds.load(i, frame);
    if (r.segment_ids) segments = ds.loadInstances(i);
    scan_ready = false;
    const std::size_t first = r.frames % methods.size();
    for (std::size_t k = 0; k < methods.size(); ++k) methods[(first + k) % methods.size()]();
    ++r.frames;
    if (opts.progress) progress.update(i + 1);
  }
  if (opts.progress) progress.finish();
  if (r.frames == 0) throw InputError(ds.root(), "no frame with a pose among the first " + std::to_string(n));

  summarise(r.fa);
  r.fa.bytes = fa_map.memoryBytes();
  r.fa_blocks = fa_map.blockCount();
  r.fa_stages = {median(pyramid_ms), median(carve_ms), median(update_ms), median(propagate_ms)};
  if (octomap) {
    summarise(*r.octomap);
    summarise(*r.octomap_discrete);
    r.octomap->bytes = octomap->memoryBytes();
    r.octomap_discrete->bytes = octomap_discrete->memoryBytes();
    r.cloud_points_median = median(cloud_points);
  }
  return r;
}

nlohmann::json toJson(const IntegrationBenchResult& r) {
  using nlohmann::json;
  const auto peerMedian = [](const std::optional<MethodTimes>& m) { return m ? json(m->median_ms) : json(); };
  const auto peerBytes = [](const std::optional<MethodTimes>& m) { return m ? json(m->bytes) : json(); };
  const auto peerFrames = [](const std::optional<MethodTimes>& m) { return m ? json(m->frame_ms) : json(); };
  json j;
  j["dataset"] = r.dataset;
  j["format"] = r.format;
  j["build_type"] = r.build_type;
  j["peer"] = r.peer == BenchPeer::Octomap ? "octomap" : "none";
  j["frames"] = r.frames;
  j["frames_without_pose"] = r.frames_without_pose;
  j["width"] = r.width;
  j["height"] = r.height;
  j["voxel_size_m"] = r.voxel_size_m;
  j["near_plane_m"] = r.near_plane_m;
  j["far_plane_m"] = r.far_plane_m;
  j["threads"] = r.threads;
  j["segment_ids"] = r.segment_ids;
  j["fa_ms_median"] = r.fa.median_ms;
  j["fa_ms_mean"] = r.fa.mean_ms;
  j["octomap_ms_median"] = peerMedian(r.octomap);
  j["octomap_discrete_ms_median"] = peerMedian(r.octomap_discrete);
  j["speed_ratio"] = optionalNumber(r.speedRatio());
  j["speed_ratio_discrete"] = optionalNumber(r.speedRatioDiscrete());
  j["fa_bytes"] = r.fa.bytes;
  j["fa_blocks"] = r.fa_blocks;
  j["octomap_bytes"] = peerBytes(r.octomap);
  j["octomap_discrete_bytes"] = peerBytes(r.octomap_discrete);
  j["octomap_cloud_points_median"] = r.octomap ? json(r.cloud_points_median) : json();
  j["fa_stage_ms_median"] = {{"pyramid", r.fa_stages.pyramid_ms},
                             {"carve", r.fa_stages.carve_ms},
                             {"update", r.fa_stages.update_ms},
                             {"propagate", r.fa_stages.propagate_ms}};
  j["fa_ms"] = r.fa.frame_ms;
  j["octomap_ms"] = peerFrames(r.octomap);
  j["octomap_discrete_ms"] = peerFrames(r.octomap_discrete);
  return j;
}

void writeJson(const IntegrationBenchResult& r, const std::filesystem::path& file) {
  writeFileAtomic(file, toJson(r).dump(2) + "\n");
}

std::string formatTable(const IntegrationBenchResult& r) {
  std::string out;
  out += fmt::format("fa bench integrate: {} ({})\n", r.dataset, r.format);
  out += fmt::format("  build {}, threads {}, image {}x{}, voxel {:.3f} m, range {:.2f}-{:.2f} m, frames {}",
                     r.build_type, r.threads, r.width, r.height, r.voxel_size_m, r.near_plane_m, r.far_plane_m,
                     r.frames);
  if (r.frames_without_pose) out += fmt::format(" ({} without pose skipped)", r.frames_without_pose);
  out += fmt::format("\n  fa: depth + colour{}; per-frame order rotated\n",
                     r.segment_ids ? " + segment ids (instance images)" : "");
  if (r.octomap)
    out += fmt::format("  octomap: insertPointCloud, {:.0f} points per frame (median), maxrange {:.2f} m\n",
                       r.cloud_points_median, r.far_plane_m);
  out += fmt::format("\n  {:<20} {:>10} {:>10} {:>10} {:>10} {:>12} {:>12}\n", "method", "median ms", "mean ms",
                     "min ms", "max ms", "vs fa", "memory MiB");
  const auto row = [&](const MethodTimes& m, const std::optional<double>& ratio) {
    out += fmt::format("  {:<20} {:>10.2f} {:>10.2f} {:>10.2f} {:>10.2f} {:>12} {:>12.2f}\n", m.name, m.median_ms,
                       m.mean_ms, m.min_ms, m.max_ms, ratio ? fmt::format("{:.2f}x", *ratio) : std::string("-"),
                       double(m.bytes) / kBytesPerMiB);
  };
  row(r.fa, std::nullopt);
  if (r.octomap) row(*r.octomap, r.speedRatio());
  if (r.octomap_discrete) row(*r.octomap_discrete, r.speedRatioDiscrete());
  out += fmt::format("\n  fa stages (median ms): pyramid {:.2f}, carve {:.2f}, update {:.2f}, propagate {:.2f}\n",
                     r.fa_stages.pyramid_ms, r.fa_stages.carve_ms, r.fa_stages.update_ms, r.fa_stages.propagate_ms);
  out += fmt::format("  (vs fa = method median / fa median: above 1, fa is faster)\n");
  return out;
}

}  // namespace fa::eval
