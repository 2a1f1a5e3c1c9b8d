#pragma once
// Exact distance from a point to a triangle mesh (the simulator's ground-truth geometry), for
// the exploration's clearance and the free-space ground truth: triangles binned into a uniform
// grid of cells, a query visits the cells within its search radius.
#include <cstdint>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "fa/core/transform.hpp"
#include "fa/core/voxel_key.hpp"

namespace fa::eval {

/// Distance from p to the triangle (a, b, c) (Ericson, Real-Time Collision Detection, 5.1.5).
double pointTriangleDistance(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c);

class MeshDistance {
 public:
  MeshDistance(const std::vector<Eigen::Vector3f>& vertices, const std::vector<Eigen::Vector3i>& triangles, double cell = 0.25);
  /// min(max_distance, distance from p to the mesh).
  double distance(const Vec3& p, double max_distance) const;

 private:
  std::vector<Vec3> v_;
  std::vector<Eigen::Vector3i> t_;
  double cell_;
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>, VoxelKeyHash> bins_;  // packVoxelKey of the cell
};

}  // namespace fa::eval
