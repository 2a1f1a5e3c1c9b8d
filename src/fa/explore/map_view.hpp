#pragma once
// The planner's view of the map: every submap of a snapshot at its current pose, queried in
// W. A point is free when it is observed free in at least one submap and occupied in none
// (reference-notes.md, "Across submaps"); unknown space is never free. The start sphere is
// taken as free at launch (the robot sits there; its own body hides it from the camera).
#include <cmath>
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

  /// Combined state of the cell of edge 2^scale voxels containing p_W: occupied in any submap
  /// -> Occupied; free in at least one -> Free; else Unknown.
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
  /// Log-odds for the entropy of the gain (mean over the cell of edge 2^scale voxels; the
  /// most occupied submap where several observed it); nullopt = unknown. `occupied` tells
  /// whether the cell holds an occupied voxel (a ray stops there).
  std::optional<float> logOdds(const Vec3& p_W, int scale, bool& occupied) const;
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

  const submap::SubmapManager& submaps_;
  std::vector<Eigen::AlignedBox3d> boxes_W_;  // per submap: its known box in W (culling)
  Eigen::AlignedBox3d bounds_;
  double voxel_ = 0.05;
  Vec3 free_centre_ = Vec3::Zero();
  double free_radius_ = 0;
  Vec3 body_centre_ = Vec3::Zero();
  double body_radius_ = 0;
  int check_scale_ = 1;
};

}  // namespace fa::explore
