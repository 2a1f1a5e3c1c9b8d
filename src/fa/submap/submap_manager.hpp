#pragma once
// Volumetric submaps anchored to SLAM keyframes (system.md step 2; reference-notes.md,
// "Submaps and SLAM (OKVIS2-X)").
//
// Frames (fa/core/transform.hpp): W world, C camera, K a submap's anchor keyframe (the SLAM's
// body frame of that keyframe). Every submap is an fa::map::OccupancyMap in its own frame K
// (point_K, poses T_KC) plus the current estimate T_WK of its keyframe. Only the newest
// (active) submap receives data, with T_KC = T_WK^-1 T_WC. When the SLAM moves a keyframe
// (updateKeyframePoses), the submap anchored to it moves rigidly with it; nothing is
// re-integrated.
//
// Keyframe poses: the manager keeps no keyframe-pose table. Each frame carries the id of its
// (latest) keyframe and that keyframe's current pose T_WK; the pose is read only when the
// frame starts a submap anchored to that keyframe. An anchored keyframe's pose changes only
// through updateKeyframePoses(), which the caller feeds with every state the SLAM publishes
// after an optimisation (typically before integrating the next frame).
//
// Queries (state, render, mesh) combine every submap at its current pose, in W.
//
// Segments: every submap has its own segment table (fa::features::SegmentTable, centroids and
// boxes in K). Tracked ids come from the mapper's one allocator (fa::SegmentIdAllocator), so a
// tracked id names one segment of one submap (ids given from outside, e.g. a dataset's
// instance ids, may repeat across submaps: a segment is (submap, id)); tracking runs against
// the submap the frame goes into (a new submap's
// lookup is all "not mapped", so its segments are new: reference-notes.md, "The released
// FindAnything code"). The same object seen from two submaps is two segments; queries merge
// them in 3-D (fa/query/query.hpp, searchSubmaps).
//
// Files (save / load): DIR/submaps.json, the index (format tag, version, generation, the
// submap config, the id counter, and per submap its anchor keyframe, T_WK, counters and file
// names), and per submap DIR/submaps/gG_NNN.famap (fa::map::OccupancyMap) and gG_NNN.fasegs
// (its segment table), G the save's generation. A save writes new files only, then the index
// (atomically), then removes the older generation's files: an interrupted save leaves the
// previous set whole.
//
// Thread safety: integrate(), select(), integrateSelected(), integrateInto(), fuseSegments(),
// updateSegmentGeometry(), insertMapSegments(), addSubmap() and updateKeyframePoses() are
// exclusive (no other call meanwhile). The other const queries may run concurrently with each
// other (render() keeps its scratch images per thread).
//
// Snapshots (snapshot()): an immutable copy for reader threads. Submaps whose content and
// pose did not change since the previous snapshot are shared with it; a changed one is copied
// (its occupancy map copy-on-write: the writer pays the copy at its next integration, see
// fa/map/occupancy_map.hpp). The writer keeps integrating while readers query, mesh or render
// a snapshot; a snapshot never changes.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <unordered_map>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <tsl/robin_set.h>

#include "fa/core/camera.hpp"
#include "fa/core/segment_id.hpp"
#include "fa/core/voxel_key.hpp"
#include "fa/core/transform.hpp"
#include "fa/map/map_config.hpp"
#include "fa/map/mesher.hpp"
#include "fa/features/segment_table.hpp"
#include "fa/map/occupancy_map.hpp"
#include "fa/submap/submap_config.hpp"

