#pragma once
// The planner's view of the map: every submap of a snapshot at its current pose, queried in
// W. A point is free when it is observed free in at least one submap and occupied in none
// (reference-notes.md, "Across submaps"); unknown space is never free. The start sphere is
// taken as free at launch (the robot sits there; its own body hides it from the camera).
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include <Eigen/Geometry>

#include "fa/map/occupancy_map.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::explore {

/// State of one map cell at `scale` (edge 2^scale voxels) from its max-pooled summary:
/// Occupied when any voxel in it is occupied, Free when every voxel is observed and free,
/// Unknown otherwise (never observed, or partly).
map::Occupancy cellState(const map::OccupancyMap& m, const Vec3& point_K, int scale);

/// A memo of the planner's map lookups for one snapshot, kept by its owner across
/// replannings so its memory is allocated once (MapView::setCache; clear() before each new
/// view: a bumped generation, no memset). With the SLAM in the loop a lookup reads every
/// overlapping submap; a replanning's collision checks and gain rays read the same cells
/// over and over (the capsules of an RRT overlap, the rays of 20 candidates cross near them).
/// Keys are cell keys (MapView's: kind, scale and the three cell coordinates in 20-bit
/// fields); cells are kept in bricks of 4 x 4 x 4 with a presence mask, found by open
/// addressing over a fixed power-of-two table of bricks, and the last brick found is kept:
/// a ray's or a capsule's next cell is mostly in the same brick, so most lookups cost no
/// hash probe and touch memory already in cache. Once the bricks run out (or their table is
/// 3/4 full) nothing more is kept in new bricks (lookups are computed as without it), so
/// memory stays bounded: 2^(log2_slots - 4) bricks of 520 bytes. Not thread-safe (one
/// planner thread). Hand-written: a std::unordered_map allocates a node per entry, which the
/// page-fault cost here forbids per replanning.
class CellCache {
 public:
  explicit CellCache(int log2_slots = 20);
  /// Forgets every entry (O(1)).
  void clear();
  /// The value kept for `key`, or nullptr.
  const std::uint64_t* find(std::uint64_t key) const;
  /// Keeps `value` for `key` (ignored when its brick is new and no brick is left).
  void insert(std::uint64_t key, std::uint64_t value);
  std::size_t size() const { return used_; }
  /// The most entries it can keep.
  std::size_t capacity() const { return 64 * max_bricks_; }
  /// No new brick can be taken.
  bool full() const { return bricks_used_ == max_bricks_ || 4 * (bricks_used_ + 1) > 3 * table_.size(); }
  /// Lookups since the last clear() that found their key, and that did not.
  std::size_t hits() const { return hits_; }
  std::size_t misses() const { return misses_; }

 private:
  static constexpr std::uint64_t kBrickMask = ~((std::uint64_t(3) << 40) | (std::uint64_t(3) << 20) | std::uint64_t(3));
  static int local(std::uint64_t key) { return int((key & 3) | (((key >> 20) & 3) << 2) | (((key >> 40) & 3) << 4)); }
  std::size_t slot(std::uint64_t brick_key) const { return std::size_t((brick_key * 0x9E3779B97F4A7C15ULL) >> shift_); }
  /// The brick holding `key`'s cell, or -1; with create, a new one when one is left.
  std::int64_t brick(std::uint64_t brick_key, bool create);
  std::int64_t findBrick(std::uint64_t brick_key) const;
  struct Slot {
    std::uint64_t key = 0;
    std::uint32_t brick = 0, generation = 0;
  };
  struct Brick {
    std::uint64_t present = 0;
    std::uint64_t values[64];
  };
  std::vector<Slot> table_;
  std::unique_ptr<Brick[]> bricks_;  // default-initialised: pages are touched when first used
  std::size_t max_bricks_ = 0, bricks_used_ = 0;
  int shift_;
  std::uint32_t generation_ = 1;
  std::size_t used_ = 0;
  mutable std::uint64_t last_key_ = 0;  // the last brick found (valid while last_generation_ is current)
  mutable std::int64_t last_brick_ = -1;
  mutable std::uint32_t last_generation_ = 0;
  mutable std::size_t hits_ = 0, misses_ = 0;
};

