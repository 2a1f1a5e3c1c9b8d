#pragma once
// The binary mesh of GET /api/mesh, little-endian, every array 4-byte aligned so a browser
// maps it with typed arrays and copies nothing:
//
//   char[8]  "FAMESH01"
//   u32      snapshot version, u32 submap count
//   per submap:
//     u32 submap id, u32 vertex count n, u32 triangle count t, u32 reserved (0)
//     f32[16]  T_WK, column-major (point_W = T_WK point_K)
//     f32[3n]  vertices, point_K
//     u8[4n]   RGBA colours (A = 255)
//     u32[n]   segment id per vertex (0: none)
//     u32[3t]  triangle vertex indices, counter-clockwise seen from free space
#include <cstdint>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "fa/core/transform.hpp"
#include "fa/map/mesher.hpp"

namespace fa::serve {

struct SubmapMesh {
  std::size_t submap = 0;
  Transform T_WK = Transform::Identity();
  map::Mesh mesh;  ///< in K
};

std::string encodeMeshes(std::uint64_t version, const std::vector<const SubmapMesh*>& meshes);
/// The inverse (tests, tools); throws std::invalid_argument on a truncated or foreign buffer.
std::vector<SubmapMesh> decodeMeshes(const std::string& bytes, std::uint64_t* version = nullptr);

// The block updates of GET /api/mesh/blocks/{revision} (a viewer that holds the mesh at
// cache revision R asks for what changed after R; R = 0: everything), the same conventions:
//
//   char[8]  "FABLKS01"
//   u32      snapshot version, u32 flags (bit 0: full, drop every block held first)
//   u64      the revision the client holds after applying this
//   u32 S;   per submap (every one, their poses move): u32 id, f32[16] T_WK
//   u32 R;   per removed block: u32 submap, i32[3] block coordinates
//   u32 B;   per changed block: u32 submap, i32[3] block, u32 n, u32 t,
//            f32[3n] point_K, u8[4n] RGBA, u32[n] segment ids, u32[3t] triangles (block-local)
struct BlockUpdate {
  std::uint64_t version = 0, revision = 0;
  bool full = false;
  std::vector<std::pair<std::size_t, Transform>> poses;           ///< (submap, T_WK)
  std::vector<std::pair<std::size_t, Eigen::Vector3i>> removed;   ///< (submap, block)
  struct Block {
    std::size_t submap = 0;
    Eigen::Vector3i block = Eigen::Vector3i::Zero();
    map::Mesh mesh;  ///< in K
  };
  std::vector<Block> changed;
};
/// Encodes from pointers (the cache's parts are not copied).
std::string encodeBlockUpdate(std::uint64_t version, std::uint64_t revision, bool full,
                              const std::vector<std::pair<std::size_t, Transform>>& poses,
                              const std::vector<std::pair<std::size_t, Eigen::Vector3i>>& removed,
                              const std::vector<std::tuple<std::size_t, Eigen::Vector3i, const map::Mesh*>>& changed);
/// The inverse (tests, tools); throws std::invalid_argument on a truncated or foreign buffer.
BlockUpdate decodeBlockUpdate(const std::string& bytes);

}  // namespace fa::serve
