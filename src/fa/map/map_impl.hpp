#pragma once
// Internal storage of OccupancyMap, shared by its implementation files (not public API).
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include <tsl/robin_map.h>

#include "fa/core/voxel_key.hpp"
#include "fa/map/depth_pyramid.hpp"
#include "fa/map/occupancy_map.hpp"

namespace fa::map {

/// One cell: mean log-odds in fixed point (1/kOccScale), sample count, observed flag. 4 bytes.
struct Cell {
  std::int16_t occ_q = 0;
  std::uint8_t weight = 0;
  std::uint8_t observed = 0;
};
inline constexpr float kOccScale = 2048.f;
inline float occOf(const Cell& c) { return c.occ_q / kOccScale; }
inline float fieldOf(const Cell& c) { return c.weight ? occOf(c) * c.weight : 0.f; }
inline constexpr float kNoMin = std::numeric_limits<float>::infinity();    // min over nothing observed
inline constexpr float kNoMax = -std::numeric_limits<float>::infinity();   // max over nothing observed

/// floor() and round() as integer conversions: the x86-64 baseline has no SSE4.1 rounding
/// instruction, so std::floor / std::lround are library calls, and they dominated the hot
/// loops (ray steps, per-cell projection).
inline int fastFloor(double x) {
  const int i = int(x);
  return i - (x < double(i));
}
inline int fastRound(double x) { return fastFloor(x + 0.5); }

/// Running-mean update of a cell with one log-odds sample (supereight2's field update).
inline void updateCell(Cell& c, float sample, int max_weight) {
  const float occ = (occOf(c) * c.weight + sample) / float(c.weight + 1);
  c.occ_q = static_cast<std::int16_t>(fastRound(occ * kOccScale));
  if (c.weight < max_weight) ++c.weight;
  c.observed = 1;
}

inline int cellsPerEdge(int scale) { return kBlockSize >> scale; }
inline int cellCount(int scale) { const int n = cellsPerEdge(scale); return n * n * n; }

struct Block {
  Eigen::Vector3i coord{0, 0, 0};  ///< block coordinates (map voxel index >> 3)
  std::int32_t parent = -1;        ///< node index
  std::int8_t scale = 0;           ///< current integration scale
  bool alive = false;
  std::vector<Cell> cells;         ///< (8 >> scale)^3 cells, x fastest
  /// Summaries at the coarser scales scale+1 .. 3, concatenated: the cell with the largest
  /// and the smallest field among observed children, observed iff all 8 children are.
  std::vector<Cell> pyr_max, pyr_min;
  /// Mean log-odds (fixed point, as Cell::occ_q) of the observed children at the same coarser
  /// scales, for coarse queries (a planner's coarse map); derived data, rebuilt on load.
  std::vector<std::int16_t> pyr_mean;
  /// Surface attributes at the current scale, allocated on the first surface update.
  std::vector<std::uint8_t> rgb;     ///< 3 per cell, BGR
  std::vector<std::uint32_t> ids;    ///< segment id per cell
  std::vector<std::uint8_t> votes;   ///< vote count of that id
  std::vector<std::uint8_t> colour_w;  ///< colour samples in the running mean (capped at max_weight)
  float min_field = kNoMin, max_field = kNoMax;
  bool observed = false;             ///< every cell observed

  std::size_t index(int x, int y, int z) const {
    const int n = cellsPerEdge(scale);
    return std::size_t(x + n * (y + n * z));
  }
};

struct Node {
  Eigen::Vector3i corner{0, 0, 0};  ///< map voxel index of the min corner
  std::int32_t size = 0;            ///< voxels per edge (>= 8)
  std::int32_t parent = -1;
  std::array<std::int32_t, 8> child{-1, -1, -1, -1, -1, -1, -1, -1};
  std::uint8_t child_is_block = 0;  ///< bit i: child[i] indexes a block
  bool alive = false;
  /// Node-level data, meaningful while the node has no children (coarse free space).
  Cell data;
  float min_field = kNoMin, max_field = kNoMax;
  bool observed = false;

