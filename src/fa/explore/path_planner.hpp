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
// One replanning's searches share their start and their map: PathPlanner::Session keeps the
// tree of a search that did not reach its goal and grows it on for the next goal (every tree
// node is a valid motion from the start whatever the goal), with a share of the iterations
// (PathConfig::reuse_share). A replanning's goals mostly lie beyond gaps the robot cannot
// pass, and each search used to spend its whole budget re-growing the same tree to find that
// out (the README's path-search trace).
//
// Determinism: OMPL's generators used here (the state sampler, the planner's, the simplifier's)
// are seeded from PathConfig::seed and the number of queries so far, not from OMPL's
// process-wide sequence; the search is bounded by an iteration count (wall time only as a
// safety bound): the same seed gives the same paths.
#include <cstdint>
#include <memory>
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
  /// Session only: a goal after the first on a kept tree grows it by this share of the
  /// iterations (at least 1); 1: as many as a fresh search.
  double reuse_share = 0.25;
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
  /// Searches from one start in one view (a replanning's candidates), answered like plan() but
  /// growing one tree per clearance: the tree of a search that failed is kept for the next
  /// goal, which adds reuse_share of the iterations to it; a search that succeeds drops its
  /// tree (its goal motions belong to that goal). `view` must outlive the session.
  class Session {
   public:
    Session(Session&&) noexcept;
    ~Session();
    std::optional<std::vector<Vec3>> plan(const Vec3& goal);
    /// Goals answered on a kept tree (not the first of their tree).
    std::size_t reused() const { return reused_; }

   private:
    friend class PathPlanner;
    struct Tree;
    Session(const PathPlanner& planner, const MapView& view, const Vec3& start, const Eigen::AlignedBox3d& bounds);
    std::optional<std::vector<Vec3>> search(const Vec3& goal, double clearance, int iterations);
    const PathPlanner* planner_;
    const MapView* view_;
    Vec3 start_;
    Eigen::AlignedBox3d bounds_;
    std::unique_ptr<Tree> trees_[2];  ///< [0] the bare radius, [1] the preferred clearance
    std::size_t reused_ = 0;
  };
  Session session(const MapView& view, const Vec3& start, const Eigen::AlignedBox3d& bounds) const {
    return Session(*this, view, start, bounds);
  }
  /// Every segment of `path` valid in `view`.
  bool valid(const MapView& view, const std::vector<Vec3>& path) const;
  const PathConfig& config() const { return cfg_; }
  /// Paths found with the preferred clearance, and with the bare radius after it failed.
  std::size_t preferredPaths() const { return preferred_found_; }
  std::size_t fallbackPaths() const { return fallback_found_; }
  /// Counts over every query so far: goals joined straight, RRT* searches (one per clearance
  /// tried), searches that found a path, and searches on a session's kept tree.
  struct Counts {
    std::size_t straight = 0, searched = 0, found = 0, on_kept_tree = 0;
  };
  const Counts& counts() const { return counts_; }

 private:
  /// plan()'s policy (the preferred clearance first where the goal has room, then the bare
  /// radius) over `search(clearance, iterations)`: a fresh search, or a session's.
  template <class Search>
  std::optional<std::vector<Vec3>> planWith(const MapView& view, const Vec3& start, const Vec3& goal, Search&& search) const;
  /// One RRT* query; `clearance`: the preferred radius outside the zones, 0 for none.
  std::optional<std::vector<Vec3>> search(const MapView& view, const Vec3& start, const Vec3& goal,
                                          const Eigen::AlignedBox3d& bounds, double clearance, int iterations) const;
  PathConfig cfg_;
  mutable std::size_t preferred_found_ = 0, fallback_found_ = 0;
  mutable Counts counts_;
  mutable std::uint64_t queries_ = 0;
};

double pathLength(const std::vector<Vec3>& path);
/// Every segment of `path` free at `radius` in `view` (MapView::freeSegment; a single point:
/// its sphere; an empty path is not valid).
bool validPath(const MapView& view, const std::vector<Vec3>& path, double radius);

}  // namespace fa::explore
