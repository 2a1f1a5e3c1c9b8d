#pragma once
// A multi-resolution occupancy octree for one submap, with a colour and a 32-bit segment id
// in occupied voxels (supereight2's multi-resolution occupancy fusion, re-designed).
//
// Frames: K is the submap frame (the anchoring keyframe); every point argument is point_K
// in metres, camera poses are T_KC. The root octant spans [-map_size/2, map_size/2)^3
// voxels around K's origin; points outside are ignored by integration and unknown to queries.
//
// Storage: a pointer-free octree (index pools) whose leaves are 8^3-voxel blocks, plus a hash
// from block coordinate to block (O(1) lookup, no walk from the root). Nodes without
// children hold node-level data: free space is carved at coarse scale without allocating
// blocks. A block stores its cells at its current integration scale s (cell edge 2^s voxels,
// (8 >> s)^3 cells) and min / max summaries of occupancy x weight at every coarser scale.
// Field: per cell the mean log-odds `occupancy` of the last `weight` samples (weight capped
// at max_weight); occupancy x weight is the quantity pruning and min / max summaries use.
//
// Thread safety: const queries may run concurrently; integrate(), load and mutation are
// exclusive (one writer, no readers meanwhile).
//
// Copies share their data (copy-on-write): a copy is O(1), and the first integrate() into a
// map whose data is shared copies it first. A copy handed to other threads (a snapshot,
// fa/pipeline/map_snapshot.hpp) therefore stays exactly as it was while the original keeps
// integrating; the copy's cost is paid once, by the writer, at its next integration.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/segment_id.hpp"
#include "fa/map/map_config.hpp"

namespace fa::map {

inline constexpr int kBlockSize = 8;        ///< voxels per block edge
inline constexpr int kBlockMaxScale = 3;    ///< 8 >> 3 = 1 cell per block
inline constexpr std::uint32_t kNoId = kNoSegment;            ///< observed, but no segment id (fa/core/segment_id.hpp)
inline constexpr std::uint32_t kNotMapped = kUnmappedSegment;  ///< unknown / outside

enum class Occupancy : std::uint8_t { Unknown, Free, Occupied };

/// What one cell (or a childless node) holds.
struct VoxelData {
  float occupancy = 0;       ///< mean log-odds; above the block's scale, of the child with the largest field
  float mean_occupancy = 0;  ///< mean log-odds; above the block's scale, the mean over observed children
  std::uint8_t weight = 0;   ///< number of samples in the mean (capped)
  bool observed = false;
  std::uint32_t segment = kNoId;
  std::uint8_t r = 0, g = 0, b = 0;
  int scale = 0;             ///< cell edge = 2^scale voxels (node-level data: the node's scale)
  float field() const { return occupancy * weight; }
};

/// One frame to integrate. Depth is CV_32FC1 metres (0 = invalid). Colour (CV_8UC3 BGR) and
/// segment ids (CV_32SC1 or CV_32UC1-as-32S, 0 = no id) are optional and may have their
/// own cameras (same centre and orientation as the depth camera, e.g. another resolution).
struct IntegrationInput {
  const cv::Mat* depth = nullptr;
  PinholeCamera depth_camera;
  const cv::Mat* colour = nullptr;
  PinholeCamera colour_camera;
  const cv::Mat* segments = nullptr;
  PinholeCamera segment_camera;
  Transform T_KC = Transform::Identity();

  /// Throws std::invalid_argument (prefixed with `who`) unless depth is CV_32FC1, colour
  /// CV_8UC3 and ids CV_32SC1, each of its camera's size.
  void validate(const char* who) const;

  /// Depth with colour and segment ids registered to it (one camera for all three); nullptr
  /// for what a frame does not have.
  static IntegrationInput registered(const cv::Mat& depth, const cv::Mat* colour, const cv::Mat* segments,
                                     const PinholeCamera& cam, const Transform& T_KC) {
    IntegrationInput in;
    in.depth = &depth;
    in.depth_camera = in.colour_camera = in.segment_camera = cam;
    in.colour = colour;
    in.segments = segments;
    in.T_KC = T_KC;
    return in;
  }
};

/// Per-frame timings and counts of integrate().
struct IntegrationStats {
  double pyramid_ms = 0, carve_ms = 0, update_ms = 0, propagate_ms = 0, total_ms = 0;
  std::size_t blocks_updated = 0, blocks_allocated = 0, nodes_freed_coarse = 0, nodes_pruned = 0;
};

/// Read-only view of a block for meshing and export.
struct BlockView {
  Eigen::Vector3i coord;  ///< block coordinates: voxel index / 8
  int scale = 0;          ///< current integration scale
  int cells_per_edge = 8; ///< 8 >> scale
  /// Cell (x, y, z) at the current scale, 0 <= x, y, z < cells_per_edge.
  std::function<VoxelData(int, int, int)> cell;
};

struct RenderOutput {
  cv::Mat depth;    ///< CV_32FC1 metres along the optical axis, 0 = no surface
  cv::Mat normals;  ///< CV_32FC3 unit normals in C (towards the camera), 0 where no surface
  cv::Mat colour;   ///< CV_8UC3 BGR
  cv::Mat segments; ///< CV_32SC1 ids (as unsigned bits), kNotMapped where no surface
};

class OccupancyMap {
 public:
  explicit OccupancyMap(const MapConfig& cfg = {});
  ~OccupancyMap();
  OccupancyMap(OccupancyMap&&) noexcept;
  OccupancyMap& operator=(OccupancyMap&&) noexcept;
  /// Shares the data (copy-on-write, see the top of this file).
  OccupancyMap(const OccupancyMap&);
  OccupancyMap& operator=(const OccupancyMap&);

