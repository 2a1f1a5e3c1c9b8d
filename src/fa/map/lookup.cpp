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
// Block coordinates packed in 30 bits (10 per axis, map_size <= 8192, checked at
// construction); all ones marks a pixel without a valid point.
constexpr std::uint32_t kInvalidKey = ~std::uint32_t(0);
inline std::uint32_t packedBlockKey(std::uint32_t x, std::uint32_t y, std::uint32_t z) {
  return ((x >> 3) << 20) | ((y >> 3) << 10) | (z >> 3);
}
// The voxel's place in its block at scale 0, x fastest (0..511).
inline std::uint32_t localIndex(std::uint32_t x, std::uint32_t y, std::uint32_t z) {
  return (x & 7) | ((y & 7) << 3) | ((z & 7) << 6);
}

// What a pixel reads without a block (outside the map, no valid depth, free or unknown
// space): kNotMapped; a block without surface attributes: no id.
const std::array<std::uint32_t, 512> kNotMappedIds = [] {
  std::array<std::uint32_t, 512> a{};
  a.fill(kNotMapped);
  return a;
}();
const std::array<std::uint32_t, 512> kZeroIds{};
// Cell index at scale s of the voxel with local index l: kCellOf[s][l].
const std::array<std::array<std::uint16_t, 512>, kBlockMaxScale + 1> kCellOf = [] {
  std::array<std::array<std::uint16_t, 512>, kBlockMaxScale + 1> t{};
  for (int s = 0; s <= kBlockMaxScale; ++s) {
    const int n = kBlockSize >> s;
    for (int l = 0; l < 512; ++l)
      t[std::size_t(s)][std::size_t(l)] =
          std::uint16_t(((l & 7) >> s) + n * (((l >> 3) & 7) >> s) + n * n * (((l >> 6) & 7) >> s));
  }
  return t;
}();
const Cell kNoCells[512] = {};

