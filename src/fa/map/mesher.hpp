#pragma once
// Surface mesh of an occupancy submap: marching cubes on the mean log-odds field.
//
// Frames and units: vertices are point_K (submap frame K) in metres.
#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>

#include "fa/map/occupancy_map.hpp"

namespace fa::map {

/// An indexed triangle mesh with per-vertex attributes; the attribute vectors are as long as
/// vertices_K.
struct Mesh {
  std::vector<Eigen::Vector3f> vertices_K;              ///< m, frame K
  std::vector<Eigen::Vector3i> triangles;               ///< vertex indices; counter-clockwise seen from free space
  std::vector<std::array<std::uint8_t, 3>> colours;     ///< RGB
  std::vector<std::uint32_t> segments;                  ///< segment id, kNoId where the voxel has none
};

/// Extracts the surface mean log-odds = map.config().occupied_threshold by marching cubes
/// over the finest voxel grid: samples at voxel centres, each read from the cell covering it
/// at whatever scale its block stores, so cubes across blocks of different scales are handled
/// alike. A cube contributes only when all 8 samples are observed. Every cube touching an
/// allocated block is polygonised exactly once; a vertex lies on a grid edge and is shared by
/// every triangle using that edge. Vertex colour and segment id come from the occupied end of
/// the vertex's edge. Triangles face free space (normal = (b - a) x (c - a) points out of the
/// occupied side).
Mesh extractMesh(const OccupancyMap& map);

/// The same surface, block by block: element i is the part of extractMesh(map) that block
/// blocks[i] (block coordinates) polygonises, with its own vertices (a vertex on an edge
/// shared with a neighbouring block appears in both parts); empty for a block that is not
/// allocated (e.g. pruned into free space). The union of the parts of every allocated block
/// holds the same triangles as extractMesh. A block's part reads the voxels of its 26
/// neighbours, so after an integration the parts of the changed blocks and of their
/// neighbours are the ones to re-extract (MapSnapshot::meshBlocks).
std::vector<Mesh> extractBlockMeshes(const OccupancyMap& map, const std::vector<Eigen::Vector3i>& blocks);

/// Writes the mesh as binary little-endian PLY, atomically: vertex x y z (float, metres,
/// frame K), red green blue (uchar), segment (uint); face vertex_indices (uchar count, int).
/// Throws fa::InputError naming the file when it cannot be written.
void writeMeshPly(const Mesh& mesh, const std::filesystem::path& file);

}  // namespace fa::map
