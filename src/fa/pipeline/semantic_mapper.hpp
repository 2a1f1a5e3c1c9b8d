#pragma once
// The per-frame mapper (system.md steps 2-5): one frame at a time from any frame source, in
// the shape of KISS-ICP's RegisterFrame. Its stages are objects:
//   PoseSource   places the frame (pose, keyframe, keyframe updates)    pose_sources.hpp
//   SubmapManager picks the submap the frame goes into and holds the map fa/submap/
//   IdSource     segments and tracks (K_t), or the dataset's ids, or none id_sources.hpp
//   SegmentTable fuses the features per segment (equation (1))          fa/features/
//   OccupancyMap integrates depth, colour and ids                       fa/map/
// step() runs them in order for one frame (the sequential schedule). The online schedule
// (scheduler.hpp) calls the same pieces apart: place() on every frame (the SLAM sees them
// all), prepare() when the networks are free, integrateLate() when their result is back (into
// the submap the frame was selected for, at its pose relative to that submap's keyframe,
// whatever moved since), integrateDepthOnly() in between.
//
// The mapper owns the map's one segment-id allocator, and publishes immutable snapshots
// (map_snapshot.hpp) for reader threads every pipeline.snapshot_every frames.
#include <cstddef>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/frame.hpp"
#include "fa/core/segment_id.hpp"
#include "fa/features/dense_feature_map.hpp"
#include "fa/features/segment_table.hpp"
#include "fa/map/map_config.hpp"
#include "fa/pipeline/id_sources.hpp"
#include "fa/pipeline/inference_worker.hpp"
#include "fa/pipeline/map_snapshot.hpp"
#include "fa/pipeline/pose_sources.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::pipeline {

struct MapBuildResult;

struct MapperOptions {
  bool colour = true;              ///< integrate colour
  bool dense_baseline = false;     ///< also fuse one feature per voxel (monolithic maps only)
  features::DenseFeatureConfig dense;
  std::size_t snapshot_every = 0;  ///< publish a snapshot every n placed frames (0: only on request)
};

class SemanticMapper {
 public:
  /// Throws std::invalid_argument for settings that do not fit together (the dense baseline
  /// on keyframe-anchored submaps, or without features).
  SemanticMapper(const PinholeCamera& camera, const map::MapConfig& map_cfg, const submap::SubmapConfig& submap_cfg,
                 const features::FusionConfig& fusion, PoseSource& poses, IdSource& ids, const MapperOptions& opt);
  ~SemanticMapper();

  /// The whole per-frame step (sequential schedule).
  void step(const SensorFrame& frame);

  // ---- the pieces of the online schedule -------------------------------------------------
  /// Step 1 for every frame: the pose source places it and its pose updates move their
  /// submaps; nullopt when the frame has no pose (counted, left out).
  std::optional<FramePlacement> place(const SensorFrame& frame);
  /// A placed frame for the networks: its submap chosen, the map's ids looked up, its images
  /// copied into `p`.
  void prepare(const SensorFrame& frame, const FramePlacement& placed, PendingFrame& p);
  /// The networks' result of a prepared frame: tracked, fused into and integrated into the
  /// submap it was prepared for, with its pose relative to that submap's anchor.
  void integrateLate(PendingFrame& p);
  /// Depth and colour alone (while the networks run).
  void integrateDepthOnly(const SensorFrame& frame, const FramePlacement& placed);
  /// A placed frame left out (stale, or the depth rate used up); its pose is kept.
  void skip();
  /// The end of a frame's handling: publishes a snapshot every pipeline.snapshot_every frames.
  void endFrame();

  /// After the last frame: external segments into their tables, segment geometry refreshed,
  /// a last snapshot published.
  void finish();

  // ---- readers ---------------------------------------------------------------------------
  /// Publishes a snapshot of the map as it is now (mapping thread).
  void publish();
  /// The newest snapshot (nullptr before the first); any thread, never blocks the mapper
  /// for longer than a pointer copy.
  std::shared_ptr<const MapSnapshot> latest() const;
  /// Called with every snapshot publish() makes, on the mapping thread, once it is the latest
  /// (a live viewer's mesh cache merges its change list): keep it cheap. Set before mapping.
  void setPublishListener(std::function<void(const std::shared_ptr<const MapSnapshot>&)> f) { listener_ = std::move(f); }

  const IdSource& ids() const { return ids_; }
  IdSource& ids() { return ids_; }
  const PinholeCamera& camera() const { return cam_; }
  /// The result so far (the mapping thread's); take it after finish().
  MapBuildResult& result() { return *result_; }
  std::unique_ptr<MapBuildResult> takeResult();

 private:
  struct Selected {
    submap::FrameResult fr;
    Transform T_WC;
  };
  Selected select(const SensorFrame& frame, const FramePlacement& placed);
  void integrate(const SensorFrame& frame, const cv::Mat* ids, Selected& sel, const char* key);
  void afterSemantic(std::size_t submap_id, const cv::Mat& depth, const Transform& T_WC, const features::PatchFeatures& F);

  PinholeCamera cam_;
  PoseSource& poses_;
  IdSource& ids_;
  MapperOptions opt_;
  int geometry_every_ = 1;
  SegmentIdAllocator alloc_;
  std::unique_ptr<MapBuildResult> result_;
  Vec3 down_sum_ = Vec3::Zero();
  double last_timestamp_ = 0;
  std::optional<Transform> last_T_WC_;
  std::size_t placed_ = 0;
  // Per-frame buffers, kept across frames.
  cv::Mat map_ids_;
  NetworkJob job_;
  // Snapshots.
  mutable std::mutex snapshot_mutex_;
  std::shared_ptr<const MapSnapshot> latest_;
  std::uint64_t version_ = 0;
  std::function<void(const std::shared_ptr<const MapSnapshot>&)> listener_;
};

}  // namespace fa::pipeline
