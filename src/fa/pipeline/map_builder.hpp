#pragma once
// The mapping job over a dataset, per frame (system.md steps 3-5, ground-truth poses):
//   1. render the map's segment ids into the view (id lookup from the current depth, before
//      integration): R_t
//   2. class-agnostic masks E_t from the segmenter
//   3. segment tracking in image space: R_t + E_t -> the per-pixel id image K_t
//   4. dense features F_t from the image encoder, fused per segment (equation (1))
//   5. depth + colour + K_t integrated into the occupancy submap (anchored at the world
//      origin, K = W)
// Segmenter "gt" skips 1-3 and integrates the dataset's instance ids as K_t; "none" maps
// geometry only.
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fa/dataset/dataset.hpp"
#include "fa/features/clip_encoder.hpp"
#include "fa/features/dense_feature_map.hpp"
#include "fa/features/segment_table.hpp"
#include "fa/features/sim_encoder.hpp"
#include "fa/map/occupancy_map.hpp"
#include "fa/segments/everything.hpp"
#include "fa/segments/graph_segmenter.hpp"
#include "fa/segments/sim_segmenter.hpp"
#include "fa/segments/tracker.hpp"

namespace fa::pipeline {

/// How frames flow through the stages.
struct PipelineConfig {
  /// sequential: every frame through every stage in order (deterministic; offline
  /// evaluation). online: frames are replayed at their timestamps, the networks (segmenter,
  /// image encoder) run in their own thread on the newest frame whenever they are free, and
  /// the frames that arrive meanwhile are integrated as depth and colour alone at up to
  /// depth_rate_hz (the paper's robot: 3 Hz); every frame's pose is kept either way. Online
  /// results depend on timing, hence on the machine.
  std::string mode = "sequential";
  double speed = 1.0;          ///< online: replay speed (2 = twice the recorded rate)
  double depth_rate_hz = 3.0;  ///< online: most depth-only integrations per second

  template <class V>
  void visit(V&& v) {
    v("mode", mode, "", "sequential (every frame, every stage) or online (networks in their own thread)");
    v("speed", speed, "x", "online: replay speed relative to the timestamps");
    v("depth_rate_hz", depth_rate_hz, "Hz", "online: most depth-only integrations per second while the networks run");
  }
  void validate() const;
};

/// The configuration sections of the semantic stages (and of the pipeline that runs them).
struct SemanticConfig {
  segments::SimSegmenterConfig sim_segmenter;
  segments::GraphSegmenterConfig graph_segmenter;
  segments::TrackerConfig tracking;
  features::SimEncoderConfig sim_encoder;
  features::FusionConfig fusion;
  features::ClipConfig clip;
  segments::EfficientSamConfig efficientsam;
  PipelineConfig pipeline;
};

struct MapBuildOptions {
  std::size_t max_frames = 0;  ///< 0 = every frame
  std::size_t every = 1;       ///< use every n-th frame
  bool colour = true;
  std::string segmenter = "gt";  ///< gt (the dataset's instance ids), sim, graph, efficientsam or none
  std::string encoder = "none";  ///< sim, clip (TorchScript models, SemanticConfig::clip) or none
  bool dense_baseline = false;   ///< also fuse one feature per voxel (the RayFronts-style baseline)
  features::DenseFeatureConfig dense;
  bool progress = true;          ///< frames done, rate and ETA on stderr
  /// Camera poses T_WC per dataset frame replacing the dataset's (empty: the dataset's);
  /// nullopt leaves a frame out (no pose, e.g. SLAM tracking lost).
  std::vector<std::optional<Transform>> poses;
};

struct MapBuildResult {
  map::OccupancyMap map;
  features::SegmentTable segments;
  std::unique_ptr<features::DenseFeatureMap> dense;  ///< with MapBuildOptions::dense_baseline
  std::string segmenter, encoder;
  std::size_t frames = 0, skipped_no_pose = 0;  ///< frames integrated; frames without a pose
  /// Of the integrated frames: with segments and features (all of them in sequential mode),
  /// and depth and colour alone (online mode, while the networks ran). frames_not_integrated:
  /// online, frames that came while the networks ran and the depth rate was used up, or that
  /// were stale when read (the next frame had arrived); their poses are kept.
  std::size_t frames_semantic = 0, frames_depth_only = 0, frames_not_integrated = 0;
  std::vector<map::IntegrationStats> stats;  ///< per integrated frame
  /// Per-frame milliseconds of each stage: render_ids, segment, track, encode, fuse,
  /// integrate, geometry (segment statistics refresh), dense_fuse; online also
  /// inference_latency (submission to result) and integrate_depth_only.
  std::map<std::string, std::vector<double>> timing_ms;
  std::size_t masks = 0, new_ids = 0;        ///< totals over the sequence
  Vec3 up_K = Vec3::UnitZ();                 ///< world up in K, estimated from the camera poses
  Transform last_T_KC = Transform::Identity();  ///< pose of the last integrated frame (online: the last one
                                                ///< integrated, which may be older than the last depth-only one)
  std::vector<Transform> poses_T_KC;         ///< the pose of every frame that has one, in order
};

/// Throws fa::InputError (naming the file) on unreadable frames, std::invalid_argument for
/// an unknown backend or one the dataset cannot feed (sim backends need ground truth).
MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts = {},
                        const SemanticConfig& sem = {});

struct MapOutputs {
  double integrate_ms_median = 0, render_ms = 0;
  std::size_t mesh_vertices = 0, mesh_triangles = 0;
};

/// Writes what a user looks at after mapping, into `out` (created): map.famap (the map),
/// segments.fasegs (the segment table), mesh.ply (marching cubes with colour and segment
/// ids), mesh.png (a picture of the mesh), render.png (the map ray-cast from the last mapped
/// pose: colour | depth | segments) and map.json.
MapOutputs writeMapOutputs(const MapBuildResult& r, const dataset::Dataset& ds, const std::filesystem::path& out);

/// A saved map folder: the octree, the segment table and map.json's up direction.
struct LoadedMap {
  map::OccupancyMap map;
  features::SegmentTable segments;
  Vec3 up_K = Vec3::UnitZ();
  std::string encoder;  ///< the encoder the features came from
  std::optional<Transform> last_T_KC;
};
/// Loads map.famap, segments.fasegs and map.json from a folder written by writeMapOutputs
/// (or map.famap itself, with the others beside it). Throws fa::InputError naming the file.
LoadedMap loadMapFolder(const std::filesystem::path& dir_or_file);

/// Median of a list (0 for an empty list).
double median(std::vector<double> v);

}  // namespace fa::pipeline
