#pragma once
// The exploration planner: one replanning from a map snapshot.
//   geometric (the reference, after semanticeight / the 2025 submap planner): n_c candidate
//     views near global frontiers plus turning in place; each scored by the information gain
//     of its ray fan (gain.hpp), which also gives its yaw; utility = gain / time with
//     time = max(path length / v_max, |yaw change| / yaw_rate_max); the best reachable one wins.
//   semantic (FindAnything, paper section "Application: Autonomous MAV Exploration"): the
//     query's cosine with every segment of every submap; each segment at or above beta makes a
//     cube of edge cube_size at its centroid (current submap pose); 3-D NMS over the cubes;
//     candidates are sampled inside the surviving cubes first (until n_c accepted or
//     max_tries_factor x n_c tried), the rest near frontiers; utility x w_j (eq. 2).
//   nearest-frontier (Yamauchi 1997): fly to the closest reachable frontier cluster.
// Paths are computed only where needed: candidates are visited by decreasing upper bound of
// their utility (gain w / max(straight distance / v, yaw / omega), a path being no shorter than
// the straight line), and the search stops when no remaining bound beats the best utility
// found: the same winner as planning a path to every candidate. Gains are computed the same
// way, lazily (planner.lazy_gain): only for candidates whose bound could still win.
#include <cstdint>
#include <functional>
#include <optional>
#include <random>
#include <vector>

#include "fa/core/segment_id.hpp"
#include "fa/explore/explore_config.hpp"
#include "fa/explore/frontiers.hpp"
#include "fa/explore/gain.hpp"
#include "fa/explore/path_clearance.hpp"
#include "fa/explore/path_planner.hpp"

namespace fa::explore {

struct SemanticCube {
  Eigen::AlignedBox3d box_W;
  float score = 0;          ///< cosine of the segment with the query
  std::size_t submap = 0;
  SegmentId segment = kNoSegment;
  std::uint32_t voxels = 0;
};

/// The cube of edge cube_size at a segment's centroid (the paper's 1 m cube), its centre's
/// height clamped to the flight band [z_lo, z_hi]: candidates are sampled inside it, and a
/// segment on the floor or the ceiling would otherwise make a cube no robot position is in.
Eigen::AlignedBox3d segmentCube(const Vec3& centroid_W, double cube_size, double z_lo = -1e9, double z_hi = 1e9);
/// Cubes of every segment whose cosine with `query` (normalised) is >= beta, best first,
/// after NMS; segments with fewer than min_voxels voxels make none. Each cube is
/// segmentCube(centroid, cube_size, z_lo, z_hi).
std::vector<SemanticCube> semanticCubes(const submap::SubmapManager& submaps, const std::vector<float>& query, double beta,
                                        double cube_size, double nms_iou, std::uint32_t min_voxels = 1, double z_lo = -1e9,
                                        double z_hi = 1e9);
/// 3-D non-maximum suppression: by decreasing score, a cube whose IoU with a kept one is above
/// `iou` is dropped.
std::vector<SemanticCube> cubeNms(std::vector<SemanticCube> cubes, double iou);
double boxIoU(const Eigen::AlignedBox3d& a, const Eigen::AlignedBox3d& b);
/// Indices of the frontiers whose centre lies within `reach` of a cube (inside one: 0), in
/// order: where planner.cube_frontier_share draws its frontier candidates first.
std::vector<std::size_t> frontiersNearCubes(const std::vector<FrontierCell>& frontiers, const std::vector<SemanticCube>& cubes,
                                            double reach);
/// Equation (2): w_j = the best cosine of a cube holding p when that is >= beta, else beta / 2.
double semanticWeight(const Vec3& p_W, const std::vector<SemanticCube>& cubes, double beta);

struct Candidate {
  Vec3 p_W = Vec3::Zero();
  double yaw = 0, gain = 0, weight = 1, utility = 0, path_length = 0, time = 0;
  bool in_place = false;   ///< candidate 0: turn in place
  bool semantic = false;   ///< sampled inside a semantic cube
  bool reachable = false;  ///< a path was found (only evaluated where needed)
  bool evaluated = false;  ///< gain and yaw computed (lazily: only where the candidate could still win)
  std::vector<Vec3> path;
};

struct PlanStats {
  double total_ms = 0, sample_ms = 0, gain_ms = 0, path_ms = 0, semantic_ms = 0, clear_ms = 0;  // clear: PathClearer
  std::size_t tried = 0, accepted = 0, paths = 0, frontiers = 0, gains = 0;  // gains: candidates whose gain was computed
};

struct Plan {
  std::optional<Candidate> best;     ///< nullopt: no valid candidate
  std::vector<Candidate> candidates; ///< every accepted candidate (for display)
  std::vector<SemanticCube> cubes;
  PlanStats stats;
};

class ExplorationPlanner {
 public:
  /// `gain` carries the camera's fields of view and pitch. Throws std::invalid_argument for
  /// an unknown planner name.
  /// `estimated_poses`: the map is built on estimated poses (the SLAM in the loop), so paths
  /// and candidate goals keep mav.slam_clearance more clearance where there is room.
  ExplorationPlanner(const PlannerConfig& cfg, const MavConfig& mav, const GainConfig& gain, std::uint64_t seed,
                     bool estimated_poses = false);
  /// One replanning from `start` (where the MAV next rests) with heading `yaw`. `query`: the
  /// normalised text feature (semantic planner; nullptr or empty = none, then geometric).
  Plan plan(const MapView& view, const std::vector<FrontierCell>& frontiers, const Vec3& start, double yaw,
            const std::vector<float>* query);
  const PathPlanner& paths() const { return paths_; }
  /// The chosen paths' refinement (the SLAM in the loop and planner.path_clear_shift > 0), or nullptr.
  const PathClearer* clearer() const { return clearer_ ? &*clearer_ : nullptr; }
  /// A path from start to goal in the view's known free space (the robot's radius and margin),
  /// or nullopt (the operator's "return": back to the launch point).
  std::optional<std::vector<Vec3>> pathTo(const MapView& view, const Vec3& start, const Vec3& goal) const {
    return paths_.plan(view, start, goal, view.bounds());
  }

 private:
  Plan planUtility(const MapView& view, const std::vector<FrontierCell>& frontiers, const Vec3& start, double yaw,
                   const std::vector<float>* query);
  Plan planNearest(const MapView& view, const std::vector<FrontierCell>& frontiers, const Vec3& start, double yaw);
  std::optional<Vec3> sampleNear(const MapView& view, const Vec3& p, double spread);
  /// q (free at the robot's radius), or a point up to 0.2 m from it that has the paths'
  /// preferred clearance (the SLAM in the loop) when a few tries find one.
  Vec3 roomier(const MapView& view, const Vec3& q);
  /// Paths from `start` in `view` for one replanning: one shared tree (planner.rrt_shared_tree)
  /// or a fresh search per goal.
  std::function<std::optional<std::vector<Vec3>>(const Vec3&)> pathSession(const MapView& view, const Vec3& start) const;
  /// Time to fly `length` and turn by `yaw_change`: max(length / v, yaw / omega, min_time).
  double flightTime(double length, double yaw_change) const;
  PlannerConfig cfg_;
  MavConfig mav_;
  GainConfig gain_;       ///< the raw entropy (settled_bits 0)
  GainConfig gain_cube_;  ///< inside a semantic cube (planner.cube_gain_from_settled)
  PathPlanner paths_;
  std::optional<PathClearer> clearer_;
  std::mt19937_64 rng_;
};

}  // namespace fa::explore