/// What the submaps that have stopped changing hold, cell by cell, kept across replannings.
/// With the SLAM in the loop a mission holds dozens of submaps and a lookup reads every one
/// that overlaps the cell (10-20 where the robot passed several times), but between two
/// replannings only the active submap changes: the others move only when a loop closure moves
/// them all (40 of 212 replannings of a 5-minute mission), and a late frame may change one.
/// So the submaps other than the active (newest) one that stayed unchanged over `join_after`
/// refresh() calls (a late frame may still go into the previous submap) join the static set,
/// in order, and a cell's combination over them (state at the check scale, log-odds for the
/// gain) is kept with the number of members folded into it; a later lookup folds in only the
/// members that joined since, then reads the others (the dynamic ones) as before. A member's
/// content change, another trust (MapView::trustFreeFrom) or a full table forgets everything,
/// and so does a member's move (a loop closure moves them all); only a content change restarts
/// a submap's wait to join, so after a move the unchanged submaps join again at once, each at
/// the pose it has then. With `move_tolerance` > 0 a member's move by at most half of it from
/// its pose when it joined, anywhere in its known box, is kept instead: the answers are then
/// those of the plain combination over the members at poses within move_tolerance of their
/// current ones. The default is 0 (every move forgets: exactly the plain combination;
/// MapView.StaticCellsChangeNoAnswer, MapView.StaticCellsKeepSmallMovesOnly): 2 cm kept the
/// table through 8 of about 38 moves of a 5-minute SLAM mission and saved nothing measurable
/// (a closure's rotation moves a submap's far side by more than its anchor). The mission
/// re-checks the segment being flown at the current poses: through the table only while it
/// is exact().
/// Not thread-safe (one planner thread).
class StaticCells {
 public:
  /// move_tolerance in metres (planner.static_move_tolerance).
  explicit StaticCells(int log2_slots = 20, int join_after = 10, double move_tolerance = 0)
      : cells_(log2_slots), join_after_(join_after), move_tolerance_(move_tolerance) {}
  /// Brings the static set up to date with `m` (a snapshot of the same mission as the last
  /// refresh) for free space trusted from `trust_from`.
  void refresh(const submap::SubmapManager& m, std::uint64_t trust_from);
  bool isStatic(std::size_t index) const { return index < is_static_.size() && is_static_[index]; }
  /// Submap indices of the static set, in the order they joined.
  const std::vector<std::size_t>& members() const { return order_; }
  std::uint64_t trust() const { return trust_; }
  /// Times everything was forgotten (a member changed, the trust changed, the table filled).
  std::size_t resets() const { return resets_; }
  /// Refreshes at which a member had moved, but within the tolerance (nothing forgotten).
  std::size_t movesKept() const { return moves_kept_; }
  /// Every move forgets (move_tolerance 0): the answers through the table are the plain ones.
  bool exact() const { return move_tolerance_ <= 0; }
  CellCache& cells() { return cells_; }

 private:
  void reset();
  struct Seen {
    std::uint64_t keyframe = ~0ULL, content = ~0ULL, pose = ~0ULL;
    bool sameContent(const Seen& o) const { return keyframe == o.keyframe && content == o.content; }
  };
  /// The most any point of submap i's known box moved from T_join to its current pose.
  static double displacement(const submap::SubmapManager& m, std::size_t i, const Transform& T_join);
  CellCache cells_;
  int join_after_;
  double move_tolerance_;
  std::vector<std::size_t> order_;
  std::vector<char> is_static_;
  std::vector<Seen> seen_;  // per submap index: at the last refresh
  std::vector<int> stable_;  // per submap index: refreshes since its content last changed
  std::vector<Transform> T_join_;  // per submap index: its pose when it joined (members)
  std::uint64_t trust_ = 0;
  std::size_t resets_ = 0, moves_kept_ = 0;
};

