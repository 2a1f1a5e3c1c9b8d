#include "fa/pipeline/semantic_mapper.hpp"

#include <chrono>
#include <stdexcept>

#include "fa/core/progress.hpp"
#include "fa/pipeline/map_builder.hpp"

namespace fa::pipeline {
SemanticMapper::SemanticMapper(const PinholeCamera& camera, const map::MapConfig& map_cfg, const submap::SubmapConfig& submap_cfg,
                               const features::FusionConfig& fusion, PoseSource& poses, IdSource& ids, const MapperOptions& opt)
    : cam_(camera), poses_(poses), ids_(ids), opt_(opt), geometry_every_(std::max(1, fusion.geometry_every)),
      result_(std::make_unique<MapBuildResult>()) {
  submap_cfg.validate();
  const bool anchored = poses.keyframeAnchored();
  if (anchored && opt.dense_baseline)
    throw std::invalid_argument("the dense per-voxel baseline is built on a monolithic map: use dataset or file poses");
  MapBuildResult& r = *result_;
  submap::SubmapConfig cfg = submap_cfg;
  if (!anchored) cfg.enabled = false;  // no keyframes to anchor submaps to: one map in W
  r.submaps = submap::SubmapManager(cfg, map_cfg, ids.featureDim(), fusion);
  r.submaps.trackChanges(opt.snapshot_every > 0);
  r.keyframe_anchored = anchored;
  if (!anchored)  // the monolithic map exists from the start, anchored at W, even with no frame
    r.submaps.addSubmap(0, Transform::Identity(), map::OccupancyMap(map_cfg), features::SegmentTable(ids.featureDim(), fusion));
  r.segmenter = ids.name();
  if (opt.dense_baseline) {
    if (ids.featureDim() == 0) throw std::invalid_argument("the dense baseline needs an image encoder");
    r.dense = std::make_unique<features::DenseFeatureMap>(ids.featureDim(), map_cfg.voxel_size, opt.dense);
  }
}

SemanticMapper::~SemanticMapper() = default;

// The sequential step: every stage in order on this frame.
void SemanticMapper::step(const SensorFrame& frame) {
  const auto placed = place(frame);  // 1. pose source; the keyframes it moved move their submaps
  if (!placed) return endFrame();    //    no pose: the frame is left out
  auto& T = result_->timing_ms;
  Stopwatch sw;
  Selected sel = select(frame, *placed);  // 2. the submap the frame goes into (its ids are the ones tracked against)
  if (ids_.tracked()) {
    result_->submaps.lookupSegments(frame.depth, cam_, sel.T_WC, map_ids_);  // 3. the map's ids R_t in the view
    T["render_ids"].push_back(sw.lap());
    ids_.prepare(frame, false, job_);
    ids_.infer(job_);  // 4. masks E_t and patch features F_t
    T["segment"].push_back(job_.segment_ms);
    if (ids_.featureDim() > 0) T["encode"].push_back(job_.encode_ms);
    sw.lap();
  }
  segments::TrackStats ts;
  const cv::Mat* K = ids_.ids(frame.index, frame.depth, map_ids_, job_, alloc_, &ts);  // 5. K_t (tracking)
  if (ids_.tracked()) {
    T["track"].push_back(sw.lap());
    result_->masks += std::size_t(ts.masks_kept), result_->new_ids += std::size_t(ts.new_ids);
    result_->submaps.fuseSegments(*K, job_.patches, int(frame.index));  // 6. equation (1)
    T["fuse"].push_back(sw.lap());
  }
  integrate(frame, K, sel, "integrate");  // 7. depth, colour and ids into the submap
  afterSemantic(sel.fr.submap_id, frame.depth, sel.T_WC, job_.patches);  // 8. segment statistics, the dense baseline
  endFrame();  // 9. a snapshot for readers, when due
}

std::optional<FramePlacement> SemanticMapper::place(const SensorFrame& frame) {
  MapBuildResult& r = *result_;
  FramePlacement p = poses_.place(frame);
  ++placed_;
  last_timestamp_ = frame.timestamp;
  last_T_WC_ = p.T_WC;
  if (!p.updated.empty() && r.keyframe_anchored) {
    // The SLAM moved keyframes: their submaps move with them before this frame goes in.
    r.submaps.updateKeyframePoses(p.updated);
    ++r.pose_updates;
  }
  if (!p.T_WC) {
    ++r.skipped_no_pose;
    return std::nullopt;
  }
  r.poses_T_WC.push_back(*p.T_WC);
  down_sum_ += p.T_WC->linear().col(1);  // camera y points down in OpenCV axes
  return p;
}

SemanticMapper::Selected SemanticMapper::select(const SensorFrame& frame, const FramePlacement& placed) {
  Selected s;
  s.T_WC = *placed.T_WC;
  auto in = submap::SubmapInput::registered(frame.depth, nullptr, nullptr, cam_, s.T_WC, placed.keyframe_id, placed.T_WK);
  in.after_loss = placed.after_loss;
  s.fr = result_->submaps.select(in);
  return s;
}

void SemanticMapper::integrate(const SensorFrame& frame, const cv::Mat* ids, Selected& sel, const char* key) {
  Stopwatch sw;
  MapBuildResult& r = *result_;
  const auto in = submap::SubmapInput::registered(frame.depth, opt_.colour ? &frame.colour : nullptr, ids, cam_, sel.T_WC, 0,
                                                  Transform::Identity());
  r.submaps.integrateSelected(in, sel.fr);
  r.stats.push_back(sel.fr.stats);
  r.timing_ms[key].push_back(sw.lap());
  r.last_T_WC = sel.T_WC;
  ++r.frames;
}

// Segment statistics every fusion.geometry_every semantic frames, the dense baseline.
void SemanticMapper::afterSemantic(std::size_t submap_id, const cv::Mat& depth, const Transform& T_WC, const features::PatchFeatures& F) {
  MapBuildResult& r = *result_;
  Stopwatch sw;
  const bool semantic = ids_.tracked() || ids_.external();
  if (ids_.tracked() && (r.frames_semantic + 1) % std::size_t(geometry_every_) == 0) {
    r.submaps.updateSegmentGeometryOf(submap_id);
    r.timing_ms["geometry"].push_back(sw.lap());
  }
  if (r.dense) {
    r.dense->fuse(depth, cam_, T_WC, F, r.submaps.submap(0).map);
    r.timing_ms["dense_fuse"].push_back(sw.lap());
  }
  if (semantic) ++r.frames_semantic;
}

void SemanticMapper::prepare(const SensorFrame& frame, const FramePlacement& placed, PendingFrame& p) {
  Stopwatch sw;
  Selected sel = select(frame, placed);
  const submap::Submap& target = result_->submaps.submap(sel.fr.submap_id);
  p.submap_id = sel.fr.submap_id;
  p.T_WC = sel.T_WC;
  p.T_KC = target.T_KW * sel.T_WC;  // the frame's pose relative to its submap's keyframe: what its late result keeps
  result_->submaps.lookupSegmentsIn(p.submap_id, frame.depth, cam_, p.T_KC, p.map_ids);
  result_->timing_ms["render_ids"].push_back(sw.lap());
  ids_.prepare(frame, true, p.job);
}

void SemanticMapper::integrateLate(PendingFrame& p) {
  MapBuildResult& r = *result_;
  auto& T = r.timing_ms;
  T["segment"].push_back(p.job.segment_ms);
  if (ids_.featureDim() > 0) T["encode"].push_back(p.job.encode_ms);
  Stopwatch sw;
  segments::TrackStats ts;
  const cv::Mat* K = ids_.ids(p.job.index, p.job.depth, p.map_ids, p.job, alloc_, &ts);
  T["track"].push_back(sw.lap());
  r.masks += std::size_t(ts.masks_kept), r.new_ids += std::size_t(ts.new_ids);
  r.submaps.fuseSegmentsInto(p.submap_id, *K, p.job.patches, int(p.job.index));
  T["fuse"].push_back(sw.lap());
  const auto in = map::IntegrationInput::registered(p.job.depth, opt_.colour ? &p.job.colour : nullptr, K, cam_, p.T_KC);
  r.stats.push_back(r.submaps.integrateInto(p.submap_id, in));
  T["integrate"].push_back(sw.lap());
  const submap::Submap& s = r.submaps.submap(p.submap_id);
  r.last_T_WC = s.T_WK * p.T_KC;
  ++r.frames;
  afterSemantic(p.submap_id, p.job.depth, p.T_WC, p.job.patches);
}

void SemanticMapper::integrateDepthOnly(const SensorFrame& frame, const FramePlacement& placed) {
  Selected sel = select(frame, placed);
  integrate(frame, nullptr, sel, "integrate_depth_only");
  ++result_->frames_depth_only;
}

void SemanticMapper::finish() {
  MapBuildResult& r = *result_;
  // The dataset's instance ids are the segments: a table of ids (no features) per submap.
  if (ids_.external()) r.submaps.insertMapSegments();
  r.submaps.updateSegmentGeometry(true);
  if (down_sum_.norm() > 0) r.up_W = -down_sum_.normalized();
  if (opt_.snapshot_every > 0) publish();
}

void SemanticMapper::endFrame() {
  if (opt_.snapshot_every > 0 && placed_ % opt_.snapshot_every == 0) publish();
}

void SemanticMapper::publish() {
  Stopwatch sw;
  // Blocks are tracked from the first snapshot on (a first snapshot lists every submap as
  // added: a reader meshes those whole).
  result_->submaps.trackChanges(true);
  auto snap = std::make_shared<MapSnapshot>();
  const std::shared_ptr<const MapSnapshot> prev = latest();
  snap->submaps = result_->submaps.snapshot(prev ? prev->submaps.get() : nullptr, snap->changes);
  snap->version = ++version_;
  snap->frames = placed_;
  snap->frames_late = result_->frames_late;
  if (down_sum_.norm() > 0) snap->up_W = -down_sum_.normalized();
  snap->timestamp = last_timestamp_;
  snap->T_WC = last_T_WC_;
  {
    std::lock_guard lock(snapshot_mutex_);
    latest_ = snap;
  }
  if (listener_) listener_(snap);
  result_->timing_ms["publish"].push_back(sw.lap());
  ++result_->snapshots;
}

std::shared_ptr<const MapSnapshot> SemanticMapper::latest() const {
  std::lock_guard lock(snapshot_mutex_);
  return latest_;
}

std::unique_ptr<MapBuildResult> SemanticMapper::takeResult() { return std::move(result_); }

void SemanticMapper::skip() { ++result_->frames_not_integrated; }

}  // namespace fa::pipeline