  bool hasChildren() const {
    for (auto c : child)
      if (c >= 0) return true;
    return false;
  }
};

inline std::uint64_t blockKey(const Eigen::Vector3i& c) {
  return (std::uint64_t(std::uint32_t(c.x())) << 42) | (std::uint64_t(std::uint32_t(c.y())) << 21) |
         std::uint64_t(std::uint32_t(c.z()));
}

/// Block keys are hashed with every bit mixed (see voxel_key.hpp).
using BlockKeyHash = VoxelKeyHash;

struct OccupancyMap::Impl {
  MapConfig cfg;
  double v = 0.05;     ///< voxel size
  double inv_v = 20;   ///< 1 / voxel size
  bool linear_uncertainty = false;  ///< cfg.uncertainty_model == "linear", cached for the hot loop
  int half = 512;      ///< map_size / 2
  std::vector<Node> nodes;
  std::vector<Block> blocks;
  std::vector<std::int32_t> free_nodes, free_blocks;
  tsl::robin_map<std::uint64_t, std::int32_t, BlockKeyHash> block_of;  ///< block coord -> block index
  // Per-frame scratch, kept between frames.
  DepthPyramid pyramid;
  std::vector<std::int32_t> update_list, touched_nodes;
  std::vector<std::uint8_t> node_touched_flag;
  IntegrationStats stats;
  // What the last integration changed (OccupancyMap::lastChangedBlocks / lastChangedVoxels).
  std::vector<Eigen::Vector3i> changed_blocks;
  Eigen::AlignedBox3i changed_voxels;
  bool track_changes = false;  ///< also list the blocks next to coarse free space that changed
  std::vector<std::int32_t> changed_nodes;  ///< childless nodes updated at node level (track_changes)

  explicit Impl(const MapConfig& c);

  // Allocation.
  std::int32_t newNode(const Eigen::Vector3i& corner, int size, std::int32_t parent);
  std::int32_t newBlock(const Eigen::Vector3i& coord, std::int32_t parent, const Cell& init, int scale);
  void freeSubtree(std::int32_t node);  ///< frees every descendant of node (not the node)
  /// Child i of node n, created (inheriting n's node-level data when n was observed) if absent.
  std::int32_t childNode(std::int32_t n, int i);
  /// Turns child i of node n (a size-8 node or nothing) into a block, returns the block.
  std::int32_t childBlock(std::int32_t n, int i);

  // Coordinates.
  Eigen::Vector3i voxelIndex(const Vec3& p_K) const {
    return Eigen::Vector3i(fastFloor(p_K.x() * inv_v) + half, fastFloor(p_K.y() * inv_v) + half,
                           fastFloor(p_K.z() * inv_v) + half);
  }
  bool inside(const Eigen::Vector3i& i) const {
    const int n = 2 * half;
    return i.x() >= 0 && i.y() >= 0 && i.z() >= 0 && i.x() < n && i.y() < n && i.z() < n;
  }
  Vec3 voxelCorner(const Eigen::Vector3i& i) const { return (i.cast<double>() - Vec3::Constant(half)) * v; }
  const Block* findBlock(const Eigen::Vector3i& voxel) const {
    auto it = block_of.find(blockKey(Eigen::Vector3i(voxel.x() >> 3, voxel.y() >> 3, voxel.z() >> 3)));
    return it == block_of.end() ? nullptr : &blocks[it->second];
  }
  /// Deepest node containing the voxel (the root if nothing finer exists).
  std::int32_t deepestNode(const Eigen::Vector3i& voxel) const { return deepestNodeFrom(0, voxel); }
  /// The same, starting from node `start` (climbs until the voxel is inside, then descends):
  /// cheap for a sequence of nearby queries such as the steps of a ray.
  std::int32_t deepestNodeFrom(std::int32_t start, const Eigen::Vector3i& voxel) const;
  /// Cell data at (at least) `scale` for a voxel, or nullopt when unknown.
  std::optional<VoxelData> dataAt(const Eigen::Vector3i& voxel, int scale) const;

  // Summaries.
  void summariseBlock(Block& b);
  void summariseNode(Node& n);
  void setBlockScale(Block& b, int scale);
  void ensureAttributes(Block& b);

  // Sensor model pieces (equations of supereight2's multi-resolution occupancy, see integrator.cpp).
  float threeSigma(float depth, int scale) const;
  float tau(float depth, int scale) const;
};

}  // namespace fa::map