namespace fa::submap {

/// Why a submap was started.
enum class StartReason : std::uint8_t {
  First,      ///< the first frame the manager saw
  Overlap,    ///< the frame overlapped the active submap less than overlap_ratio
  Keyframes,  ///< more than max_keyframes keyframes were seen while the active submap was active
  Loss,       ///< the first frame tracked after a tracking loss (SubmapInput::after_loss)
};
const char* toString(StartReason r);

/// One frame for the manager: the images of a fa::map::IntegrationInput (its T_KC is set by
/// the manager), the camera pose in W and the frame's keyframe.
struct SubmapInput {
  map::IntegrationInput frame;             ///< depth, colour, segment ids and their cameras
  Transform T_WC = Transform::Identity();  ///< camera pose of this frame
  std::uint64_t keyframe_id = 0;           ///< the SLAM's latest keyframe when the frame was taken
  /// The current pose estimate of keyframe keyframe_id. Anchors the submap this frame starts
  /// (if any); ignored otherwise.
  Transform T_WK = Transform::Identity();
  /// The first frame tracked after a tracking loss: it starts a submap at its keyframe whenever
  /// that keyframe anchors none (whatever the overlap and the frame count), so what was mapped
  /// after the loss never shares a submap with what was mapped before it. Until a
  /// relocalisation ties the two, their relative pose is dead reckoning only.
  bool after_loss = false;

  /// Depth with colour and segment ids registered to it (one camera for all three); nullptr
  /// for what a frame does not have.
  static SubmapInput registered(const cv::Mat& depth, const cv::Mat* colour, const cv::Mat* segments,
                                const PinholeCamera& cam, const Transform& T_WC, std::uint64_t keyframe_id,
                                const Transform& T_WK) {
    SubmapInput in;
    in.frame = map::IntegrationInput::registered(depth, colour, segments, cam, Transform::Identity());
    in.T_WC = T_WC;
    in.keyframe_id = keyframe_id;
    in.T_WK = T_WK;
    return in;
  }
};

/// One submap: an occupancy map in the frame K of its anchor keyframe, and that keyframe's
/// current pose. Read through SubmapManager (const); the manager alone changes it.
struct Submap {
  std::size_t id = 0;              ///< creation order: 0, 1, ...
  std::uint64_t keyframe_id = 0;   ///< the anchor keyframe K (the key of the submap)
  Transform T_WK = Transform::Identity();  ///< current pose of the anchor keyframe
  Transform T_KW = Transform::Identity();  ///< T_WK^-1, kept with it
  map::OccupancyMap map;           ///< point_K, poses T_KC
  features::SegmentTable segments; ///< the segments fused into this submap (centroids, boxes in K)
  std::size_t frames = 0;          ///< frames integrated
  std::size_t keyframes = 0;       ///< keyframes seen after the anchor while this submap was active
  StartReason reason = StartReason::First;
  /// Overlap with the previously active submap of the frame that started this one (NaN for the
  /// first submap).
  double start_overlap = std::numeric_limits<double>::quiet_NaN();
  /// Bumped by every change of the map or the segment table (content) and of T_WK (pose):
  /// what snapshots compare to share unchanged submaps.
  std::uint64_t content_version = 0, pose_version = 0;

