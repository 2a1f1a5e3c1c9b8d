#pragma once
// The mapping job over a dataset, per frame (system.md steps 3-5, ground-truth poses):
//   1. render the map's segment ids into the view (id lookup from the current depth, before
//      integration): R_t
//   2. class-agnostic masks E_t from the segmenter
//   3. segment tracking in image space: R_t + E_t -> the per-pixel id image K_t
//   4. dense features F_t from the image encoder, fused per segment (equation (1))
//   5. depth + colour + K_t integrated into the occupancy submap
// Poses: the dataset's (or a trajectory file's) give one monolithic submap anchored at the
// world origin (K = W). A pose source (MapBuildOptions::pose_source, e.g. the live SLAM of
// fa map --poses slam) gives each frame its keyframe: frames go into submaps anchored to
// keyframes (fa::submap::SubmapManager, new-submap rule submap.*), ids are looked up in and
// features fused into the active submap, and every keyframe pose the SLAM publishes moves its
// submap before the next frame is integrated.
// Segmenter "gt" skips 1-3 and integrates the dataset's instance ids as K_t; "none" maps
// geometry only.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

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
#include "fa/submap/submap_manager.hpp"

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

/// Where a frame goes, from a pose source: its camera pose, its keyframe and that keyframe's
/// current pose, and the keyframe poses an optimisation changed while the frame was processed.
struct FramePose {
  std::optional<Transform> T_WC;  ///< nullopt: no pose (e.g. tracking lost): the frame is left out
  std::uint64_t keyframe_id = 0;
  Transform T_WK = Transform::Identity();
  std::map<std::uint64_t, Transform> updated;  ///< applied to the submaps before the frame is integrated
};
/// Called once per used frame, in order, with the dataset index and the loaded frame.
using PoseSource = std::function<FramePose(std::size_t index, const RgbdFrame& frame)>;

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
  /// Per-frame poses with keyframes (sequential mode only; replaces `poses` and the
  /// dataset's): the map is a set of submaps anchored to the keyframes.
  PoseSource pose_source;
  submap::SubmapConfig submap;  ///< the new-submap rule used with a pose source
};

struct MapBuildResult {
  /// The map: with dataset or file poses one submap anchored at W (K = W, keyframe 0); with a
  /// pose source the submaps anchored to its keyframes, each with its segment table.
  submap::SubmapManager submaps;
  bool keyframe_anchored = false;  ///< built from a pose source (saved as a set of submaps)
  /// The single map and segment table of a monolithic build (throws std::logic_error for a
  /// build with several submaps).
  const map::OccupancyMap& map() const { return single().map; }
  const features::SegmentTable& segments() const { return single().segments; }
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
  std::size_t pose_updates = 0;              ///< frames whose pose source moved keyframes (submaps moved)
  Vec3 up_W = Vec3::UnitZ();                 ///< world up in W, estimated from the camera poses
  Transform last_T_WC = Transform::Identity();  ///< pose of the last integrated frame (online: the last one
                                                ///< integrated, which may be older than the last depth-only one)
  std::vector<Transform> poses_T_WC;         ///< the pose of every frame that has one, in order (as integrated)

 private:
  const submap::Submap& single() const;
};

/// Throws fa::InputError (naming the file) on unreadable frames, std::invalid_argument for
/// an unknown backend or one the dataset cannot feed (sim backends need ground truth).
MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts = {},
                        const SemanticConfig& sem = {});

struct MapOutputs {
  double integrate_ms_median = 0, render_ms = 0;
  std::size_t mesh_vertices = 0, mesh_triangles = 0;
};

/// Writes what a user looks at after mapping, into `out` (created): the map (monolithic:
/// map.famap, the octree, and segments.fasegs, its segment table; submaps: submaps.json and
/// submaps/NNN.famap, NNN.fasegs, see fa/submap/submap_manager.hpp), mesh.ply (marching cubes
/// of every submap at its pose, with colour and segment ids), mesh.png (a picture of the
/// mesh), render.png (the map ray-cast from the last mapped pose: colour | depth | segments)
/// and map.json, with `extra` merged into it (e.g. the SLAM's costs, the alignment to the
/// ground truth "S_gt_W").
MapOutputs writeMapOutputs(const MapBuildResult& r, const dataset::Dataset& ds, const std::filesystem::path& out,
                           const nlohmann::json& extra = {});

/// A saved map folder: its submaps (one for a monolithic map), map.json's up direction and,
/// for a SLAM map of a dataset with ground truth, the Sim(3) from W to the ground truth.
struct LoadedMap {
  submap::SubmapManager submaps;
  Vec3 up_W = Vec3::UnitZ();
  std::string encoder;  ///< the encoder the features came from
  std::optional<Transform> last_T_WC;
  std::optional<Eigen::Matrix4d> S_gt_W;  ///< point_gt = S_gt_W point_W (scale included)
};
/// Loads a folder written by writeMapOutputs (submaps.json, or map.famap and
/// segments.fasegs, with map.json), or a map.famap file itself (with the others beside it if
/// there). Throws fa::InputError naming the file.
LoadedMap loadMapFolder(const std::filesystem::path& dir_or_file);

/// Median of a list (0 for an empty list).
double median(std::vector<double> v);

}  // namespace fa::pipeline
