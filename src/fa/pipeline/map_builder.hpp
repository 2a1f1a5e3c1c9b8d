#pragma once
// The mapping job over a recorded dataset: buildMap assembles the stages of the per-frame
// mapper (semantic_mapper.hpp) for a dataset (a DatasetSource, a pose source, an id source)
// and runs them on the configured schedule (scheduler.hpp). Poses: the dataset's (or a
// trajectory file's) give one monolithic submap anchored at the world origin (K = W); a
// keyframe-anchored pose source (the live SLAM of fa map --poses slam) gives submaps anchored
// to keyframes (fa::submap::SubmapManager, new-submap rule submap.*), moved by every keyframe
// pose the SLAM publishes. Segmenter "gt" integrates the dataset's instance ids as K_t; "none"
// maps geometry only.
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
#include "fa/slam/stereo_depth.hpp"
#include "fa/submap/submap_manager.hpp"
#include "fa/pipeline/pose_sources.hpp"

namespace fa::pipeline {

class SemanticMapper;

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
  /// online: wall (replay at the timestamps, or a live sensor) or sim (simulated time: the
  /// networks' latency is network_latency_ms of simulated time; deterministic).
  std::string clock = "wall";
  double network_latency_ms = 150;  ///< sim clock: time from hand-off to the networks' result
  int snapshot_every = 0;           ///< publish a map snapshot for readers every n frames (0: none)
  /// fa map's backends: auto picks sim / sim where the dataset has labels, else the dataset's
  /// instance ids (gt) and no encoder, else geometry only (resolved before the configuration
  /// is printed).
  std::string segmenter = "auto";
  std::string encoder = "auto";

  template <class V>
  void visit(V&& v) {
    v("mode", mode, "", "sequential (every frame, every stage) or online (networks in their own thread)");
    v("speed", speed, "x", "online: replay speed relative to the timestamps");
    v("depth_rate_hz", depth_rate_hz, "Hz", "online: most depth-only integrations per second while the networks run");
    v("clock", clock, "", "online: wall (replay / live) or sim (simulated time, deterministic)");
    v("network_latency_ms", network_latency_ms, "ms", "sim clock: the networks' latency in simulated time");
    v("snapshot_every", snapshot_every, "frames", "publish a map snapshot for reader threads every n frames (0: none)");
    v("segmenter", segmenter, "", "auto, sim, graph, efficientsam, gt (the dataset's instance ids) or none");
    v("encoder", encoder, "", "auto, sim, clip or none");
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
  /// Where the poses come from (nullptr: the dataset's, DatasetPoses). A keyframe-anchored
  /// source (LiveSlamPoses) makes the map a set of submaps anchored to its keyframes.
  PoseSource* poses = nullptr;
  submap::SubmapConfig submap;  ///< the new-submap rule used with a keyframe-anchored source
  bool load_right = false;      ///< load the right images (a SLAM on stereo depth)
  slam::StereoDepthConfig stereo;  ///< depth from stereo for rigs without depth
  /// Called with the mapper before the first frame (e.g. to start a reader thread on its
  /// snapshots) and with nullptr after the last.
  std::function<void(SemanticMapper*)> on_mapper;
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
  /// Of frames_not_integrated: online on a wall clock, the frames that were stale when read
  /// (the mapper was more than a frame behind the clock; a live driver would have dropped
  /// them): frames lost for lack of time, 0 when the mapping keeps real time.
  std::size_t frames_late = 0;
  std::vector<map::IntegrationStats> stats;  ///< per integrated frame
  /// Per-frame milliseconds of each stage: render_ids, segment, track, encode, fuse,
  /// integrate, geometry (segment statistics refresh), dense_fuse; online also
  /// inference_latency (submission to result) and integrate_depth_only.
  std::map<std::string, std::vector<double>> timing_ms;
  std::size_t masks = 0, new_ids = 0;        ///< totals over the sequence
  std::size_t pose_updates = 0;              ///< frames whose pose source moved keyframes (submaps moved)
  std::size_t snapshots = 0;                 ///< snapshots published (timing_ms["publish"] their cost)
  Vec3 up_W = Vec3::UnitZ();                 ///< world up in W, estimated from the camera poses
  Transform last_T_WC = Transform::Identity();  ///< pose of the last integrated frame (online: the last one
                                                ///< integrated, which may be older than the last depth-only one)
  std::vector<Transform> poses_T_WC;         ///< the pose of every frame that has one, in order (as integrated)

 private:
  const submap::Submap& single() const;
};

/// Throws fa::InputError (naming the file) on unreadable frames, std::invalid_argument for
/// an unknown backend or one the dataset cannot feed (sim backends need ground truth).
/// Builds the map of `ds` with the mapper and schedule (sem.pipeline) the options name.
MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts = {},
                        const SemanticConfig& sem = {});

/// Median of a list (0 for an empty list).
double median(std::vector<double> v);

}  // namespace fa::pipeline