  Submap(const map::MapConfig& cfg, int feature_dim, const features::FusionConfig& fusion)
      : map(cfg), segments(feature_dim, fusion) {}
};

/// What changed between two snapshots (SubmapManager::snapshot), by submap id.
struct SubmapChanges {
  std::vector<std::size_t> added;    ///< submaps that did not exist in the previous snapshot
  std::vector<std::size_t> changed;  ///< map or segments changed (added ones included)
  std::vector<std::size_t> moved;    ///< T_WK changed (a SLAM optimisation moved the anchor)
  /// Per changed submap, the blocks integrations changed (block coordinates, each once, in no
  /// particular order), and the voxel box of every octree node they touched (coarse free space
  /// included; map grid indices, empty when nothing was integrated).
  std::map<std::size_t, std::vector<Eigen::Vector3i>> blocks;
  std::map<std::size_t, Eigen::AlignedBox3i> voxels;
  bool empty() const { return added.empty() && changed.empty() && moved.empty(); }
};

/// What integrate() did with a frame.
struct FrameResult {
  std::size_t submap_id = 0;      ///< the submap the frame was integrated into
  std::uint64_t anchor_id = 0;    ///< that submap's keyframe id
  bool started = false;           ///< this frame started that submap
  StartReason reason = StartReason::First;  ///< why, when started
  /// Overlap of the frame with the active submap, when the new-submap rule was evaluated
  /// (enabled, and the frame's keyframe differs from the active anchor); NaN otherwise.
  double overlap = std::numeric_limits<double>::quiet_NaN();
  std::size_t keyframes = 0;      ///< keyframes seen by the previously active submap (rule input)
  std::size_t frames = 0;         ///< frames the previously active submap had integrated (rule input)
  map::IntegrationStats stats;    ///< of the integration into the submap
};

class SubmapManager {
 public:
  /// Throws std::invalid_argument for a bad SubmapConfig (submap.*) or MapConfig (map.*).
  /// feature_dim and fusion configure every submap's segment table (0: no features).
  explicit SubmapManager(const SubmapConfig& cfg = {}, const map::MapConfig& map_cfg = {}, int feature_dim = 0,
                         const features::FusionConfig& fusion = {});
  ~SubmapManager();
  SubmapManager(SubmapManager&&) noexcept;
  SubmapManager& operator=(SubmapManager&&) noexcept;
  SubmapManager(const SubmapManager&) = delete;
  SubmapManager& operator=(const SubmapManager&) = delete;

  /// An immutable copy for readers (see the top of this file): submaps unchanged since
  /// `previous` (the last snapshot, or nullptr) are shared with it. `changes` receives what
  /// changed since `previous` (blocks only while trackChanges() is on). Writer thread only.
  std::shared_ptr<const SubmapManager> snapshot(const SubmapManager* previous, SubmapChanges& changes);
  /// Keep the blocks every integration changes, per submap, until the next snapshot() (off by
  /// default: a batch run takes no snapshot and keeps nothing).
  void trackChanges(bool on);

  const SubmapConfig& config() const { return cfg_; }
  const map::MapConfig& mapConfig() const { return map_cfg_; }

  /// Applies the new-submap rule (a new submap anchored at in.keyframe_id with T_WK = in.T_WK,
  /// see submap_manager.cpp for the rule), then integrates the frame into the active submap
  /// with T_KC = T_WK^-1 T_WC. The first frame starts the first submap. Throws
  /// std::invalid_argument, before changing anything, for a missing depth image or an image
  /// whose type or size does not fit (depth CV_32FC1, colour CV_8UC3, ids CV_32SC1, each the
  /// size of its camera). The same as select(in) followed by integrateSelected(in, result).
  FrameResult integrate(const SubmapInput& in);
  /// The first half of integrate(): validates the frame and applies the new-submap rule, so
  /// that the frame's segment ids can be looked up in, and its features fused into, the
  /// submap it will go into (lookupSegments, fuseSegments) before integrateSelected(). The
  /// rule counts each keyframe once, so selecting a frame twice changes nothing more.
  FrameResult select(const SubmapInput& in);
  /// The second half: integrates the frame selected by select() (with its result) into the
  /// active submap, with T_KC = T_WK^-1 T_WC.
  void integrateSelected(const SubmapInput& in, FrameResult& r);
  /// Integrates a frame into submap `submap_id`, active or not, with the pose in.T_KC relative
  /// to that submap's anchor: a frame whose segments came back late goes into the submap it
  /// was selected for, at its pose relative to that keyframe, whatever moved since. Throws
  /// std::out_of_range for an unknown submap, std::invalid_argument for a bad frame.
  map::IntegrationStats integrateInto(std::size_t submap_id, const map::IntegrationInput& in);

