#pragma once
// Frontiers (reference-notes.md, "Exploration"): a frontier is a free cell with at least one
// unknown face neighbour. Cells are map cells of edge frontier_cell (a power-of-two number of
// voxels: the map's max-pooled summary at that scale, cellState()). Kept incrementally and per
// submap (local frontiers, in the submap's grid): an update re-examines only the box of every
// octree node the integrations since the last update touched (coarse free space included),
// enlarged by frontier_margin; no full-map scan. Global frontiers are the local ones that no
// other overlapping submap knows (free or occupied there), recomputed when a loop closure
// moved submaps, else only for the submaps that changed.
#include <cstddef>
#include <cstdint>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include <Eigen/Geometry>

#include "fa/explore/map_view.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::explore {

struct FrontierCell {
  Vec3 centre_W = Vec3::Zero();
  std::size_t submap = 0;
  Eigen::Vector3i cell = Eigen::Vector3i::Zero();  ///< index in the submap's cell grid
};

struct FrontierStats {
  double ms = 0;              ///< wall time of the update
  std::size_t cells_examined = 0;
  std::size_t local = 0;      ///< local frontier cells after the update (all submaps)
};

/// The local frontier cells of one map in `box_K` (cell indices, [min, max]) by a brute-force
/// test of every cell: the reference of FrontierMap's incremental update.
std::vector<Eigen::Vector3i> scanFrontiers(const map::OccupancyMap& m, double cell, const Eigen::AlignedBox3i& cells);

class FrontierMap {
 public:
  /// `cell` must be the voxel size times a power of two (at most 8 voxels: a block).
  FrontierMap(double voxel_size, double cell, double margin);

  /// Folds the snapshot's changes (since the previous update) in: the changed region of every
  /// changed submap re-examined; submaps moved by a loop closure (`moved`) get their global
  /// frontiers recomputed.
  /// `reach_W` bounds what the integrations could change (the sensor's range around the
  /// camera positions since the last update): the changed nodes' box is clipped to it (a
  /// node touched at coarse scale may span far more than the frames saw). Empty = no clip.
  FrontierStats update(const submap::SubmapManager& submaps, const submap::SubmapChanges& changes,
                       const Eigen::AlignedBox3d& reach_W = Eigen::AlignedBox3d());
  /// Marks everything of every submap as needing examination (a map loaded, or a rebuild).
  void clear();

  /// Local frontiers not known in any other submap, in W. With `trusted_from` > 0 (after a
  /// tracking loss the SLAM did not relocalise from: MapView::trustFreeFrom) only the submaps
  /// anchored at that keyframe or later count, for the frontiers and for what is known.
  std::vector<FrontierCell> global(const submap::SubmapManager& submaps, std::uint64_t trusted_from = 0) const;
  std::size_t localCount() const;
  /// Local frontier cells of one submap (cell indices), sorted.
  std::vector<Eigen::Vector3i> local(std::size_t submap) const;
  /// The box (W) of everything integrated so far: the planner's sampling space.
  const Eigen::AlignedBox3d& observedBounds() const { return bounds_W_; }
  double cellSize() const { return cell_; }
  int scale() const { return scale_; }

 private:
  std::size_t examine(const map::OccupancyMap& m, std::size_t submap, const Eigen::AlignedBox3i& cells);
  double voxel_, cell_, margin_;
  int scale_ = 2;
  std::unordered_map<std::size_t, std::unordered_set<std::uint64_t>> local_;  // submap -> packed cell keys
  Eigen::AlignedBox3d bounds_W_;
  std::vector<std::uint8_t> grid_;  // examination scratch, kept across updates
};

/// Connected groups (26-neighbourhood in W at the cell size) of frontier cells, largest first.
struct FrontierCluster {
  std::vector<std::size_t> members;  ///< indices into the frontier list
  Vec3 centroid_W = Vec3::Zero();
};
std::vector<FrontierCluster> clusterFrontiers(const std::vector<FrontierCell>& cells, double cell, std::size_t min_size = 1);

}  // namespace fa::explore
