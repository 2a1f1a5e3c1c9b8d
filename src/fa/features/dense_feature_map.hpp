#pragma once
// The dense baseline in the style of RayFronts: one running-mean feature per occupied voxel
// instead of one per segment. It exists to compare memory and accuracy with the segment
// table on the same frames (report.json "ablations.dense_baseline"); it is not used for
// mapping. Each sampled valid-depth pixel (every pixel_stride-th in u and v) is
// back-projected into the submap frame and, when that voxel is occupied in the occupancy map
// (RayFronts keeps features of occupied voxels only; this also keeps depth-noise outliers
// out), its feature (nearest patch cell) is averaged into the voxel:
// f_v <- (n_v f_v + F[u]) / (n_v + 1). Features live in fixed-size chunks, so the store grows
// without the doubling copies of one big vector.
#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <tsl/robin_map.h>

#include "fa/core/camera.hpp"
#include "fa/core/voxel_key.hpp"
#include "fa/features/encoder.hpp"
#include "fa/map/occupancy_map.hpp"

namespace fa::features {

struct DenseFeatureConfig {
  int pixel_stride = 4;   ///< px, fuse every n-th pixel in u and v
  bool fp16 = true;       ///< store features as fp16 (as the segment table's default)
};

class DenseFeatureMap {
 public:
  DenseFeatureMap(int dim, double voxel_size, const DenseFeatureConfig& cfg = {});
  /// Fuses one frame (depth CV_32FC1 metres, registered to the features' image).
  void fuse(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_KC, const PatchFeatures& F,
            const map::OccupancyMap& map);
  std::size_t size() const { return count_.size(); }
  /// Row of the voxel holding point_K, else of the nearest voxel centre among its 26
  /// neighbours that have a feature; -1 when none has.
  int rowNear(const Vec3& point_K) const;
  /// Voxel centres (submap frame) and their normalised features, one row per voxel.
  std::vector<Eigen::Vector3d> centres() const;
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> featureMatrix() const;
  std::size_t memoryBytes() const;

 private:
  int dim_;
  double v_;
  DenseFeatureConfig cfg_;
  tsl::robin_map<std::uint64_t, std::uint32_t, VoxelKeyHash> row_of_;
  std::vector<std::uint64_t> keys_;
  std::vector<std::uint32_t> count_;
  static constexpr std::size_t kChunk = 4096;  ///< voxels per feature chunk
  float* mean32(std::size_t row) const;
  Eigen::half* mean16(std::size_t row) const;
  std::vector<std::unique_ptr<float[]>> chunks32_;
  std::vector<std::unique_ptr<Eigen::half[]>> chunks16_;
};

}  // namespace fa::features