  // ---- segments of the active submap ------------------------------------------------
  /// The largest segment id in any submap's table (0 when none): a mapper continuing this map
  /// allocates from one past it.
  SegmentId maxSegmentId() const;
  /// Per pixel, the segment id of the active submap at the measured point
  /// (fa::map::OccupancyMap::lookupSegments with T_KC = T_WK^-1 T_WC); all "not mapped"
  /// before the first submap.
  void lookupSegments(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_WC, cv::Mat& ids) const;
  /// The same in submap `submap_id` with the pose T_KC relative to its anchor.
  void lookupSegmentsIn(std::size_t submap_id, const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_KC,
                        cv::Mat& ids) const;
  /// Equation (1) into the active submap's segment table (SegmentTable::fuse). Throws
  /// std::logic_error before the first submap.
  features::FusionStats fuseSegments(const cv::Mat& ids, const features::PatchFeatures& F, int frame);
  /// The same into submap `submap_id`'s table (std::out_of_range for an unknown one).
  features::FusionStats fuseSegmentsInto(std::size_t submap_id, const cv::Mat& ids, const features::PatchFeatures& F,
                                         int frame);
  /// Refreshes voxel counts, centroids and boxes of the active submap's segments from its
  /// map (all submaps' with all = true).
  void updateSegmentGeometry(bool all = false);
  /// The same for one submap.
  void updateSegmentGeometryOf(std::size_t submap_id);
  /// Adds every id held by an occupied cell of each submap to that submap's table (the
  /// dataset's instance ids used as segments: a table of ids without features).
  void insertMapSegments();
  /// Feature dimension of the segment tables (0: none).
  int featureDim() const { return feature_dim_; }

  /// Appends a finished submap, e.g. one read from disk (it becomes the active one). The
  /// map's voxel size and grid must equal the manager's map config and the table's dimension
  /// the manager's; throws std::invalid_argument otherwise, or for a keyframe id that already
  /// anchors a submap.
  const Submap& addSubmap(std::uint64_t keyframe_id, const Transform& T_WK, map::OccupancyMap&& map,
                          features::SegmentTable&& segments);

  // ---- files --------------------------------------------------------------------------
  /// Writes DIR/submaps.json and DIR/submaps/NNN.famap, NNN.fasegs (see the top of this
  /// file). Throws fa::InputError naming the file that could not be written.
  void save(const std::filesystem::path& dir) const;
  /// Reads a folder written by save(). Throws fa::InputError naming the file for a missing,
  /// truncated or foreign file, or an index that does not match its files.
  static SubmapManager load(const std::filesystem::path& dir);

  // ---- totals -------------------------------------------------------------------------
  std::size_t blockCount() const;
  std::size_t mapBytes() const;      ///< occupancy maps
  std::size_t segmentCount() const;  ///< rows of all segment tables
  std::size_t segmentBytes() const;  ///< segment tables
  std::size_t featureBytes() const;  ///< of those, the mean features
  /// The same for depth with colour and ids registered to it.
  FrameResult integrate(const cv::Mat& depth, const cv::Mat* colour, const cv::Mat* segments, const PinholeCamera& cam,
                        const Transform& T_WC, std::uint64_t keyframe_id, const Transform& T_WK) {
    return integrate(SubmapInput::registered(depth, colour, segments, cam, T_WC, keyframe_id, T_WK));
  }

  /// Sets T_WK of every submap whose anchor keyframe is in `T_WK` (the states the SLAM
  /// published); other keyframes are ignored. Nothing is re-integrated. Returns the number
  /// of submaps moved.
  std::size_t updateKeyframePoses(const std::map<std::uint64_t, Transform>& T_WK);

  /// Fraction of the depth samples (every overlap_stride-th pixel along both axes, depth in
  /// [near_plane, far_plane] of the map config) whose measured point, in the active submap's
  /// frame, lies in observed space of the active submap (a voxel with data: free, occupied or
  /// in between). 1 when no pixel is sampled (nothing says the view left the submap), 0 when
  /// there is no submap yet.
  double overlap(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_WC) const;

