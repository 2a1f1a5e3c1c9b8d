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

}  // namespace fa::serve