class MapView {
 public:
  explicit MapView(const submap::SubmapManager& submaps);
  /// A sphere taken as free where it is unknown (the start region at launch).
  void assumeFree(const Vec3& centre_W, double radius) { free_centre_ = centre_W, free_radius_ = radius; }
  /// The robot's own body: with the SLAM in the loop a correction can move a submap's surface
  /// into where the robot is, and the robot must still be able to leave. After this, a cell
  /// within the body sphere (radius plus half a check cell) that the map does not hold free
  /// is passed over only by a capsule that starts at the centre and does not move towards it,
  /// (b - a) . (cell - a) <= 0: the robot may back away from what the map puts in its body,
  /// never approach it. freeSphere(centre_W, radius) then holds; any other capsule or point
  /// is checked as usual.
  void assumeBodyFree(const Vec3& centre_W, double radius) {
    body_centre_ = centre_W;
    body_radius_ = radius + voxel_ * double(1 << check_scale_) * std::sqrt(3.0) / 2;  // every cell a sphere check of `radius` reads
  }

  /// With the SLAM in the loop, after a tracking loss it did not relocalise from: free space
  /// counts only in submaps anchored at keyframe_id or later (LiveSlamPoses::connectedSince);
  /// what older submaps hold free may be off by the loss's drift. Their occupied space still
  /// counts (it can only make the check stricter). 0: every submap (the default).
  void trustFreeFrom(std::uint64_t keyframe_id) { trust_from_ = keyframe_id; }
  std::uint64_t trustedFrom() const { return trust_from_; }

  /// Combined state of the cell of edge 2^scale voxels containing p_W: occupied in any submap
  /// -> Occupied; free in at least one (trusted: trustFreeFrom) -> Free; else Unknown.
  map::Occupancy state(const Vec3& p_W, int scale = 0) const;
  /// Free at the collision-check scale (or inside the assumed-free sphere and occupied nowhere).
  bool freePoint(const Vec3& p_W) const;
  /// The scale of the collision checks: a point is free when its whole max-pooled cell of
  /// 2^scale voxels is (1: 10 cm at 5 cm voxels; thin structures such as a shelf's boards,
  /// seen between, occupy a voxel or two of a cell and block it).
  void setCheckScale(int scale) { check_scale_ = scale; }
  /// Every check-scale cell within r of c free (freeCapsule of a point).
  bool freeSphere(const Vec3& c_W, double r) const { return freeCapsule(c_W, c_W, r); }
  /// The robot (radius r) can fly straight from a to b (freeCapsule).
  bool freeSegment(const Vec3& a_W, const Vec3& b_W, double r) const { return freeCapsule(a_W, b_W, r); }
  /// Every cell of the check scale whose centre is within r plus half the cell's diagonal of
  /// the segment a-b is free: no occupied or unknown voxel within r of it (exact at the cell
  /// resolution, no sampling gaps).
  bool freeCapsule(const Vec3& a_W, const Vec3& b_W, double r) const;
  /// Appends to `out` the centres (W) of the check-scale cells that are not free among those
  /// freeCapsule(a_W, b_W, r) reads (the robot's body is not passed over: every such cell).
  void blockedCells(const Vec3& a_W, const Vec3& b_W, double r, std::vector<Vec3>& out) const;
  /// Edge of a check-scale cell (m).
  double checkCell() const { return voxel_ * double(1 << check_scale_); }
  /// Log-odds for the entropy of the gain (mean over the cell of edge 2^scale voxels; the
  /// most occupied submap where several observed it); nullopt = unknown. `occupied` tells
  /// whether the cell holds an occupied voxel (a ray stops there).
  std::optional<float> logOdds(const Vec3& p_W, int scale, bool& occupied) const;
  /// logOdds at the centre of the W cell of edge 2^scale voxels that holds p_W (what the gain
  /// reads: the same cell as logOdds(p_W) for a map in W, a sample of it at 10 cm
  /// otherwise), memoised in the cache.
  std::optional<float> cellLogOdds(const Vec3& p_W, int scale, bool& occupied) const;
  /// Memoise the checks' and the gain's lookups in `cache` (cleared by the caller for each
  /// new view; nullptr: none). The results are the same with or without it.
  void setCache(CellCache* cache) { cache_ = cache; }
  /// Read the submaps of `statics` (refreshed against this view's submaps and trust) through
  /// its table, and look up only the others directly (nullptr: none). The same answers, except
  /// that where a cell is occupied the log-odds may come from another occupied submap.
  void setStatic(StaticCells* statics);
  /// Bounds (W) of the observed space, as the caller tracks it (the frontier map's box of
  /// every integration so far): the planner's sampling space.
  void setBounds(const Eigen::AlignedBox3d& b) { bounds_ = b; }
  const Eigen::AlignedBox3d& bounds() const { return bounds_; }
  const submap::SubmapManager& submaps() const { return submaps_; }
  double voxelSize() const { return voxel_; }