  // ---- queries over all submaps at their current poses, in W ----------------------------
  /// Occupied if the point is occupied in any submap; else Free if free in at least one;
  /// else Unknown (OccupancyMap::state of every submap at point_K = T_KW point_W).
  map::Occupancy state(const Vec3& point_W, int scale = 0) const;
  /// Ray-casts every submap that could be in view (its allocated blocks, padded, meet the
  /// camera's frustum) from T_KC = T_WK^-1 T_WC and keeps per pixel the nearest surface
  /// (the older submap on a tie), preferring within 4 voxels a surface with colour or a
  /// segment id over one without (a cell another submap saw only from afar). Depth is along C's optical axis, so comparable across
  /// submaps; normals (in C) are those of the submap that won the pixel (computed from its own
  /// rendered depth; across a seam that avoids a normal made of two submaps' depths).
  void render(const PinholeCamera& cam, const Transform& T_WC, map::RenderOutput& out) const;
  /// The meshes of all submaps (fa::map::extractMesh) merged into one, in W: here the field
  /// vertices_K holds point_W (the mesh's frame is W), triangles index the merged vertices.
  /// `edit`, when given, sees each submap's mesh (its index, the mesh in K) before it is
  /// moved to W and merged (e.g. to colour it).
  map::Mesh mesh(const std::function<void(std::size_t, map::Mesh&)>& edit = {}) const;

  // ---- access ------------------------------------------------------------------------
  std::size_t size() const { return submaps_.size(); }
  bool empty() const { return submaps_.empty(); }
  /// Submap by creation order (0 <= i < size()).
  const Submap& submap(std::size_t i) const { return *submaps_.at(i); }
  /// The submap anchored to keyframe_id, nullptr if none.
  const Submap* findByKeyframe(std::uint64_t keyframe_id) const;
  /// The box (K) of everything submap i knows (OccupancyMap::knownBoundsK): outside it the
  /// submap answers Unknown. Computed lazily after integrations (so not on a manager other
  /// threads read; a snapshot's boxes are computed when it is published).
  const Eigen::AlignedBox3d& knownBoundsK(std::size_t i) const {
    if (bounds_.at(i).known_dirty) computeKnownBounds(i);
    return bounds_[i].known_K;
  }
  /// The submap that receives frames, nullptr before the first frame.
  const Submap* active() const { return submaps_.empty() ? nullptr : submaps_.back().get(); }

 private:
  Submap& startSubmap(std::uint64_t keyframe_id, const Transform& T_WK, StartReason reason, double overlap);
  Submap& mutableSubmap(std::size_t submap_id, const char* who);
  void computeBounds(std::size_t i) const;
  double overlapWith(const Submap& s, const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_WC) const;
  template <class F>
  std::size_t sumOver(F&& f) const {
    std::size_t n = 0;
    for (const auto& s : submaps_) n += f(*s);
    return n;
  }

  SubmapConfig cfg_;
  map::MapConfig map_cfg_;
  int feature_dim_ = 0;
  features::FusionConfig fusion_;
  // Creation order; the last is active. Shared pointers: a snapshot shares the submaps that
  // did not change since the one before it (never the writer's own, see snapshot()).
  std::vector<std::shared_ptr<Submap>> submaps_;
  bool track_changes_ = false;
  // Per submap, while tracking: block keys changed since the last snapshot, and the voxel box.
  std::vector<tsl::robin_set<std::uint64_t, VoxelKeyHash>> changed_blocks_;
  std::vector<Eigen::AlignedBox3i> changed_voxels_;
  std::unordered_map<std::uint64_t, std::size_t> by_keyframe_;  // anchor keyframe id -> index
  std::uint64_t last_keyframe_id_ = 0;                         // latest keyframe seen by the active submap
  // Render culling: per submap the box of its allocated blocks in K, recomputed lazily after
  // an integration allocated blocks.
  struct Bounds {
    Eigen::AlignedBox3d box_K;
    bool dirty = true;
    Eigen::AlignedBox3d known_K;  // knownBoundsK(): blocks and coarse free space
    bool known_dirty = true;
  };
  void computeKnownBounds(std::size_t i) const;
  mutable std::vector<Bounds> bounds_;
};

}  // namespace fa::submap
