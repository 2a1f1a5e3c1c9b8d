#pragma once
// OctoMap (octomap::OcTree) as a peer for integration benchmarks, behind a small interface so
// that no OctoMap header leaks into the rest of the code base.
//
// Frames: W is the world (map) frame of the tree; clouds are built from a depth image seen
// from T_WC and stored as point_W, with the sensor origin in W. Units: metres, bytes.
#include <cstddef>
#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/transform.hpp"

namespace fa::eval {

/// One depth frame as OctoMap consumes it: the back-projected points in W and the sensor
/// origin in W. Built once per frame and shared by every OctoMap tree; the buffers are reused.
class OctomapScan {
 public:
  OctomapScan();
  ~OctomapScan();
  OctomapScan(OctomapScan&&) noexcept;
  OctomapScan& operator=(OctomapScan&&) noexcept;

  /// Back-projects every pixel of `depth` (CV_32FC1 metres along the optical axis, 0 =
  /// invalid) with depth >= min_depth_m to point_W = T_WC * point_C. No far clipping and no
  /// subsampling: OctoMap's maxrange does the far clipping at insertion.
  void build(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_WC, double min_depth_m);
  std::size_t size() const;

  struct Impl;

 private:
  friend class OctomapPeer;
  std::unique_ptr<Impl> impl_;
};

struct OctomapPeerConfig {
  double resolution_m = 0.05;  ///< leaf edge of the tree
  double max_range_m = 4.0;    ///< insertPointCloud's maxrange (Euclidean, from the sensor origin)
  bool discretize = false;     ///< insertPointCloud's discretize flag (one ray per end voxel)
};

/// One octomap::OcTree that scans are inserted into with insertPointCloud.
class OctomapPeer {
 public:
  explicit OctomapPeer(const OctomapPeerConfig& cfg);
  ~OctomapPeer();
  OctomapPeer(OctomapPeer&&) noexcept;
  OctomapPeer& operator=(OctomapPeer&&) noexcept;

  /// "octomap" or "octomap discretize".
  std::string name() const;
  const OctomapPeerConfig& config() const { return cfg_; }
  /// insertPointCloud(scan_W, sensor_origin_W, maxrange, lazy_eval = false, discretize).
  /// Only this call is meant to be timed.
  void insert(const OctomapScan& scan);
  /// OcTree::memoryUsage(): bytes held by the tree.
  std::size_t memoryBytes() const;
  /// Nodes of the tree (inner and leaves).
  std::size_t nodeCount() const;

 private:
  struct Tree;
  OctomapPeerConfig cfg_;
  std::unique_ptr<Tree> tree_;
};

}  // namespace fa::eval
