#pragma once
// Collision-free paths in known free space (reference-notes.md, "Paths"): OMPL's informed
// RRT* in a 3-D real vector space bounded by the observed map and the flight band, stopping at
// the first solution (a cost threshold every solution meets), then simplified (vertices
// reduced, close ones collapsed). Validity: a state is valid when the robot's sphere is free, a
// motion when every 10 cm max-pooled map cell within the robot's radius of the segment is free
// (MapView::freeCapsule): unknown space is never entered.
// A goal in line of sight is joined straight, without sampling. With a preferred clearance
// (PathConfig::preferred_radius: the SLAM in the loop) a path keeps it where there is room and
// falls back to the bare radius where there is not.
//
// Determinism: OMPL's generators used here (the state sampler, the planner's, the simplifier's)
// are seeded from PathConfig::seed and the number of queries so far, not from OMPL's
// process-wide sequence; the search is bounded by an iteration count (wall time only as a
// safety bound): the same seed gives the same paths.
#include <cstdint>
#include <optional>
#include <vector>

#include "fa/explore/map_view.hpp"

namespace fa::explore {

struct PathConfig {
  double radius = 0.25;      ///< m, robot radius
  /// m, clearance sought first where there is room (0 or <= radius: none). When the goal's
  /// sphere of this radius is free, a path is first planned with this radius outside a ball
  /// of `preferred_free_zone` around the start (where the robot may already be near a wall)
  /// and with `radius` everywhere; when none is found in `preferred_iterations`, with
  /// `radius` alone (a door).
  double preferred_radius = 0;
  double preferred_free_zone = 0.5;  ///< m
  int preferred_iterations = 300;
  double step = 0.05;        ///< m, step of the walk that finds a refused motion's last valid state
  double goal_radius = 0.375;///< m, goal region (1.5 x robot radius)
  int max_iterations = 3000; ///< RRT* iterations per query
  double max_seconds = 0.5;  ///< wall-time safety bound per query
  double z_min = 0.7, z_max = 1.9;  ///< m, flight band of the robot's centre
  std::uint64_t seed = 1;    ///< the planner's generators (with the query count)
};

/// Seeds OMPL's process-wide generator (once per process; later calls are ignored) and quiets
/// its logging.
void seedOmpl(std::uint64_t seed);

class PathPlanner {
 public:
  explicit PathPlanner(const PathConfig& cfg) : cfg_(cfg) {}
  /// A path from start to within goal_radius of goal (start and the reached end included),
  /// every segment valid; nullopt when none was found. `bounds` is the sampling box (W).
  std::optional<std::vector<Vec3>> plan(const MapView& view, const Vec3& start, const Vec3& goal,
                                        const Eigen::AlignedBox3d& bounds) const;
  /// Every segment of `path` valid in `view`.
  bool valid(const MapView& view, const std::vector<Vec3>& path) const;
  const PathConfig& config() const { return cfg_; }
  /// Paths found with the preferred clearance, and with the bare radius after it failed.
  std::size_t preferredPaths() const { return preferred_found_; }
  std::size_t fallbackPaths() const { return fallback_found_; }

 private:
  /// One RRT* query; `clearance`: the preferred radius outside the zones, 0 for none.
  std::optional<std::vector<Vec3>> search(const MapView& view, const Vec3& start, const Vec3& goal,
                                          const Eigen::AlignedBox3d& bounds, double clearance, int iterations) const;
  PathConfig cfg_;
  mutable std::size_t preferred_found_ = 0, fallback_found_ = 0;
  mutable std::uint64_t queries_ = 0;
};

double pathLength(const std::vector<Vec3>& path);

}  // namespace fa::explore
