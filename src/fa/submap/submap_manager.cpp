// The submap manager: the new-submap rule, integration into the active submap, keyframe pose
// updates and the queries over all submaps (reference-notes.md, "Submaps and SLAM (OKVIS2-X)").
#include "fa/submap/submap_manager.hpp"

#include <algorithm>
#include <array>
#include <climits>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/core/voxel_key.hpp"

namespace fa::submap {

void SubmapConfig::validate() const {
  if (!(overlap_ratio >= 0 && overlap_ratio <= 1))
    throw std::invalid_argument(fmt::format("submap.overlap_ratio must be in [0, 1], not {}", overlap_ratio));
  if (max_keyframes < 0)
    throw std::invalid_argument(fmt::format("submap.max_keyframes must be >= 0, not {}", max_keyframes));
  if (min_frames < 0) throw std::invalid_argument(fmt::format("submap.min_frames must be >= 0, not {}", min_frames));
  if (overlap_stride < 1)
    throw std::invalid_argument(fmt::format("submap.overlap_stride must be >= 1 px, not {}", overlap_stride));
}

const char* toString(StartReason r) {
  switch (r) {
    case StartReason::First: return "first";
    case StartReason::Overlap: return "overlap";
    case StartReason::Keyframes: return "keyframes";
    case StartReason::Loss: return "loss";
  }
  return "?";
}

namespace {

void checkDepth(const cv::Mat* depth, const PinholeCamera& cam, const char* what) {
  if (!depth || depth->type() != CV_32FC1)
    throw std::invalid_argument(fmt::format("{}: depth must be a CV_32FC1 image in metres", what));
  if (!cam.valid() || depth->cols != cam.width || depth->rows != cam.height)
    throw std::invalid_argument(fmt::format("{}: depth image size {}x{} differs from its camera ({}x{})", what,
                                            depth->cols, depth->rows, cam.width, cam.height));
}


/// Conservative frustum test: false only when the box provably misses the part of the view
/// the ray cast covers (depth in [near, far] along the optical axis, pixel rays within the
/// image's outer pixel edges). The box (in K) is tested in C: it is culled when all its
/// corners lie outside one of the six planes.
bool mayBeVisible(const Eigen::AlignedBox3d& box_K, const Transform& T_CK, const PinholeCamera& cam, double near,
                  double far) {
  if (box_K.isEmpty()) return false;
  const double x_lo = (-0.5 - cam.cx) / cam.fx, x_hi = (cam.width - 0.5 - cam.cx) / cam.fx;
  const double y_lo = (-0.5 - cam.cy) / cam.fy, y_hi = (cam.height - 0.5 - cam.cy) / cam.fy;
  // Per plane: does some corner lie inside it?
  std::array<bool, 6> inside{};
  for (int i = 0; i < 8; ++i) {
    const Vec3 p = T_CK * box_K.corner(Eigen::AlignedBox3d::CornerType(i));
    inside[0] = inside[0] || p.z() >= near;
    inside[1] = inside[1] || p.z() <= far;
    inside[2] = inside[2] || p.x() >= x_lo * p.z();
    inside[3] = inside[3] || p.x() <= x_hi * p.z();
    inside[4] = inside[4] || p.y() >= y_lo * p.z();
    inside[5] = inside[5] || p.y() <= y_hi * p.z();
  }
  return std::all_of(inside.begin(), inside.end(), [](bool b) { return b; });
}

}  // namespace

SubmapManager::SubmapManager(const SubmapConfig& cfg, const map::MapConfig& map_cfg, int feature_dim,
                             const features::FusionConfig& fusion)
    : cfg_(cfg), map_cfg_(map_cfg), feature_dim_(feature_dim), fusion_(fusion) {
  cfg_.validate();
  if (feature_dim_ < 0) throw std::invalid_argument("SubmapManager: negative feature dimension");
  map::OccupancyMap probe(map_cfg_);  // validates the map configuration now, not on the first frame
}

SubmapManager::~SubmapManager() = default;
SubmapManager::SubmapManager(SubmapManager&&) noexcept = default;
SubmapManager& SubmapManager::operator=(SubmapManager&&) noexcept = default;

const Submap* SubmapManager::findByKeyframe(std::uint64_t keyframe_id) const {
  const auto it = by_keyframe_.find(keyframe_id);
  return it == by_keyframe_.end() ? nullptr : submaps_[it->second].get();
}

Submap& SubmapManager::startSubmap(std::uint64_t keyframe_id, const Transform& T_WK, StartReason reason, double overlap) {
  auto s = std::make_shared<Submap>(map_cfg_, feature_dim_, fusion_);
  s->id = submaps_.size();
  s->keyframe_id = keyframe_id;
  s->T_WK = T_WK;
  s->T_KW = T_WK.inverse();
  s->reason = reason;
  s->start_overlap = overlap;
  s->map.trackChanges(track_changes_);
  by_keyframe_.emplace(keyframe_id, submaps_.size());
  submaps_.push_back(std::move(s));
  bounds_.emplace_back();
  changed_blocks_.emplace_back();
  changed_voxels_.emplace_back();
  last_keyframe_id_ = keyframe_id;
  return *submaps_.back();
}

void SubmapManager::trackChanges(bool on) {
  track_changes_ = on;
  for (auto& s : submaps_) s->map.trackChanges(on);
}

Submap& SubmapManager::mutableSubmap(std::size_t submap_id, const char* who) {
  if (submap_id >= submaps_.size())
    throw std::out_of_range(fmt::format("{}: no submap {} (there are {})", who, submap_id, submaps_.size()));
  return *submaps_[submap_id];
}

const Submap& SubmapManager::addSubmap(std::uint64_t keyframe_id, const Transform& T_WK, map::OccupancyMap&& map,
                                       features::SegmentTable&& segments) {
  const auto& mc = map.config();
  if (mc.voxel_size != map_cfg_.voxel_size || mc.map_size != map_cfg_.map_size)
    throw std::invalid_argument(fmt::format("SubmapManager::addSubmap: the map's voxel {} m / grid {} differ from the manager's {} m / {}",
                                            mc.voxel_size, mc.map_size, map_cfg_.voxel_size, map_cfg_.map_size));
  if (segments.dim() != feature_dim_)
    throw std::invalid_argument(fmt::format("SubmapManager::addSubmap: segment features of dimension {}, the manager's are {}",
                                            segments.dim(), feature_dim_));
  if (by_keyframe_.contains(keyframe_id))
    throw std::invalid_argument(fmt::format("SubmapManager::addSubmap: keyframe {} already anchors a submap", keyframe_id));
  Submap& s = startSubmap(keyframe_id, T_WK, submaps_.empty() ? StartReason::First : StartReason::Keyframes,
                          std::numeric_limits<double>::quiet_NaN());
  s.map = std::move(map);
  s.map.trackChanges(track_changes_);
  s.segments = std::move(segments);
  return s;
}

double SubmapManager::overlap(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_WC) const {
  checkDepth(&depth, cam, "SubmapManager::overlap");
  return submaps_.empty() ? 0.0 : overlapWith(*submaps_.back(), depth, cam, T_WC);
}

// The reference's depth overlap (OKVIS2-X SubmappingInterface::evaluateDepthOverlap): every 8th
// pixel along both axes, the fraction of samples already observed in the submap, 1 when
// nothing is sampled. The reference also samples every 4 voxels along each ray from the near
// plane to the measured depth; here only the measured point itself is tested (the brief's
// definition: does the surface this frame sees already lie in the submap's observed space).
// "Observed" = the voxel holds data (observed with weight > 0: free, occupied or on the ramp
// in between); OccupancyMap::state() != Unknown would miss the ramp voxels just in front of
// a surface, which are observed.
double SubmapManager::overlapWith(const Submap& s, const cv::Mat& depth, const PinholeCamera& cam,
                                  const Transform& T_WC) const {
  const Transform T_KC = s.T_KW * T_WC;
  const float near = float(map_cfg_.near_plane), far = float(map_cfg_.far_plane);
  const int stride = cfg_.overlap_stride;
  std::size_t samples = 0, observed = 0;
  for (int v = 0; v < depth.rows; v += stride) {
    const float* row = depth.ptr<float>(v);
    for (int u = 0; u < depth.cols; u += stride) {
      const float d = row[u];
      if (!(d >= near && d <= far)) continue;
      ++samples;
      const auto data = s.map.data(T_KC * cam.backProject(u, v, d));
      if (data && data->observed && data->weight > 0) ++observed;
    }
  }
  return samples == 0 ? 1.0 : double(observed) / double(samples);
}

// The new-submap rule (reference-notes.md "Submaps and SLAM"; OKVIS2-X
// SubmappingInterface::decideNewSubmap):
//   new submap iff (overlap < overlap_ratio OR keyframes since the submap started > max_keyframes)
//              AND frames integrated into the active submap > min_frames,
// evaluated, as in the reference, only for a frame whose keyframe differs from the active
// submap's anchor: a submap is keyed by its anchor keyframe, so without a new keyframe there
// is nothing to anchor a new submap to. The keyframe count goes up by one per keyframe id
// seen after the anchor (the reference's keyframeCounter_). A keyframe that already anchors an
// older submap (ids out of order) cannot anchor another one: such a frame goes into the active
// submap. Differences from the reference, on purpose: the overlap is taken with the active
// submap (the reference uses the submap before it, and none while there is only one), and
// only at the measured points (see overlapWith). One addition: the first frame tracked after a
// loss starts a submap at its own keyframe (SubmapInput::after_loss, StartReason::Loss).
FrameResult SubmapManager::select(const SubmapInput& in) {
  in.frame.validate("SubmapManager::integrate");  // before any submap is started: a rejected frame changes nothing
  FrameResult r;
  if (submaps_.empty()) {
    startSubmap(in.keyframe_id, in.T_WK, StartReason::First, std::numeric_limits<double>::quiet_NaN());
    r.started = true;
    r.reason = StartReason::First;
  } else {
    Submap& act = *submaps_.back();
    if (in.keyframe_id != act.keyframe_id && in.keyframe_id != last_keyframe_id_) {
      ++act.keyframes;
      last_keyframe_id_ = in.keyframe_id;
    }
    r.keyframes = act.keyframes;
    r.frames = act.frames;
    if (in.after_loss && in.keyframe_id != act.keyframe_id && !by_keyframe_.contains(in.keyframe_id)) {
      r.started = true;
      r.reason = StartReason::Loss;
      startSubmap(in.keyframe_id, in.T_WK, r.reason, std::numeric_limits<double>::quiet_NaN());
    } else if (cfg_.enabled && in.keyframe_id != act.keyframe_id && !by_keyframe_.contains(in.keyframe_id)) {
      r.overlap = overlapWith(act, *in.frame.depth, in.frame.depth_camera, in.T_WC);
      const bool low_overlap = r.overlap < cfg_.overlap_ratio;
      const bool many_keyframes = act.keyframes > std::size_t(cfg_.max_keyframes);
      if ((low_overlap || many_keyframes) && act.frames > std::size_t(cfg_.min_frames)) {
        r.started = true;
        r.reason = low_overlap ? StartReason::Overlap : StartReason::Keyframes;
        startSubmap(in.keyframe_id, in.T_WK, r.reason, r.overlap);
      }
    }
  }
  r.submap_id = submaps_.back()->id;
  r.anchor_id = submaps_.back()->keyframe_id;
  return r;
}

void SubmapManager::integrateSelected(const SubmapInput& in, FrameResult& r) {
  if (submaps_.empty()) throw std::logic_error("SubmapManager::integrateSelected before select");
  const Submap& act = *submaps_.back();
  map::IntegrationInput mi = in.frame;
  mi.T_KC = act.T_KW * in.T_WC;  // T_KC = T_WK^-1 T_WC
  r.stats = integrateInto(act.id, mi);
  r.submap_id = act.id;
  r.anchor_id = act.keyframe_id;
}

map::IntegrationStats SubmapManager::integrateInto(std::size_t submap_id, const map::IntegrationInput& in) {
  Submap& s = mutableSubmap(submap_id, "SubmapManager::integrateInto");
  const auto stats = s.map.integrate(in);
  ++s.frames;
  if (stats.blocks_allocated > 0) bounds_[submap_id].dirty = true;
  bounds_[submap_id].known_dirty = true;
  // Snapshots compare content versions; the blocks this frame changed are kept for the next.
  ++s.content_version;
  if (track_changes_) {
    auto& set = changed_blocks_[submap_id];
    for (const Eigen::Vector3i& b : s.map.lastChangedBlocks()) set.insert(packVoxelKey(b));
    changed_voxels_[submap_id].extend(s.map.lastChangedVoxels());
  }
  return stats;
}

FrameResult SubmapManager::integrate(const SubmapInput& in) {
  FrameResult r = select(in);
  integrateSelected(in, r);
  return r;
}

void SubmapManager::lookupSegments(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_WC, cv::Mat& ids) const {
  checkDepth(&depth, cam, "SubmapManager::lookupSegments");
  if (submaps_.empty()) {
    ids.create(depth.rows, depth.cols, CV_32SC1);
    ids.setTo(cv::Scalar(double(std::int32_t(map::kNotMapped))));
    return;
  }
  const Submap& act = *submaps_.back();
  act.map.lookupSegments(depth, cam, act.T_KW * T_WC, ids);
}

void SubmapManager::lookupSegmentsIn(std::size_t submap_id, const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_KC,
                                     cv::Mat& ids) const {
  checkDepth(&depth, cam, "SubmapManager::lookupSegmentsIn");
  if (submap_id >= submaps_.size())
    throw std::out_of_range(fmt::format("SubmapManager::lookupSegmentsIn: no submap {}", submap_id));
  submaps_[submap_id]->map.lookupSegments(depth, cam, T_KC, ids);
}

features::FusionStats SubmapManager::fuseSegments(const cv::Mat& ids, const features::PatchFeatures& F, int frame) {
  if (submaps_.empty()) throw std::logic_error("SubmapManager::fuseSegments before the first submap");
  return fuseSegmentsInto(submaps_.size() - 1, ids, F, frame);
}

features::FusionStats SubmapManager::fuseSegmentsInto(std::size_t submap_id, const cv::Mat& ids, const features::PatchFeatures& F,
                                                      int frame) {
  Submap& s = mutableSubmap(submap_id, "SubmapManager::fuseSegmentsInto");
  ++s.content_version;
  return s.segments.fuse(ids, F, frame);
}

void SubmapManager::updateSegmentGeometry(bool all) {
  for (std::size_t i = all ? 0 : (submaps_.empty() ? 0 : submaps_.size() - 1); i < submaps_.size(); ++i) updateSegmentGeometryOf(i);
}

void SubmapManager::updateSegmentGeometryOf(std::size_t submap_id) {
  Submap& s = mutableSubmap(submap_id, "SubmapManager::updateSegmentGeometryOf");
  s.segments.updateGeometry(s.map);
  ++s.content_version;
}

void SubmapManager::insertMapSegments() {
  for (auto& s : submaps_) {
    s->map.forEachOccupiedCell([&](const Vec3&, double, const map::VoxelData& d) {
      if (d.segment != map::kNoId && d.segment != map::kNotMapped) s->segments.insert(d.segment, 0);
    });
    ++s->content_version;
  }
}

SegmentId SubmapManager::maxSegmentId() const {
  SegmentId m = kNoSegment;
  for (const auto& s : submaps_)
    for (const auto& info : s->segments.segments()) m = std::max(m, info.id);
  return m;
}

std::shared_ptr<const SubmapManager> SubmapManager::snapshot(const SubmapManager* previous, SubmapChanges& changes) {
  changes = SubmapChanges{};
  auto snap = std::make_shared<SubmapManager>(cfg_, map_cfg_, feature_dim_, fusion_);
  snap->by_keyframe_ = by_keyframe_;
  snap->last_keyframe_id_ = last_keyframe_id_;
  snap->submaps_.reserve(submaps_.size());
  for (std::size_t i = 0; i < submaps_.size(); ++i) {
    const Submap& live = *submaps_[i];
    const Submap* before = previous && i < previous->submaps_.size() ? previous->submaps_[i].get() : nullptr;
    const bool same_content = before && before->content_version == live.content_version;
    const bool same_pose = before && before->pose_version == live.pose_version;
    if (!before) changes.added.push_back(i);
    if (!same_content) changes.changed.push_back(i);
    if (before && !same_pose) changes.moved.push_back(i);
    // Culling boxes computed now (a snapshot's const queries never write), or taken from the
    // previous snapshot where the content did not change.
    snap->bounds_.push_back(same_content && !previous->bounds_[i].dirty ? previous->bounds_[i] : Bounds{});
    if (same_content && same_pose) {
      snap->submaps_.push_back(previous->submaps_[i]);  // unchanged: shared
    } else if (same_content) {
      auto moved = std::make_shared<Submap>(*before);  // the previous copy's content (its map shared), the new pose
      moved->T_WK = live.T_WK, moved->T_KW = live.T_KW, moved->pose_version = live.pose_version;
      snap->submaps_.push_back(std::move(moved));
    } else {
      snap->submaps_.push_back(std::make_shared<Submap>(live));  // the map shared copy-on-write, the table copied
    }
    if (!same_content && track_changes_) {
      auto& keys = changed_blocks_[i];
      auto& out = changes.blocks[i];
      out.reserve(keys.size());
      for (const std::uint64_t k : keys) out.push_back(unpackVoxelKey(k));
      keys.clear();
      changes.voxels[i] = changed_voxels_[i];
      changed_voxels_[i].setEmpty();
    }
  }
  for (std::size_t i = 0; i < snap->submaps_.size(); ++i) {
    if (snap->bounds_[i].dirty) snap->computeBounds(i);
    if (snap->bounds_[i].known_dirty) snap->computeKnownBounds(i);
  }
  return snap;
}

std::size_t SubmapManager::blockCount() const { return sumOver([](const Submap& s) { return s.map.blockCount(); }); }
std::size_t SubmapManager::mapBytes() const { return sumOver([](const Submap& s) { return s.map.memoryBytes(); }); }
std::size_t SubmapManager::segmentCount() const { return sumOver([](const Submap& s) { return s.segments.size(); }); }
std::size_t SubmapManager::segmentBytes() const { return sumOver([](const Submap& s) { return s.segments.memoryBytes(); }); }
std::size_t SubmapManager::featureBytes() const { return sumOver([](const Submap& s) { return s.segments.featureBytes(); }); }

// Every published state that anchors a submap sets that submap's T_WK; submaps are rigid and
// never re-integrated (reference-notes.md "Submaps and SLAM").
std::size_t SubmapManager::updateKeyframePoses(const std::map<std::uint64_t, Transform>& T_WK) {
  std::size_t moved = 0;
  auto apply = [&](Submap& s, const Transform& pose) {
    s.T_WK = pose;
    s.T_KW = pose.inverse();
    ++s.pose_version;
    ++moved;
  };
  if (T_WK.size() <= submaps_.size()) {
    for (const auto& [id, pose] : T_WK)
      if (const auto it = by_keyframe_.find(id); it != by_keyframe_.end()) apply(*submaps_[it->second], pose);
  } else {
    for (const auto& s : submaps_)
      if (const auto it = T_WK.find(s->keyframe_id); it != T_WK.end()) apply(*s, it->second);
  }
  return moved;
}

map::Occupancy SubmapManager::state(const Vec3& point_W, int scale) const {
  bool free = false;
  for (const auto& s : submaps_) {
    const map::Occupancy o = s->map.state(s->T_KW * point_W, scale);
    if (o == map::Occupancy::Occupied) return o;
    free = free || o == map::Occupancy::Free;
  }
  return free ? map::Occupancy::Free : map::Occupancy::Unknown;
}

// Culling box: the submap's allocated blocks (the ray cast hits occupied cells only, and
// they live in blocks), padded by one block edge for the zero crossing interpolated just in
// front of the hit cell.
void SubmapManager::computeBounds(std::size_t i) const {
  const double block_edge = map::kBlockSize * map_cfg_.voxel_size, pad = block_edge;
  Bounds& b = bounds_[i];
  b.box_K.setEmpty();
  const int half = map_cfg_.map_size / 2;
  submaps_[i]->map.forEachBlock([&](const map::BlockView& view) {
    const Vec3 lo_K = (view.coord * map::kBlockSize - Eigen::Vector3i::Constant(half)).cast<double>() * map_cfg_.voxel_size;
    b.box_K.extend(lo_K);
    b.box_K.extend(lo_K + Vec3::Constant(block_edge));
  });
  if (!b.box_K.isEmpty()) {
    b.box_K.min() -= Vec3::Constant(pad);
    b.box_K.max() += Vec3::Constant(pad);
  }
  b.dirty = false;
}

void SubmapManager::computeKnownBounds(std::size_t i) const {
  bounds_[i].known_K = submaps_[i]->map.knownBoundsK();
  bounds_[i].known_dirty = false;
}

void SubmapManager::render(const PinholeCamera& cam, const Transform& T_WC, map::RenderOutput& out) const {
  const double near = map_cfg_.near_plane, far = map_cfg_.far_plane;
  const double block_edge = map::kBlockSize * map_cfg_.voxel_size, pad = block_edge;
  const float tol = float(4 * map_cfg_.voxel_size);  // a scale-2 cell: surfaces this close are the same surface
  bool first = true;
  for (std::size_t i = 0; i < submaps_.size(); ++i) {
    const Submap& s = *submaps_[i];
    const Transform T_KC = s.T_KW * T_WC;
    if (submaps_.size() > 1) {
      if (bounds_[i].dirty) computeBounds(i);
      if (!mayBeVisible(bounds_[i].box_K, T_KC.inverse(), cam, near - pad, far + pad)) continue;
    }
    if (first) {
      s.map.render(cam, T_KC, out);
      first = false;
      continue;
    }
    // One submap's render, merged into the output: per thread, so that readers may render one
    // snapshot at the same time (kept between calls: no per-frame allocation).
    thread_local map::RenderOutput scratch;
    s.map.render(cam, T_KC, scratch);
    for (int v = 0; v < cam.height; ++v) {
      const float* zs = scratch.depth.ptr<float>(v);
      const auto* ns = scratch.normals.ptr<cv::Vec3f>(v);
      const auto* cs = scratch.colour.ptr<cv::Vec3b>(v);
      const auto* is = scratch.segments.ptr<std::int32_t>(v);
      float* zo = out.depth.ptr<float>(v);
      auto* no = out.normals.ptr<cv::Vec3f>(v);
      auto* co = out.colour.ptr<cv::Vec3b>(v);
      auto* io = out.segments.ptr<std::int32_t>(v);
      for (int u = 0; u < cam.width; ++u) {
        if (!(zs[u] > 0)) continue;
        if (zo[u] > 0) {
          // The nearest surface wins (the older submap on a tie), except that a surface
          // without colour or id (a cell only ever seen from afar, at a coarse scale) loses to
          // one with data less than `tol` behind it, and wins over such one only when nearer
          // by more than `tol`.
          const bool out_data = io[u] != std::int32_t(map::kNoId) || co[u] != cv::Vec3b(0, 0, 0);
          const bool s_data = is[u] != std::int32_t(map::kNoId) || cs[u] != cv::Vec3b(0, 0, 0);
          const bool nearer = zs[u] < zo[u];
          const bool take = out_data == s_data ? nearer
                            : s_data           ? zs[u] < zo[u] + tol
                                               : zs[u] < zo[u] - tol;
          if (!take) continue;
        }
        zo[u] = zs[u], no[u] = ns[u], co[u] = cs[u], io[u] = is[u];
      }
    }
  }
  if (first) {  // nothing in view: the empty render
    out.depth.create(cam.height, cam.width, CV_32FC1);
    out.normals.create(cam.height, cam.width, CV_32FC3);
    out.colour.create(cam.height, cam.width, CV_8UC3);
    out.segments.create(cam.height, cam.width, CV_32SC1);
    out.depth.setTo(0);
    out.normals.setTo(cv::Scalar::all(0));
    out.colour.setTo(cv::Scalar::all(0));
    out.segments.setTo(cv::Scalar(double(std::int32_t(map::kNotMapped))));
  }
}

map::Mesh SubmapManager::mesh(const std::function<void(std::size_t, map::Mesh&)>& edit) const {
  map::Mesh merged;
  for (const auto& s : submaps_) {
    map::Mesh m = map::extractMesh(s->map);
    if (edit) edit(s->id, m);
    const std::size_t offset = merged.vertices_K.size();
    if (offset + m.vertices_K.size() > std::size_t(INT_MAX))
      throw std::invalid_argument("SubmapManager::mesh: too many vertices for int indices");
    for (const Eigen::Vector3f& p_K : m.vertices_K)
      merged.vertices_K.push_back((s->T_WK * p_K.cast<double>()).cast<float>());
    const Eigen::Vector3i shift = Eigen::Vector3i::Constant(int(offset));
    for (const Eigen::Vector3i& t : m.triangles) merged.triangles.push_back(t + shift);
    merged.colours.insert(merged.colours.end(), m.colours.begin(), m.colours.end());
    merged.segments.insert(merged.segments.end(), m.segments.begin(), m.segments.end());
  }
  return merged;
}

}  // namespace fa::submap
