#include "fa/bench/octomap_peer.hpp"

#include <stdexcept>

#include <octomap/OcTree.h>

namespace fa::eval {

struct OctomapScan::Impl {
  octomap::Pointcloud cloud_W;
  octomap::point3d origin_W;
};

OctomapScan::OctomapScan() : impl_(std::make_unique<Impl>()) {}
OctomapScan::~OctomapScan() = default;
OctomapScan::OctomapScan(OctomapScan&&) noexcept = default;
OctomapScan& OctomapScan::operator=(OctomapScan&&) noexcept = default;

void OctomapScan::build(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_WC,
                        double min_depth_m) {
  if (depth.type() != CV_32FC1) throw std::invalid_argument("OctomapScan::build: depth must be CV_32FC1 metres");
  octomap::Pointcloud& cloud_W = impl_->cloud_W;
  cloud_W.clear();
  cloud_W.reserve(depth.total());
  for (int v = 0; v < depth.rows; ++v) {
    const float* row = depth.ptr<float>(v);
    for (int u = 0; u < depth.cols; ++u) {
      const float z = row[u];
      if (!(z > 0) || z < min_depth_m) continue;  // !(z > 0) also rejects NaN
      const Vec3 point_W = T_WC * cam.backProject(u, v, z);
      cloud_W.push_back(float(point_W.x()), float(point_W.y()), float(point_W.z()));
    }
  }
  const Vec3& origin_W = T_WC.translation();
  impl_->origin_W = octomap::point3d(float(origin_W.x()), float(origin_W.y()), float(origin_W.z()));
}

std::size_t OctomapScan::size() const { return impl_->cloud_W.size(); }

struct OctomapPeer::Tree {
  explicit Tree(double resolution) : tree(resolution) {}
  octomap::OcTree tree;
};

OctomapPeer::OctomapPeer(const OctomapPeerConfig& cfg) : cfg_(cfg), tree_(std::make_unique<Tree>(cfg.resolution_m)) {}
OctomapPeer::~OctomapPeer() = default;
OctomapPeer::OctomapPeer(OctomapPeer&&) noexcept = default;
OctomapPeer& OctomapPeer::operator=(OctomapPeer&&) noexcept = default;

std::string OctomapPeer::name() const { return cfg_.discretize ? "octomap discretize" : "octomap"; }

void OctomapPeer::insert(const OctomapScan& scan) {
  constexpr bool kLazyEval = false;  // update inner nodes now, as a mapping system must
  tree_->tree.insertPointCloud(scan.impl_->cloud_W, scan.impl_->origin_W, cfg_.max_range_m, kLazyEval,
                               cfg_.discretize);
}

std::size_t OctomapPeer::memoryBytes() const { return tree_->tree.memoryUsage(); }

std::size_t OctomapPeer::nodeCount() const { return tree_->tree.size(); }

}  // namespace fa::eval