// A block as the lookup reads it; blocks of earlier rows stay in a small direct-mapped cache
// in front of the hash map.
struct BlockRef {
  std::uint32_t key = kInvalidKey;
  const std::uint32_t* ids = kNotMappedIds.data();
  const Cell* cells = kNoCells;
  const std::uint16_t* cell_of = kCellOf[0].data();
};
constexpr std::uint32_t kCacheSize = 256;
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
  const std::uint32_t n = std::uint32_t(2 * m.half);
  const Eigen::Vector3f du = R.col(0) / float(cam.fx);
  auto resolve = [&](BlockRef& e, std::uint32_t key) {
    e = BlockRef{};
    e.key = key;
    if (key == kInvalidKey) return;
    const auto it = m.block_of.find(blockKey(Eigen::Vector3i(int(key >> 20), int((key >> 10) & 1023), int(key & 1023))));
    if (it == m.block_of.end()) return;  // free or unknown space: no surface here yet
    const Block& b = m.blocks[std::size_t(it->second)];
    e.cells = b.cells.data();
    e.ids = b.ids.empty() ? kZeroIds.data() : b.ids.data();
    e.cell_of = kCellOf[std::size_t(b.scale)].data();
  };
  // Two passes per row: the packed block key and local index of every pixel, four pixels at
  // a time with SSE2, then the reads. Every pixel takes the same path through the second
  // pass: an invalid pixel or a missing block reads kNotMapped from a constant table.
  auto rows = [&](int v0, int v1) {
    // Row scratch, kept per thread between calls; the block cache starts empty per call.
    thread_local std::vector<std::uint32_t> K, L;
    K.resize(std::size_t(depth.cols) + 4), L.resize(K.size());
    std::array<BlockRef, kCacheSize> cache;
    BlockRef current;
    for (int v = v0; v < v1; ++v) {
      const float* d_row = depth.ptr<float>(v);
      auto* out = reinterpret_cast<std::uint32_t*>(ids.ptr<std::int32_t>(v));
      const Eigen::Vector3f row_dir = R * Eigen::Vector3f(float(-cam.cx / cam.fx), float((v - cam.cy) / cam.fy), 1.f);
      int u = 0;
#if defined(__SSE2__)
      {
        const __m128 near4 = _mm_set1_ps(near), far4 = _mm_set1_ps(far), zero = _mm_setzero_ps();
        const __m128 tx = _mm_set1_ps(t.x()), ty = _mm_set1_ps(t.y()), tz = _mm_set1_ps(t.z());
        const __m128 lanes = _mm_set_ps(3.f, 2.f, 1.f, 0.f);
        __m128 dx = _mm_add_ps(_mm_set1_ps(row_dir.x()), _mm_mul_ps(_mm_set1_ps(du.x()), lanes));
        __m128 dy = _mm_add_ps(_mm_set1_ps(row_dir.y()), _mm_mul_ps(_mm_set1_ps(du.y()), lanes));
        __m128 dz = _mm_add_ps(_mm_set1_ps(row_dir.z()), _mm_mul_ps(_mm_set1_ps(du.z()), lanes));
        const __m128 sx = _mm_set1_ps(4.f * du.x()), sy = _mm_set1_ps(4.f * du.y()), sz = _mm_set1_ps(4.f * du.z());
        const __m128i outside = _mm_set1_epi32(int(~(n - 1))), seven = _mm_set1_epi32(7);
        for (; u + 4 <= depth.cols; u += 4) {
          // Accumulating the ray directions drifts by a few ulps over a row, far below the
          // float rounding of q itself (the reference test bounds the disagreement).
          const __m128 d = _mm_loadu_ps(d_row + u);
          const __m128 qx = _mm_add_ps(tx, _mm_mul_ps(dx, d));
          const __m128 qy = _mm_add_ps(ty, _mm_mul_ps(dy, d));
          const __m128 qz = _mm_add_ps(tz, _mm_mul_ps(dz, d));
          dx = _mm_add_ps(dx, sx), dy = _mm_add_ps(dy, sy), dz = _mm_add_ps(dz, sz);
          const __m128i ix = _mm_cvttps_epi32(qx), iy = _mm_cvttps_epi32(qy), iz = _mm_cvttps_epi32(qz);
          // Valid: depth in range, q >= 0 (truncation would map (-1, 0) to 0) and every
          // index below n (a power of two: no bit above it set).
          const __m128 in_range = _mm_and_ps(_mm_cmpge_ps(d, near4), _mm_cmple_ps(d, far4));
          const __m128 nonneg = _mm_cmpge_ps(_mm_min_ps(qx, _mm_min_ps(qy, qz)), zero);
          const __m128i below_n =
              _mm_cmpeq_epi32(_mm_and_si128(_mm_or_si128(ix, _mm_or_si128(iy, iz)), outside), _mm_setzero_si128());
          const __m128i ok = _mm_and_si128(_mm_castps_si128(_mm_and_ps(in_range, nonneg)), below_n);
          const __m128i key = _mm_or_si128(
              _mm_or_si128(_mm_slli_epi32(_mm_srli_epi32(ix, 3), 20), _mm_slli_epi32(_mm_srli_epi32(iy, 3), 10)),
              _mm_srli_epi32(iz, 3));
          const __m128i local = _mm_or_si128(
              _mm_or_si128(_mm_and_si128(ix, seven), _mm_slli_epi32(_mm_and_si128(iy, seven), 3)),
              _mm_slli_epi32(_mm_and_si128(iz, seven), 6));
          // Invalid pixels: the invalid key, and local index 0 (any index of the table).
          _mm_storeu_si128(reinterpret_cast<__m128i*>(&K[std::size_t(u)]), _mm_or_si128(key, _mm_cmpeq_epi32(ok, _mm_setzero_si128())));
          _mm_storeu_si128(reinterpret_cast<__m128i*>(&L[std::size_t(u)]), _mm_and_si128(local, ok));
        }
      }
#endif
      for (; u < depth.cols; ++u) {  // the tail (and everything without SSE2)
        const float d = d_row[u];
        const Eigen::Vector3f q = t + (row_dir + du * float(u)) * d;
        const bool ok = d >= near && d <= far && (q.array() >= 0.f).all() && (q.array() < float(n)).all();
        K[std::size_t(u)] = kInvalidKey, L[std::size_t(u)] = 0;
        if (!ok) continue;  // converting an out-of-range float to unsigned is undefined
        const auto x = std::uint32_t(q.x()), y = std::uint32_t(q.y()), z = std::uint32_t(q.z());
        K[std::size_t(u)] = packedBlockKey(x, y, z);
        L[std::size_t(u)] = localIndex(x, y, z);
      }
      // The block changes rarely along a row (a predictable branch); the cell read is
      // branch-free apart from reading the weight only for cells without an id. A cell with
      // an id was observed (ids are written by surface updates, which add a sample, and
      // weights never drop to zero; checkInvariants tests it), and the integrator keeps
      // votes > 0 exactly where ids != kNoId, so neither is read for it.
      const int cols = depth.cols;  // a local: the stores through `out` could alias depth.cols
      for (u = 0; u < cols; ++u) {
        const std::uint32_t key = K[std::size_t(u)];
        if (key != current.key) {
          BlockRef& e = cache[(key ^ (key >> 10) * 7 ^ (key >> 20) * 13) & (kCacheSize - 1)];
          if (e.key != key) resolve(e, key);
          current = e;
        }
        const std::uint32_t i = current.cell_of[L[std::size_t(u)]];
        const std::uint32_t id = current.ids[i];
        out[u] = id != kNoId ? id : (current.cells[i].weight != 0 ? kNoId : kNotMapped);
      }
    }
  };
  if (m.cfg.threads == 1) {
    rows(0, depth.rows);
    return;
  }
  tbb::task_arena arena(m.cfg.threads > 0 ? m.cfg.threads : int(tbb::task_arena::automatic));
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, depth.rows, 32),
                      [&](const tbb::blocked_range<int>& r) { rows(r.begin(), r.end()); });
  });
}

}  // namespace fa::map
