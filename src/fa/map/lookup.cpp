// Image-space reads of the map: the segment-id lookup used by tracking, and ray casting.
#include <cmath>

#include "fa/map/map_impl.hpp"

namespace fa::map {

void OccupancyMap::lookupSegments(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_KC,
                                  cv::Mat& ids) const {
  if (depth.type() != CV_32FC1 || depth.cols != cam.width || depth.rows != cam.height)
    throw std::invalid_argument("lookupSegments: depth must be CV_32FC1 of the camera's size");
  const Impl& m = *impl_;
  ids.create(depth.size(), CV_32SC1);
  const Eigen::Matrix3d R = T_KC.linear();
  const Vec3 t = T_KC.translation();
  const float near = float(m.cfg.near_plane), far = float(m.cfg.far_plane);
  // Consecutive pixels mostly fall in the same block: cache the last one (no hash lookup).
  std::uint64_t cached_key = ~0ULL;
  const Block* cached = nullptr;
  for (int v = 0; v < depth.rows; ++v) {
    const float* d_row = depth.ptr<float>(v);
    auto* out = reinterpret_cast<std::uint32_t*>(ids.ptr<std::int32_t>(v));
    const Vec3 row_dir = R * Vec3(-cam.cx / cam.fx, (v - cam.cy) / cam.fy, 1.0);
    const Vec3 du = R.col(0) / cam.fx;
    for (int u = 0; u < depth.cols; ++u) {
      const float d = d_row[u];
      out[u] = kNotMapped;
      if (!(d >= near && d <= far)) continue;
      const Vec3 p_K = t + (row_dir + du * u) * double(d);
      const Eigen::Vector3i vox = m.voxelIndex(p_K);
      if (!m.inside(vox)) continue;
      const Eigen::Vector3i bc(vox.x() >> 3, vox.y() >> 3, vox.z() >> 3);
      const std::uint64_t key = blockKey(bc);
      if (key != cached_key) {
        auto it = m.block_of.find(key);
        cached = it == m.block_of.end() ? nullptr : &m.blocks[std::size_t(it->second)];
        cached_key = key;
      }
      if (!cached) continue;  // not in a block: free or unknown space, no surface here yet
      const int s = cached->scale;
      const std::size_t i = cached->index((vox.x() & 7) >> s, (vox.y() & 7) >> s, (vox.z() & 7) >> s);
      if (!cached->cells[i].weight) continue;
      out[u] = (cached->ids.empty() || !cached->votes[i]) ? kNoId : cached->ids[i];
    }
  }
}

}  // namespace fa::map
