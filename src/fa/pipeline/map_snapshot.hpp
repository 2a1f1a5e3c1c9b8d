#pragma once
// What the per-frame mapper publishes for reader threads (queries, meshing, rendering, a
// planner, a live viewer): an immutable, versioned copy of the map. A reader takes the latest
// (SemanticMapper::latest()) and may keep it as long as it likes; the mapper never changes a
// published snapshot and never waits for a reader. Unchanged submaps are shared between
// consecutive snapshots (fa/submap/submap_manager.hpp, snapshot()).
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "fa/core/transform.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::pipeline {

struct MapSnapshot {
  std::uint64_t version = 0;      ///< 1, 2, ... in publication order
  std::size_t frames = 0;         ///< frames the mapper had placed when it published
  std::size_t frames_late = 0;    ///< of them, dropped for lack of time (MapBuildResult::frames_late)
  double timestamp = 0;           ///< of the newest frame placed
  std::optional<Transform> T_WC;  ///< the newest camera pose (nullopt: none yet, or tracking lost)
  Vec3 up_W = Vec3::UnitZ();      ///< world up in W (from the camera poses so far; a viewer stands the map on it)
  /// The map: every submap at its current pose, with its segment table. Query it with
  /// fa::query::searchSubmaps, mesh it with mesh(), render it with render() (from any
  /// number of threads at once).
  std::shared_ptr<const submap::SubmapManager> submaps;
  /// What changed since version - 1: submaps added, changed, moved, and per changed submap
  /// the blocks its integrations changed.
  submap::SubmapChanges changes;

  /// The blocks of submap `submap_id` whose mesh part (fa::map::extractBlockMeshes) may have
  /// changed since the previous snapshot: the changed blocks and their 26 neighbours, each once.
  std::vector<Eigen::Vector3i> meshBlocks(std::size_t submap_id) const;
};

}  // namespace fa::pipeline