  const MapConfig& config() const;
  double voxelSize() const;

  /// Integrates one depth frame (and optional colour and ids) seen from T_KC: volume carving
  /// against a min/max depth pyramid, then the inverse sensor model per cell of every block
  /// the surface crosses, then propagation and pruning. Reuses its buffers across frames.
  IntegrationStats integrate(const IntegrationInput& in);

  /// While trackChanges() is on: the blocks the last integrate() changed (updated, carved
  /// free, pruned into free space, or next to coarse free space it changed, whose voxels
  /// their mesh parts sample), as block coordinates (voxel index / 8), each once; and the box
  /// of voxel indices (map grid, [min, max)) of every node it touched, coarse free space
  /// included. Empty while off and before the first integration. A mesh is re-extracted per
  /// changed block (extractBlockMeshes); a planner re-examines the box.
  const std::vector<Eigen::Vector3i>& lastChangedBlocks() const;
  Eigen::AlignedBox3i lastChangedVoxels() const;
  /// Whether this map's data is shared with a copy (the next integrate() copies it first).
  bool shared() const;
  /// Record what each integration changes (lastChangedBlocks); costs a little per frame, off
  /// by default.
  void trackChanges(bool on);

  // ---- queries ---------------------------------------------------------------------
  /// State of the point at the given scale (0 = finest): Unknown if never observed.
  Occupancy state(const Vec3& point_K, int scale = 0) const;
  /// The data covering point_K at the finest stored scale not finer than `scale`.
  std::optional<VoxelData> data(const Vec3& point_K, int scale = 0) const;
  /// Trilinear interpolation of the mean log-odds at point_K (finest scale); nullopt when
  /// a neighbour is unobserved.
  std::optional<float> interpOccupancy(const Vec3& point_K) const;
  /// Central-difference gradient of the interpolated occupancy (per metre).
  std::optional<Vec3> gradient(const Vec3& point_K) const;
  /// Largest mean log-odds over the axis-aligned box; +infinity if any part is unknown.
  /// This is the collision check: free iff the result is below free_threshold.
  float maxOccupancy(const Eigen::AlignedBox3d& box_K) const;
  /// Segment id at point_K: the id of the voxel if it is occupied, kNoId if observed and
  /// not occupied or without id, kNotMapped if unknown.
  std::uint32_t segmentAt(const Vec3& point_K) const;

  /// The id lookup used by tracking (the release's "render map segments"): back-projects
  /// every valid depth pixel, reads the id of the voxel it lands in. `ids` becomes CV_32SC1
  /// (unsigned bits): voxel id, kNoId for observed voxels without id, kNotMapped otherwise.
  void lookupSegments(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_KC, cv::Mat& ids) const;
  /// Ray-casts the map from T_KC: the first crossing of occupancy 0 along each pixel ray.
  /// Marches no ray: the first layer of occupied cells is rasterised into a depth buffer and
  /// each pixel's crossing is found in closed form (see render.cpp); the result agrees with
  /// renderReference() (the tests allow 1 pixel in 10,000 to differ: rays that graze a cell
  /// edge, where the two may round to different cells).
  void render(const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out) const;
  /// The same ray cast with every ray marched from the near to the far plane: the slow,
  /// obviously correct reference of render(), for tests and benchmarks.
  void renderReference(const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out) const;

  // ---- structure ------------------------------------------------------------------
  std::size_t blockCount() const;
  std::size_t nodeCount() const;
  /// Bytes held by the map (pools, blocks with their cells and attributes, the hash).
  std::size_t memoryBytes() const;
  void forEachBlock(const std::function<void(const BlockView&)>& f) const;
  /// The box (K, m) of everything the map knows: every block and every coarse node holding
  /// data. Outside it every query at a scale up to a block is Unknown. Empty for an empty map.
  Eigen::AlignedBox3d knownBoundsK() const;
  /// Every occupied cell (observed, mean log-odds above occupied_threshold) of every block:
  /// its min corner in K (m), its edge (m) and its data. Reads the cells in place (no
  /// per-cell std::function), for segment statistics and evaluation.
  void forEachOccupiedCell(const std::function<void(const Vec3& lo_K, double edge, const VoxelData&)>& f) const;
  /// Octree invariants (child min >= parent min, child max <= parent max, observed iff all
  /// children observed, blocks are leaves with a parent, hash consistent with the tree).
  /// Returns the violations found, empty when the map is consistent.
  std::vector<std::string> checkInvariants() const;

  // ---- persistence ----------------------------------------------------------------
  /// Writes the map to one binary file (versioned header, checksum), atomically.
  void save(const std::filesystem::path& file) const;
  /// Reads a file written by save(); throws fa::InputError naming the file for a truncated,
  /// foreign, corrupt or newer-version file.
  static OccupancyMap load(const std::filesystem::path& file);

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;  // shared with copies until the next integrate() (copy-on-write)
};

}  // namespace fa::map
