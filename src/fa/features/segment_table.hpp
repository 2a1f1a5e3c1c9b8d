#pragma once
// Step 5 of the pipeline, feature fusion: one mean vision-language feature per segment.
//
// Equation (1) of the paper, per segment k and frame t with N pixels of id k in K_t:
//     f_k <- (N_k f_k + sum_{u in K_t = k} F_t[u]) / (N_k + N),   N_k <- N_k + N
// F_t[u] comes from the encoder's coarse patch grid, by nearest cell (as the released code)
// or bilinearly. Either way the pixel sum is a weighted sum of patch features: the weights
// of segment k are a histogram of its pixels over the cells (nearest) or B_y^T M_k B_x
// (bilinear, models.md), so no D x H x W feature image is ever built. Means are kept
// unnormalised (normalised at query time), in fp16 or fp32. The table also keeps each
// segment's voxel count, centroid and bounding box, refreshed from the map while it grows.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <tsl/robin_map.h>

#include "fa/core/transform.hpp"
#include "fa/features/encoder.hpp"

namespace fa::map {
class OccupancyMap;
}

namespace fa::features {

struct FusionConfig {
  std::string sampling = "nearest";  ///< per-pixel feature: nearest patch cell, or bilinear
  std::string storage = "fp16";      ///< fp16 or fp32 mean features
  bool fuse = true;                  ///< false: keep each segment's first feature (the no-fusion ablation)
  int geometry_every = 10;           ///< frames between refreshes of voxel count, centroid and box from the map

  template <class V>
  void visit(V&& v) {
    v("sampling", sampling, "", "per-pixel feature from the patch grid: nearest (as the release) or bilinear");
    v("storage", storage, "", "mean feature storage: fp16 or fp32");
    v("fuse", fuse, "", "fuse features over frames (false = first feature only, the no-fusion ablation)");
    v("geometry_every", geometry_every, "frames", "refresh segment voxel counts, centroids and boxes every n frames");
  }
};

/// What the table knows about one segment.
struct SegmentInfo {
  std::uint32_t id = 0;
  double pixels = 0;             ///< N_k: pixels fused so far (bilinear weights sum to the same count)
  std::uint32_t voxels = 0;      ///< finest voxels of occupied map cells holding this id
  Vec3 centroid_K = Vec3::Zero();  ///< mean of those voxels' centres, submap frame
  Eigen::AlignedBox3d box_K;     ///< their bounds, submap frame (empty while voxels = 0)
  std::int32_t first_frame = -1, last_frame = -1;
};

struct FusionStats {
  int segments = 0;   ///< segments updated this frame
  int new_segments = 0;
};

class SegmentTable {
 public:
  /// dim = feature dimension (0: geometry only, no features).
  explicit SegmentTable(int dim = 0, const FusionConfig& cfg = {});

  int dim() const { return dim_; }
  const FusionConfig& config() const { return cfg_; }
  /// One past the largest id the table has held (1 when empty). Ids are allocated by the
  /// mapper (fa::SegmentIdAllocator), not here.
  std::uint32_t nextId() const { return next_id_; }

  /// Equation (1): fuses the patch features F of one frame into every segment of the id
  /// image K (CV_32SC1, 0 = none, unsigned bits). K and F must cover the same image (F's
  /// image size = K's size). With dim 0 (or empty F) only pixel counts are kept.
  FusionStats fuse(const cv::Mat& K, const PatchFeatures& F, int frame);

  /// Adds a segment without features or pixels (e.g. ids that come from ground truth);
  /// nothing when the id is already there.
  void insert(std::uint32_t id, int frame) {
    if (row(id) < 0) addSegment(id, frame);
  }

  /// Refreshes voxel count, centroid and box of every segment from the map's occupied cells.
  void updateGeometry(const map::OccupancyMap& map);

  std::size_t size() const { return info_.size(); }
  const std::vector<SegmentInfo>& segments() const { return info_; }
  /// Row of a segment id, -1 when absent.
  int row(std::uint32_t id) const;
  /// The mean feature of row r, L2-normalised (zeros for a segment without features).
  void feature(std::size_t r, float* out) const;
  /// The cosine of every row's mean feature with `unit_query` (dim() values, unit length) into
  /// out[0..size()), -1 for a row without features: the query's similarity (paper eq. 1) at
  /// the speed an operator's typing needs (fp16 read through a table, float sums; the
  /// reference, feature() row by row in double, is in the tests).
  void cosines(const float* unit_query, float* out) const;
  /// All mean features, L2-normalised, one row per segment (size() x dim()).
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> featureMatrix() const;

  /// Bytes held (infos, features, index).
  std::size_t memoryBytes() const;
  std::size_t featureBytes() const;

  /// One binary file (magic, version, checksum), written atomically; load throws
  /// fa::InputError naming the file for a truncated, foreign or corrupt file.
  void save(const std::filesystem::path& file) const;
  static SegmentTable load(const std::filesystem::path& file);

 private:
  std::size_t addSegment(std::uint32_t id, int frame);
  void readMean(std::size_t r, float* out) const;
  void writeMean(std::size_t r, const float* in);

  int dim_ = 0;
  FusionConfig cfg_;
  bool fp16_ = true, bilinear_ = false;
  std::uint32_t next_id_ = 1;
  std::vector<SegmentInfo> info_;
  std::vector<float> mean32_;          ///< size() x dim (fp32 storage)
  std::vector<Eigen::half> mean16_;    ///< size() x dim (fp16 storage)
  tsl::robin_map<std::uint32_t, std::uint32_t> row_of_;
  // Per-frame scratch, kept between frames.
  std::vector<std::int32_t> frame_slot_;     ///< row -> slot in this frame's histograms, -1 = none
  std::vector<std::uint32_t> slot_rows_;     ///< slot -> row
  std::vector<float> hist_;                  ///< slot x cells: pixel weight of each patch cell
  std::vector<float> sum_, mean_;            ///< dim
  std::vector<int> col_cell_, row_cell_;     ///< nearest (bilinear: first) cell of each pixel column / row
  std::vector<float> wx_, wy_;               ///< bilinear weight of that first cell
};

}  // namespace fa::features
