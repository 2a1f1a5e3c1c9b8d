#pragma once
// Beyond the reference: moving a path away from what the map does not hold free, where there
// is room. With the SLAM in the loop a path is first sought with a preferred clearance
// (PathConfig::preferred_radius), but one gap on the way without room for it (a 0.78 m door)
// sends the whole search back to the bare radius, and a shortest path then grazes every
// corner and wall on the way at that radius: a few centimetres of drift in the estimate are
// then a contact (the SLAM bench's collision: 0.212 m from the true mesh, robot radius
// 0.25 m, after 9 cm of drift). So the first `reach` metres of the path the robot is about to
// fly (a replanning comes every second, 1.5 m on at most) are resampled every `spacing`, each interior point
// climbs the clearance field (distance to the nearest cell that is not free) by horizontal
// steps of `step` up to `shift` from where it was (never up or down), until it reaches `target`; then the points are joined again by
// the longest chords that keep the clearance the points reached (the MAV rests at every
// vertex, so few vertices matter). A door's two jambs push its points to the middle. The
// result is kept only when it is a valid path at the bare radius (the real capsule checks,
// MapView::freeSegment) whose least clearance, sampled along it, is no lower than the
// original's; otherwise the original is returned. The start and the path's end stay where they were.
//
// The clearance field: the check-scale cells (MapView::setCheckScale) that are not free,
// within reach of the path, in a k-d tree (nanoflann, Debian). clearance(p) = distance from p
// to the nearest such cell's centre less half a cell's diagonal, the largest r for which
// freeSphere(p, r) holds (the same cells freeCapsule reads; the tests hold it to that).
#include <cstddef>
#include <memory>
#include <vector>

#include "fa/explore/map_view.hpp"

namespace fa::explore {

struct ClearanceConfig {
  double radius = 0.25;   ///< m, the robot's radius (the result must be valid at it)
  double target = 0.45;   ///< m, clearance sought (the preferred radius); points that have it stay
  double shift = 0.15;    ///< m, most a point moves from where it was (0: off)
  double reach = 2.0;     ///< m, length of the path's beginning that is refined
  double spacing = 0.1;   ///< m, resampling of that beginning
  double step = 0.05;     ///< m, step of a point's climb
  int passes = 4;         ///< climbs over all points
};

class PathClearer {
 public:
  explicit PathClearer(const ClearanceConfig& cfg);
  ~PathClearer();
  PathClearer(PathClearer&&) noexcept;
  /// `path` with its first `reach` metres moved away from what `view` does not hold free (see
  /// above), or `path` itself when that would not help or not be valid.
  std::vector<Vec3> refine(const MapView& view, const std::vector<Vec3>& path);
  /// After refine() (or gather()): the clearance at p, capped at cfg.target + cfg.step.
  double clearance(const Vec3& p) const;
  /// Collects the cells that are not free within reach of `polyline` (refine's first step).
  void gather(const MapView& view, const std::vector<Vec3>& polyline);
  const ClearanceConfig& config() const { return cfg_; }
  /// Paths refined (changed); returned as they were: nothing to gain (the target held), the
  /// refined one not clearer, or not valid.
  struct Counts {
    std::size_t refined = 0, unchanged = 0, not_clearer = 0, invalid = 0;
  };
  const Counts& counts() const { return counts_; }

 private:
  struct Index;
  ClearanceConfig cfg_;
  std::unique_ptr<Index> index_;
  double half_diagonal_ = 0;
  Counts counts_;
};

}  // namespace fa::explore
