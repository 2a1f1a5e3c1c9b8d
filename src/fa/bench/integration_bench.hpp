#pragma once
// fa bench integrate: our OccupancyMap against OctoMap on the same frames, poses, resolution
// and maximum range, interleaved per frame in one process.
//
// Frames: the dataset's ground-truth camera poses T_WC are used as they are and the map frame
// K is the world W (T_KC = T_WC); OctoMap clouds are point_W with the camera centre in W.
// Units: milliseconds per frame (medians over the frames), bytes, metres.
//
// Per frame i, in an order rotated by i so that no method always runs first:
//   fa                  OccupancyMap::integrate (depth, colour, segment ids = the dataset's
//                       instance image when it has one); the timer covers the whole call.
//   octomap             OcTree::insertPointCloud(cloud_W, origin_W, maxrange = far_plane)
//   octomap discretize  the same with discretize = true, in its own tree.
// The OctoMap cloud (every valid pixel with depth >= near_plane, no subsampling; maxrange
// clips far points) is built once per frame before either OctoMap timer starts.
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/dataset/dataset.hpp"
#include "fa/map/map_config.hpp"

namespace fa::eval {

enum class BenchPeer { None, Octomap };

/// "octomap" or "none"; throws std::invalid_argument for anything else.
BenchPeer parseBenchPeer(const std::string& name);

struct IntegrationBenchOptions {
  BenchPeer peer = BenchPeer::Octomap;
  std::size_t max_frames = 0;  ///< integrate the first max_frames frames; 0 = all
  bool progress = true;        ///< fa::Progress on stderr
};

/// Per-frame times of one method and its final memory.
struct MethodTimes {
  std::string name;
  std::vector<double> frame_ms;  ///< one entry per integrated frame
  double median_ms = 0, mean_ms = 0, min_ms = 0, max_ms = 0;
  std::size_t bytes = 0;         ///< memory held after the last frame
};

/// Medians over the frames of the stages IntegrationStats reports.
struct StageMedians {
  double pyramid_ms = 0, carve_ms = 0, update_ms = 0, propagate_ms = 0;
};

struct IntegrationBenchResult {
  std::string dataset;           ///< dataset folder
  std::string format;            ///< dataset format
  std::string build_type;        ///< CMAKE_BUILD_TYPE of the library
  int width = 0, height = 0;     ///< depth image size, px
  double voxel_size_m = 0, near_plane_m = 0, far_plane_m = 0;
  int threads = 0;               ///< block-update threads our map ran with (map.threads resolved)
  std::size_t frames = 0;        ///< frames integrated
  std::size_t frames_without_pose = 0;  ///< frames skipped for lack of a pose
  bool segment_ids = false;      ///< whether the instance images were integrated as segment ids
  BenchPeer peer = BenchPeer::Octomap;

  MethodTimes fa;
  StageMedians fa_stages;
  std::size_t fa_blocks = 0;
  std::optional<MethodTimes> octomap, octomap_discrete;  ///< empty with BenchPeer::None
  double cloud_points_median = 0;                        ///< OctoMap cloud size per frame

  /// octomap median / fa median (> 1: ours is faster); nullopt without the peer.
  std::optional<double> speedRatio() const;
  std::optional<double> speedRatioDiscrete() const;
};

/// Runs the benchmark on the dataset with the map configuration `cfg` (voxel size, near /
/// far plane, threads and every other map tunable). Throws fa::InputError if the dataset
/// has no frame with a pose or a frame fails to load.
IntegrationBenchResult runIntegrationBench(const dataset::Dataset& ds, const map::MapConfig& cfg,
                                           const IntegrationBenchOptions& opts = {});

/// The JSON record: fa_ms_median, octomap_ms_median, octomap_discrete_ms_median, speed_ratio,
/// speed_ratio_discrete, fa_bytes, octomap_bytes, octomap_discrete_bytes, frames, width,
/// height, voxel_size_m, far_plane_m, threads, fa_stage_ms_median {pyramid, carve, update,
/// propagate}, dataset, build_type, and more (per-frame times). Peer fields are null with
/// BenchPeer::None.
nlohmann::json toJson(const IntegrationBenchResult& r);
/// Writes toJson(r) to `file` atomically.
void writeJson(const IntegrationBenchResult& r, const std::filesystem::path& file);
/// The human-readable table.
std::string formatTable(const IntegrationBenchResult& r);

}  // namespace fa::eval