 private:
  /// Submaps whose box of allocated blocks (W) may hold p_W at `scale` (all of them for
  /// scales coarser than a block).
  template <class F>
  void forSubmapsAt(const Vec3& p_W, int scale, F&& f) const;
  /// Whether submap i's known box (W) may hold the cell at `scale` that holds p_W.
  bool mayHold(std::size_t i, const Vec3& p_W, int scale) const;
  /// The static table is in use (set, refreshed with this view's trust, not empty).
  bool useStatic() const { return static_ && static_->trust() == trust_from_ && !static_->members().empty(); }
  /// Folds the cell c (centre p_W) over the static members through the table (entries of
  /// `kind`), then over the dynamic submaps; step(submap) folds one submap into f.
  template <class Fold, class Step>
  void foldThroughStatic(const Eigen::Vector3i& c, const Vec3& p_W, int scale, int kind, Fold& f, Step&& step) const;
  /// The check-scale cell's state (centre p_W), through the static table when in use.
  map::Occupancy cellStateUncached(const Eigen::Vector3i& c, const Vec3& p_W) const;
  /// logOdds at a cell's centre p_W, through the static table when in use.
  std::optional<float> logOddsUncached(const Eigen::Vector3i& c, const Vec3& p_W, int scale, bool& occupied) const;
  /// Free at the check scale given the cell's state (or in the assumed-free sphere).
  bool freeOf(map::Occupancy o, const Vec3& p_W) const;
  /// freePoint of the centre of the check-scale cell c, its state memoised.
  bool freeCell(const Eigen::Vector3i& c, const Vec3& centre_W) const;
  /// f(cell, centre_W) for every check-scale cell freeCapsule(a, b, r) reads, while it holds.
  template <class F>
  bool everyCapsuleCell(const Vec3& a_W, const Vec3& b_W, double r, F&& f) const;

  const submap::SubmapManager& submaps_;
  std::vector<Eigen::AlignedBox3d> boxes_W_;  // per submap: its known box in W (culling)
  Eigen::AlignedBox3d bounds_;
  double voxel_ = 0.05;
  Vec3 free_centre_ = Vec3::Zero();
  double free_radius_ = 0;
  Vec3 body_centre_ = Vec3::Zero();
  double body_radius_ = 0;
  int check_scale_ = 1;
  std::uint64_t trust_from_ = 0;
  CellCache* cache_ = nullptr;
  StaticCells* static_ = nullptr;
  std::vector<std::size_t> dynamic_;  // with static_: the submaps not in it
};

}  // namespace fa::explore
