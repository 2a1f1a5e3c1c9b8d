#include "fa/features/dense_feature_map.hpp"

#include <algorithm>
#include <cmath>

namespace fa::features {

DenseFeatureMap::DenseFeatureMap(int dim, double voxel_size, const DenseFeatureConfig& cfg)
    : dim_(dim), v_(voxel_size), cfg_(cfg) {}

float* DenseFeatureMap::mean32(std::size_t row) const { return chunks32_[row / kChunk].get() + (row % kChunk) * std::size_t(dim_); }
Eigen::half* DenseFeatureMap::mean16(std::size_t row) const { return chunks16_[row / kChunk].get() + (row % kChunk) * std::size_t(dim_); }

void DenseFeatureMap::fuse(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_KC, const PatchFeatures& F,
                           const map::OccupancyMap& map) {
  if (F.empty() || dim_ == 0) return;
  const double near = map.config().near_plane, far = map.config().far_plane;
  const int stride = std::max(1, cfg_.pixel_stride);
  for (int v = stride / 2; v < depth.rows; v += stride) {
    const float* d = depth.ptr<float>(v);
    const int r = int(std::int64_t(v) * F.rows / depth.rows);
    for (int u = stride / 2; u < depth.cols; u += stride) {
      const double z = d[u];
      if (!(z >= near && z <= far)) continue;
      const Vec3 p = T_KC * cam.backProject(u, v, z);
      if (map.state(p) != map::Occupancy::Occupied) continue;
      const auto key = packVoxelKey(Eigen::Vector3i(int(std::floor(p.x() / v_)), int(std::floor(p.y() / v_)), int(std::floor(p.z() / v_))));
      auto [it, inserted] = row_of_.try_emplace(key, std::uint32_t(count_.size()));
      const std::size_t row = it->second;
      if (inserted) {
        keys_.push_back(key);
        count_.push_back(0);
        if (row % kChunk == 0) {
          const std::size_t n = kChunk * std::size_t(dim_);
          if (cfg_.fp16) chunks16_.emplace_back(new Eigen::half[n]);
          else chunks32_.emplace_back(new float[n]);
        }
        if (cfg_.fp16) std::fill_n(mean16(row), dim_, Eigen::half(0.f));
        else std::fill_n(mean32(row), dim_, 0.f);
      }
      const float* f = F.cell(r, int(std::int64_t(u) * F.cols / depth.cols));
      const float n = float(count_[row]);
      if (cfg_.fp16) {
        Eigen::half* m = mean16(row);
        for (int i = 0; i < dim_; ++i) m[i] = Eigen::half((n * float(m[i]) + f[i]) / (n + 1));
      } else {
        float* m = mean32(row);
        for (int i = 0; i < dim_; ++i) m[i] = (n * m[i] + f[i]) / (n + 1);
      }
      ++count_[row];
    }
  }
}

int DenseFeatureMap::rowNear(const Vec3& p) const {
  const Eigen::Vector3i c(int(std::floor(p.x() / v_)), int(std::floor(p.y() / v_)), int(std::floor(p.z() / v_)));
  if (const auto it = row_of_.find(packVoxelKey(c)); it != row_of_.end()) return int(it->second);
  int best = -1;
  double best_d = 1e300;
  for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const auto it = row_of_.find(packVoxelKey(c + Eigen::Vector3i(dx, dy, dz)));
        if (it == row_of_.end()) continue;
        const double d = ((Eigen::Vector3d(c.x() + dx, c.y() + dy, c.z() + dz) + Eigen::Vector3d::Constant(0.5)) * v_ - p).squaredNorm();
        if (d < best_d) best_d = d, best = int(it->second);
      }
  return best;
}

std::vector<Eigen::Vector3d> DenseFeatureMap::centres() const {
  std::vector<Eigen::Vector3d> out;
  out.reserve(keys_.size());
  for (auto k : keys_) out.push_back((unpackVoxelKey(k).cast<double>() + Eigen::Vector3d::Constant(0.5)) * v_);
  return out;
}

Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> DenseFeatureMap::featureMatrix() const {
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> M(Eigen::Index(count_.size()), dim_);
  for (std::size_t r = 0; r < count_.size(); ++r) {
    for (int i = 0; i < dim_; ++i) M(Eigen::Index(r), i) = cfg_.fp16 ? float(mean16(r)[i]) : mean32(r)[i];
    const float n = M.row(Eigen::Index(r)).norm();
    if (n > 0) M.row(Eigen::Index(r)) /= n;
  }
  return M;
}

std::size_t DenseFeatureMap::memoryBytes() const {
  return (chunks16_.size() * sizeof(Eigen::half) + chunks32_.size() * sizeof(float)) * kChunk * std::size_t(dim_) +
         keys_.capacity() * sizeof(std::uint64_t) + count_.capacity() * sizeof(std::uint32_t) +
         row_of_.bucket_count() * (sizeof(std::uint64_t) + sizeof(std::uint32_t) + 8);
}

}  // namespace fa::features
