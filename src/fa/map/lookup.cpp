// Image-space reads of the map: the segment-id lookup used by tracking, and ray casting.
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "fa/map/map_impl.hpp"

namespace fa::map {
namespace {
// What a block without surface attributes reads: no id.
const std::array<std::uint32_t, 512> kZeroIds{};
}  // namespace

void OccupancyMap::lookupSegments(const cv::Mat& depth, const PinholeCamera& cam, const Transform& T_KC,
                                  cv::Mat& ids) const {
  if (depth.type() != CV_32FC1 || depth.cols != cam.width || depth.rows != cam.height)
    throw std::invalid_argument("lookupSegments: depth must be CV_32FC1 of the camera's size");
  const Impl& m = *impl_;
  ids.create(depth.size(), CV_32SC1);
  // Work in voxel units with the map offset folded in (q = p_K / v + half >= 0 inside the
  // map), in float: the voxel index is then a truncation, and the hot loop has no floor().
  const float inv_v = float(1.0 / m.v), half = float(m.half);
  const Eigen::Matrix3f R = T_KC.linear().cast<float>() * inv_v;
  const Eigen::Vector3f t = T_KC.translation().cast<float>() * inv_v + Eigen::Vector3f::Constant(half);
  const float near = float(m.cfg.near_plane), far = float(m.cfg.far_plane);
  const int n = 2 * m.half;
  const Eigen::Vector3f du = R.col(0) / float(cam.fx);
  // Two passes per row: the voxel coordinates of every pixel, four pixels at a time with
  // SSE2 (x = -1 marks no valid depth or outside the map), then the lookups, reusing the last
  // answer while consecutive pixels stay in one voxel and the last block while they stay in it.
  auto rows = [&](int v0, int v1) {
    std::vector<std::int32_t> X(std::size_t(depth.cols) + 4), Y(X.size()), Z(X.size());  // small, per call
    for (int v = v0; v < v1; ++v) {
      const float* d_row = depth.ptr<float>(v);
      auto* out = reinterpret_cast<std::uint32_t*>(ids.ptr<std::int32_t>(v));
      const Eigen::Vector3f row_dir = R * Eigen::Vector3f(float(-cam.cx / cam.fx), float((v - cam.cy) / cam.fy), 1.f);
      int u = 0;
#if defined(__SSE2__)
      const __m128 near4 = _mm_set1_ps(near), far4 = _mm_set1_ps(far), zero = _mm_setzero_ps(),
                   lim = _mm_set1_ps(float(n));
      const __m128 rx = _mm_set1_ps(row_dir.x()), ry = _mm_set1_ps(row_dir.y()), rz = _mm_set1_ps(row_dir.z());
      const __m128 ux = _mm_set1_ps(du.x()), uy = _mm_set1_ps(du.y()), uz = _mm_set1_ps(du.z());
      const __m128 tx = _mm_set1_ps(t.x()), ty = _mm_set1_ps(t.y()), tz = _mm_set1_ps(t.z());
      const __m128i minus1 = _mm_set1_epi32(-1);
      for (; u + 4 <= depth.cols; u += 4) {
        const __m128 d = _mm_loadu_ps(d_row + u);
        const __m128 fu = _mm_set_ps(float(u + 3), float(u + 2), float(u + 1), float(u));
        const __m128 qx = _mm_add_ps(tx, _mm_mul_ps(_mm_add_ps(rx, _mm_mul_ps(ux, fu)), d));
        const __m128 qy = _mm_add_ps(ty, _mm_mul_ps(_mm_add_ps(ry, _mm_mul_ps(uy, fu)), d));
        const __m128 qz = _mm_add_ps(tz, _mm_mul_ps(_mm_add_ps(rz, _mm_mul_ps(uz, fu)), d));
        __m128 ok = _mm_and_ps(_mm_cmpge_ps(d, near4), _mm_cmple_ps(d, far4));
        ok = _mm_and_ps(ok, _mm_and_ps(_mm_cmpge_ps(qx, zero), _mm_cmplt_ps(qx, lim)));
        ok = _mm_and_ps(ok, _mm_and_ps(_mm_cmpge_ps(qy, zero), _mm_cmplt_ps(qy, lim)));
        ok = _mm_and_ps(ok, _mm_and_ps(_mm_cmpge_ps(qz, zero), _mm_cmplt_ps(qz, lim)));
        const __m128i okm = _mm_castps_si128(ok);
        const __m128i ix = _mm_or_si128(_mm_and_si128(okm, _mm_cvttps_epi32(qx)), _mm_andnot_si128(okm, minus1));
        _mm_storeu_si128(reinterpret_cast<__m128i*>(&X[std::size_t(u)]), ix);
        _mm_storeu_si128(reinterpret_cast<__m128i*>(&Y[std::size_t(u)]), _mm_cvttps_epi32(qy));
        _mm_storeu_si128(reinterpret_cast<__m128i*>(&Z[std::size_t(u)]), _mm_cvttps_epi32(qz));
      }
#endif
      for (; u < depth.cols; ++u) {  // the tail (and everything without SSE2)
        const float d = d_row[u];
        const Eigen::Vector3f q = t + (row_dir + du * float(u)) * d;
        const bool ok = d >= near && d <= far && (q.array() >= 0.f).all() && (q.array() < float(n)).all();
        X[std::size_t(u)] = ok ? int(q.x()) : -1;
        Y[std::size_t(u)] = int(q.y());
        Z[std::size_t(u)] = int(q.z());
      }
      // The block changes rarely along a row (a predictable branch); the cell read is
      // branch-free (comparing voxels to reuse the last answer mispredicted often).
      std::uint64_t cached_key = ~std::uint64_t(0);
      const Cell* cells = nullptr;
      const std::uint32_t* cell_ids = kZeroIds.data();
      int s = 0, ny = 8, nz = 64;
      const int cols = depth.cols;  // a local: the stores through `out` could alias depth.cols
      for (u = 0; u < cols; ++u) {
        const int x = X[std::size_t(u)], y = Y[std::size_t(u)], z = Z[std::size_t(u)];
        if (x < 0) {
          out[u] = kNotMapped;
          continue;
        }
        const std::uint64_t key = blockKey(Eigen::Vector3i(x >> 3, y >> 3, z >> 3));
        if (key != cached_key) {
          cached_key = key;
          auto it = m.block_of.find(key);
          cells = nullptr;
          if (it != m.block_of.end()) {
            const Block& b = m.blocks[std::size_t(it->second)];
            cells = b.cells.data();
            s = b.scale, ny = cellsPerEdge(s), nz = ny * ny;
            cell_ids = b.ids.empty() ? kZeroIds.data() : b.ids.data();
          }
        }
        if (!cells) {  // not in a block: free or unknown space, no surface here yet
          out[u] = kNotMapped;
          continue;
        }
        const std::size_t i = std::size_t(((x & 7) >> s) + ny * ((y & 7) >> s) + nz * ((z & 7) >> s));
        // A cell with an id was observed (ids are written by surface updates, which add a
        // sample, and weights never drop to zero; checkInvariants tests it), so the cell's
        // weight is read only for cells without one. No vote check either: the integrator
        // keeps votes > 0 exactly where ids != kNoId.
        const std::uint32_t id = cell_ids[i];
        out[u] = id != kNoId ? id : (cells[i].weight != 0 ? kNoId : kNotMapped);
      }
    }
  };
  if (m.cfg.threads == 1) {
    rows(0, depth.rows);
    return;
  }
  tbb::task_arena arena(m.cfg.threads > 0 ? m.cfg.threads : int(tbb::task_arena::automatic));
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, depth.rows, 16),
                      [&](const tbb::blocked_range<int>& r) { rows(r.begin(), r.end()); });
  });
}

}  // namespace fa::map
