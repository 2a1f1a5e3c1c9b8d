#include "fa/pipeline/map_snapshot.hpp"

#include <tsl/robin_set.h>

#include "fa/core/voxel_key.hpp"

namespace fa::pipeline {

std::vector<Eigen::Vector3i> MapSnapshot::meshBlocks(std::size_t submap_id) const {
  std::vector<Eigen::Vector3i> out;
  const auto it = changes.blocks.find(submap_id);
  if (it == changes.blocks.end()) return out;
  tsl::robin_set<std::uint64_t, VoxelKeyHash> seen;
  for (const Eigen::Vector3i& b : it->second)
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const Eigen::Vector3i n = b + Eigen::Vector3i(dx, dy, dz);
          if (seen.insert(packVoxelKey(n)).second) out.push_back(n);
        }
  return out;
}

}  // namespace fa::pipeline
