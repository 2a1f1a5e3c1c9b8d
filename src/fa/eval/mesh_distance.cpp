#include "fa/eval/mesh_distance.hpp"

#include <algorithm>
#include <cmath>

namespace fa::eval {

double pointTriangleDistance(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  // Closest point by Voronoi regions of the triangle.
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return (p - a).norm();
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return (p - b).norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + ab * (d1 / (d1 - d3)))).norm();
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return (p - c).norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + ac * (d2 / (d2 - d6)))).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return (p - (b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))))).norm();
  const double denom = 1 / (va + vb + vc);
  return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
}

MeshDistance::MeshDistance(const std::vector<Eigen::Vector3f>& vertices, const std::vector<Eigen::Vector3i>& triangles, double cell)
    : t_(triangles), cell_(cell) {
  v_.reserve(vertices.size());
  for (const auto& p : vertices) v_.push_back(p.cast<double>());
  for (std::uint32_t i = 0; i < t_.size(); ++i) {
    Eigen::AlignedBox3d box;
    for (int k = 0; k < 3; ++k) box.extend(v_[std::size_t(t_[i][k])]);
    const Eigen::Vector3i lo = (box.min() / cell_).array().floor().cast<int>(), hi = (box.max() / cell_).array().floor().cast<int>();
    for (int z = lo.z(); z <= hi.z(); ++z)
      for (int y = lo.y(); y <= hi.y(); ++y)
        for (int x = lo.x(); x <= hi.x(); ++x) bins_[packVoxelKey({x, y, z})].push_back(i);
  }
}

double MeshDistance::distance(const Vec3& p, double max_distance) const {
  double best = max_distance;
  const Eigen::Vector3i lo = ((p.array() - max_distance) / cell_).floor().cast<int>(), hi = ((p.array() + max_distance) / cell_).floor().cast<int>();
  for (int z = lo.z(); z <= hi.z(); ++z)
    for (int y = lo.y(); y <= hi.y(); ++y)
      for (int x = lo.x(); x <= hi.x(); ++x) {
        const auto it = bins_.find(packVoxelKey({x, y, z}));
        if (it == bins_.end()) continue;
        for (auto i : it->second) {
          const auto& t = t_[i];
          best = std::min(best, pointTriangleDistance(p, v_[std::size_t(t[0])], v_[std::size_t(t[1])], v_[std::size_t(t[2])]));
        }
      }
  return best;
}

}  // namespace fa::eval
