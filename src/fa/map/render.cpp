// Ray casting of the occupancy map: depth, normals, colour and segment ids from any pose.
//
// Per view, three steps:
// 1. A view grid: the block-sized regions of the frustum's bounding box, each a block that
//    holds an occupied cell (with a 512-bit occupancy mask) or an empty region (free or
//    unknown), filled by one descent of the octree. Rays step through it with integer
//    increments: no hash lookup or tree walk per step.
// 2. A per-pixel bound (fast path only): the scale-1 cells (2^3 voxels) that hold an occupied
//    cell are projected, and each pixel keeps the nearest depth at which its ray enters one of
//    them (an exact slab test per pixel, SSE2). No occupied cell lies in front of it.
// 3. Every ray is marched from its bound (less one voxel, so that the cell in front of the
//    surface is sampled) through the grid and the cells of surface blocks (Amanatides & Woo) to
//    the first occupied cell; the zero crossing of the occupancy is interpolated between that
//    cell's sample and the previous one (RayCaster documents the samples).
// renderReference() marches every ray from the near plane instead; the tests compare the two,
// and both with an independent fine march through the public point query.
#include <algorithm>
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

constexpr std::int32_t kUnknownRegion = -1;  // a block-sized region never observed (in part)
constexpr std::int32_t kFreeRegion = -2;     // observed throughout, nothing occupied

/// The blocks a view can reach, as a dense grid of block-sized regions over the frustum's
/// bounding box: each region is a block with an occupied cell (an index into `surface`) or an empty region
/// (free or unknown). Built once per view from the octree (one descent over the nodes that
/// meet the box), so that a ray steps from region to region with integer increments instead
/// of a hash lookup and a tree walk per step. Kept between views (no per-frame allocation
/// once it has grown).
struct ViewGrid {
  Eigen::Vector3i lo{0, 0, 0};   ///< block coordinates of the first region
  Eigen::Vector3i dim{0, 0, 0};  ///< regions per axis
  std::vector<std::int32_t> region;  ///< >= 0: index into surface; else kUnknownRegion / kFreeRegion
  /// What the march reads of a block, packed (a Block is large and its cells live elsewhere:
  /// reading both per region cost two cache misses).
  struct Surface {
    const Cell* cells;
    const Block* block;
    int scale;
    /// Bit i: cell i is occupied (observed, log-odds > 0). The march reads these 64 bytes
    /// instead of the block's cells (up to 2 KiB, which missed the cache on most steps).
    std::array<std::uint64_t, 8> occupied;
  };
  std::vector<Surface> surface;
};

/// Bit i: cell i is occupied (fieldOf > 0: observed and positive log-odds), four cells at a
/// time with SSE2 (a Cell is 4 bytes: occ_q in the low 16 bits, weight in the next 8).
void occupiedMask(const std::vector<Cell>& cells, std::array<std::uint64_t, 8>& bits) {
  static_assert(sizeof(Cell) == 4);
  bits.fill(0);
  std::size_t i = 0;
#if defined(__SSE2__)
  const __m128i occ_mask = _mm_set1_epi32(0xFFFF), weight_mask = _mm_set1_epi32(0xFF0000), zero = _mm_setzero_si128();
  for (; i + 4 <= cells.size(); i += 4) {
    const __m128i c = _mm_loadu_si128(reinterpret_cast<const __m128i*>(cells.data() + i));
    // occ_q > 0 as a signed 16-bit value: shift it to the top and compare the 32-bit value.
    const __m128i positive = _mm_cmpgt_epi32(_mm_slli_epi32(_mm_and_si128(c, occ_mask), 16), zero);
    const __m128i weighted = _mm_xor_si128(_mm_cmpeq_epi32(_mm_and_si128(c, weight_mask), zero), _mm_set1_epi32(-1));
    const auto m = std::uint64_t(_mm_movemask_ps(_mm_castsi128_ps(_mm_and_si128(positive, weighted))));
    bits[i >> 6] |= m << (i & 63);
  }
#endif
  for (; i < cells.size(); ++i) bits[i >> 6] |= std::uint64_t(fieldOf(cells[i]) > 0) << (i & 63);
}

void buildViewGrid(const OccupancyMap::Impl& m, const PinholeCamera& cam, const Transform& T_KC, ViewGrid& g) {
  // Bounding box of the frustum between the near and the far plane (pixel corners with a
  // pixel of margin), in block coordinates, one block of margin, clipped to the map.
  Eigen::AlignedBox3d box_K;
  for (double z : {m.cfg.near_plane, m.cfg.far_plane})
    for (double u : {-1.0, double(cam.width)})
      for (double v : {-1.0, double(cam.height)}) box_K.extend(T_KC * (cam.ray(u, v) * z));
  box_K.extend(T_KC.translation());
  const int n_blocks = 2 * m.half / kBlockSize;
  Eigen::Vector3i lo, hi;
  for (int a = 0; a < 3; ++a) {
    lo[a] = std::clamp(fastFloor(box_K.min()[a] * m.inv_v + m.half) / kBlockSize - 1, 0, n_blocks - 1);
    hi[a] = std::clamp(fastFloor(box_K.max()[a] * m.inv_v + m.half) / kBlockSize + 1, 0, n_blocks - 1);
  }
  g.lo = lo;
  g.dim = hi - lo + Eigen::Vector3i::Ones();
  g.region.assign(std::size_t(g.dim.prod()), kUnknownRegion);
  g.surface.clear();
  auto fill = [&](const Eigen::Vector3i& b0, int size_blocks, std::int32_t value) {
    const Eigen::Vector3i a = (b0 - lo).cwiseMax(0), b = (b0 + Eigen::Vector3i::Constant(size_blocks) - lo).cwiseMin(g.dim);
    for (int z = a.z(); z < b.z(); ++z)
      for (int y = a.y(); y < b.y(); ++y)
        std::fill_n(&g.region[std::size_t(a.x() + g.dim.x() * (y + g.dim.y() * z))], std::max(0, b.x() - a.x()), value);
  };
  // Depth-first over the nodes that meet the box; missing children stay unknown.
  std::array<std::int32_t, 256> stack;
  int top = 0;
  stack[std::size_t(top++)] = 0;
  while (top > 0) {
    const Node& n = m.nodes[std::size_t(stack[std::size_t(--top)])];
    const Eigen::Vector3i b0 = n.corner / kBlockSize;
    const int nb = n.size / kBlockSize;
    if (((b0 + Eigen::Vector3i::Constant(nb)).array() <= lo.array()).any() || (b0.array() > hi.array()).any()) continue;
    if (!n.hasChildren()) {
      if (n.observed) fill(b0, nb, kFreeRegion);
      continue;
    }
    for (int c = 0; c < 8; ++c) {
      const std::int32_t ci = n.child[std::size_t(c)];
      if (ci < 0) continue;
      if (n.child_is_block & (1u << c)) {
        const Block& b = m.blocks[std::size_t(ci)];
        if ((b.coord.array() < lo.array()).any() || (b.coord.array() > hi.array()).any()) continue;
        if (b.max_field > 0) {
          fill(b.coord, 1, std::int32_t(g.surface.size()));
          ViewGrid::Surface& sf = g.surface.emplace_back();
          sf.cells = b.cells.data(), sf.block = &b, sf.scale = b.scale;
          occupiedMask(b.cells, sf.occupied);
        } else {
          fill(b.coord, 1, b.observed ? kFreeRegion : kUnknownRegion);
        }
      } else {
        stack[std::size_t(top++)] = ci;
      }
    }
  }
}

struct Hit {
  float depth = 0;
  const Block* block = nullptr;
  std::size_t cell = 0;
};

/// A cell's sample along a ray: its mean log-odds, NaN when unobserved.
inline float sampleOf(const Cell& c) { return c.weight ? occOf(c) : std::numeric_limits<float>::quiet_NaN(); }

/// Index (0, 1, 2) of the smallest of three values, without branches.
inline int argMin3(const float* v) {
  const int a = v[1] < v[0];
  return v[2] < v[a] ? 2 : a;
}

/// Marches rays of one view through its view grid.
///
/// A ray q(t) = Q + D t (voxel units relative to the grid's first region; D from the pixel
/// ray with camera z = 1, so t is the depth along the optical axis) is cut into segments:
/// block-sized empty regions (sampled once, at their exit, with log-odds -1 if free and
/// unknown otherwise) and, inside blocks that hold an occupied cell, cells at the block's scale
/// (sampled at the middle of the ray's segment in the cell; Amanatides & Woo traversal). The
/// surface is the first observed cell with positive log-odds; its depth is the zero crossing
/// interpolated between the previous sample and this one, or the cell's entry when the
/// previous segment was unknown. A segment's sample does not depend on where the march started
/// inside it, so any start in front of the segment before the surface gives the same answer
/// (the bounded fast path relies on it).
struct RayCaster {
  const ViewGrid& g;
  Eigen::Vector3f Q;
  float t_near;
  int stride[3];

  RayCaster(const OccupancyMap::Impl& map, const ViewGrid& grid, const Vec3& o_K)
      : g(grid), t_near(float(map.cfg.near_plane)), stride{1, grid.dim.x(), grid.dim.x() * grid.dim.y()} {
    Q = ((o_K * map.inv_v).array() + double(map.half) - (g.lo * kBlockSize).cast<double>().array()).matrix().cast<float>();
  }

  bool cast(const Eigen::Vector3f& D, float t_begin, float t_end, Hit& hit) const {
    constexpr float kUnknown = std::numeric_limits<float>::quiet_NaN();
    constexpr float kB = float(kBlockSize);
    float inv_d[3], face[3];
    int step[3], b[3], rstep[3];
    for (int a = 0; a < 3; ++a) {
      const float q = Q[a] + D[a] * t_begin;
      if (!(q >= 0.f)) return false;  // outside the grid (and the map)
      b[a] = int(q) / kBlockSize;      // q >= 0: truncation is floor
      if (b[a] >= g.dim[a]) return false;
      step[a] = D[a] > 0 ? 1 : (D[a] < 0 ? -1 : 0);
      inv_d[a] = step[a] != 0 ? 1.f / D[a] : 0.f;
      // The coordinate of the block face the ray heads for along a, relative to the block.
      face[a] = step[a] > 0 ? kB : 0.f;
      rstep[a] = step[a] * stride[a];
    }
    int ri = b[0] + stride[1] * b[1] + stride[2] * b[2];
    float t = t_begin, prev = kUnknown, prev_t = t_begin;
    while (t < t_end) {
      // Exit of the current region: the nearest of the faces the ray heads for.
      float t_exit[3];
      for (int a = 0; a < 3; ++a)
        t_exit[a] = step[a] != 0 ? (float(b[a] * kBlockSize) + face[a] - Q[a]) * inv_d[a] : std::numeric_limits<float>::infinity();
      const int axis = argMin3(t_exit);
      const std::int32_t r = g.region[std::size_t(ri)];
      if (r < 0) {  // an empty region: one sample at its exit
        prev = r == kFreeRegion ? -1.f : kUnknown;
        prev_t = t_exit[axis];
      } else if (traverseBlock(g.surface[std::size_t(r)], b, D, step, inv_d, t, t_end, prev, prev_t, hit)) {
        return true;
      }
      b[axis] += step[axis];
      if (unsigned(b[axis]) >= unsigned(g.dim[axis])) return false;
      ri += rstep[axis];
      t = t_exit[axis];
    }
    return false;
  }

  /// The cells of one block from depth t on; true at the surface.
  bool traverseBlock(const ViewGrid::Surface& blk, const int* b, const Eigen::Vector3f& D, const int* step, const float* inv_d,
                     float t, float t_end, float& prev, float& prev_t, Hit& hit) const {
    constexpr float kInf = std::numeric_limits<float>::infinity();
    const int s = blk.scale, nc = cellsPerEdge(s);
    static constexpr float kInvCellSize[4] = {1.f, 0.5f, 0.25f, 0.125f};
    const float cs = float(1 << s), inv_cs = kInvCellSize[s];
    int c[3], cstep[3];
    float c_max[3], c_delta[3];
    float t_enter = t_near;
    for (int a = 0; a < 3; ++a) {
      const float base = float(b[a] * kBlockSize);
      // Truncation: a slightly negative coordinate (the entry face, rounded) clamps to 0 too.
      c[a] = std::min(int(std::max((Q[a] + D[a] * t - base) * inv_cs, 0.f)), nc - 1);
      cstep[a] = step[a] * (a == 0 ? 1 : a == 1 ? nc : nc * nc);
      if (step[a] == 0) {
        c_max[a] = c_delta[a] = kInf;
        continue;
      }
      c_max[a] = (base + float(c[a] + (step[a] > 0)) * cs - Q[a]) * inv_d[a];
      c_delta[a] = cs * std::abs(inv_d[a]);
      // The cell is entered where the ray crosses its last boundary (or at the near plane):
      // the same sample point wherever the march started.
      t_enter = std::max(t_enter, c_max[a] - c_delta[a]);
    }
    t_enter = std::min(t_enter, t);
    // The stepping state in registers (an array indexed by the chosen axis would put a
    // store-to-load round trip on the loop's critical path): the three boundary depths, the
    // cell index, and the steps left on each axis before the ray leaves the block.
    float tx = c_max[0], ty = c_max[1], tz = c_max[2];
    const float dx = c_delta[0], dy = c_delta[1], dz = c_delta[2];
    int ci = c[0] + nc * (c[1] + nc * c[2]);
    const int sx = cstep[0], sy = cstep[1], sz = cstep[2];
    int lx = step[0] > 0 ? nc - 1 - c[0] : c[0], ly = step[1] > 0 ? nc - 1 - c[1] : c[1], lz = step[2] > 0 ? nc - 1 - c[2] : c[2];
    const Cell* cells = blk.cells;
    const std::uint64_t* bits = blk.occupied.data();
    int prev_ci = -1;  // the previous cell of this block, read only at the surface
    while (t_enter < t_end) {
      const bool mx = tx <= ty && tx <= tz, my = !mx && ty <= tz, mz = !mx && !my;
      const float t_leave = std::max(std::min(tx, std::min(ty, tz)), t_enter);
      const float t_mid = 0.5f * (t_enter + std::min(t_leave, t_end));
      if ((bits[ci >> 6] >> (ci & 63)) & 1) {  // the first occupied cell along the ray is the surface
        if (prev_ci >= 0) prev = sampleOf(cells[prev_ci]);
        const float occ = occOf(cells[ci]);
        hit.depth = prev <= 0 ? prev_t + (t_mid - prev_t) * (prev / (prev - occ)) : t_enter;
        hit.block = blk.block;
        hit.cell = std::size_t(ci);
        return true;
      }
      prev_ci = ci, prev_t = t_mid;
      lx -= mx, ly -= my, lz -= mz;
      if ((lx | ly | lz) < 0) {  // left the block: its last cell is the previous sample
        prev = sampleOf(cells[prev_ci]);
        return false;
      }
      ci += (mx ? sx : 0) + (my ? sy : 0) + (mz ? sz : 0);
      tx += mx ? dx : 0.f, ty += my ? dy : 0.f, tz += mz ? dz : 0.f;
      t_enter = t_leave;
    }
    return false;
  }
};

/// Per pixel, the inverse of a lower bound of the depth at which its ray can first meet an
/// occupied cell (0: it meets none): the maximum, over the scale-1 cells (2^3 voxels) that hold
/// an occupied cell in the blocks of the view grid, of the inverse depth at which the ray enters
/// the cell's box. The inverse is stored so that the pixel loop needs no division.
///
/// Each box is visited over the bounding rectangle of its projected corners (the whole image
/// when it crosses the near plane) with an exact slab test per pixel centre: the entry depth is
/// the largest of the per-axis entry depths, the exit the smallest of the exit depths, and
/// 1 / t is affine in (u, v) for a face, d_a(u, v) / (face_a - o_a). The test is widened by a
/// relative 1e-3 so that rounding never drops a pixel whose ray grazes the box (a lower bound
/// may only be too small, never too large).
///
/// Writes rows [row_lo, row_hi) of inv_bound (allocated by the caller): threads take bands of
/// rows, each visiting every box.
void surfaceBounds(const OccupancyMap::Impl& m, const ViewGrid& grid, const PinholeCamera& cam, const Transform& T_KC,
                   cv::Mat& inv_bound, int row_lo, int row_hi) {
  for (int r = row_lo; r < row_hi; ++r) std::fill_n(inv_bound.ptr<float>(r), cam.width, 0.f);
  const Eigen::Matrix3d R_CK = T_KC.linear().transpose();
  const Vec3 t_CK = -R_CK * T_KC.translation();
  const Eigen::Matrix3d R_KC = T_KC.linear();
  const Vec3 o_K = T_KC.translation();
  const double near = m.cfg.near_plane, far = m.cfg.far_plane;
  const float inv_near = float(1.0 / near);
  // d_a(u, v) = alpha_a u + beta_a v + gamma_a: the K-frame direction of pixel (u, v)'s ray.
  Vec3 alpha, beta, gamma;
  for (int a = 0; a < 3; ++a) {
    alpha[a] = R_KC(a, 0) / cam.fx;
    beta[a] = R_KC(a, 1) / cam.fy;
    gamma[a] = R_KC(a, 2) - R_KC(a, 0) * cam.cx / cam.fx - R_KC(a, 1) * cam.cy / cam.fy;
  }
  auto fillBox = [&](const Vec3& lo_K, double e) {
    // Depth range and image rectangle of the part of the box in front of the near plane: its
    // corners there and the crossings of its edges with the plane, projected.
    static constexpr int kEdges[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7}, {0, 2}, {1, 3},
                                          {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
    const Vec3 lo_C = R_CK * lo_K + t_CK;
    std::array<Vec3, 8> c;
    double z0 = std::numeric_limits<double>::infinity(), z1 = -z0;
    for (int k = 0; k < 8; ++k) {
      c[std::size_t(k)] = lo_C + R_CK.col(0) * (e * (k & 1)) + R_CK.col(1) * (e * ((k >> 1) & 1)) + R_CK.col(2) * (e * (k >> 2));
      z0 = std::min(z0, c[std::size_t(k)].z()), z1 = std::max(z1, c[std::size_t(k)].z());
    }
    if (z1 < near || z0 > far) return;
    double u0 = std::numeric_limits<double>::infinity(), u1 = -u0, v0 = u0, v1 = -u0;
    auto project = [&](const Vec3& p) {
      const double u = cam.fx * p.x() / p.z() + cam.cx, v = cam.fy * p.y() / p.z() + cam.cy;
      u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
    };
    for (const Vec3& p : c)
      if (p.z() >= near) project(p);
    if (z0 < near)
      for (const auto& ed : kEdges) {
        const Vec3 &p = c[std::size_t(ed[0])], &q = c[std::size_t(ed[1])];
        if ((p.z() < near) != (q.z() < near)) project(p + (q - p) * ((near - p.z()) / (q.z() - p.z())));
      }
    const int c0 = std::max(0, int(std::floor(u0)) - 1), c1 = std::min(cam.width - 1, int(std::ceil(u1)) + 1);
    const int r0 = std::max(row_lo, int(std::floor(v0)) - 1), r1 = std::min(row_hi - 1, int(std::ceil(v1)) + 1);
    if (c0 > c1 || r0 > r1) return;
    // Per axis, the faces' inverse-depth coefficients: entry (camera outside the slab only) and
    // exit (the far face; inside the slab, whichever face the ray heads for: the larger value).
    float en[3][3], ex0[3][3], ex1[3][3];  // [axis][alpha, beta, gamma] scaled by 1 / (face - o)
    int n_en = 0;
    for (int a = 0; a < 3; ++a) {
      const double lo = lo_K[a], hi = lo + e;
      auto coeff = [&](double face, float* out) {
        const double w = 1.0 / (face - o_K[a]);
        out[0] = float(alpha[a] * w), out[1] = float(beta[a] * w), out[2] = float(gamma[a] * w);
      };
      if (o_K[a] < lo) {
        coeff(lo, en[n_en++]), coeff(hi, ex0[a]), coeff(hi, ex1[a]);
      } else if (o_K[a] > hi) {
        coeff(hi, en[n_en++]), coeff(lo, ex0[a]), coeff(lo, ex1[a]);
      } else {
        coeff(lo, ex0[a]), coeff(hi, ex1[a]);
      }
    }
    for (int k = n_en; k < 3; ++k) en[k][0] = en[k][1] = 0, en[k][2] = inv_near;  // no constraint
    constexpr float kWiden = 1.f + 1e-3f;
    for (int r = r0; r <= r1; ++r) {
      float* row = inv_bound.ptr<float>(r);
      const float fr = float(r);
      float e_base[3], x0_base[3], x1_base[3];
      for (int k = 0; k < 3; ++k) {
        e_base[k] = en[k][1] * fr + en[k][2];
        x0_base[k] = ex0[k][1] * fr + ex0[k][2];
        x1_base[k] = ex1[k][1] * fr + ex1[k][2];
      }
      int u = c0;
#if defined(__SSE2__)
      const __m128 inv_near4 = _mm_set1_ps(inv_near), widen = _mm_set1_ps(kWiden), zero = _mm_setzero_ps();
      for (; u + 4 <= c1 + 1; u += 4) {
        const __m128 fu = _mm_set_ps(float(u + 3), float(u + 2), float(u + 1), float(u));
        __m128 ie = inv_near4, ix = _mm_set1_ps(-std::numeric_limits<float>::infinity());
        for (int k = 0; k < 3; ++k) {
          ie = _mm_min_ps(ie, _mm_add_ps(_mm_mul_ps(_mm_set1_ps(en[k][0]), fu), _mm_set1_ps(e_base[k])));
          const __m128 a = _mm_add_ps(_mm_mul_ps(_mm_set1_ps(ex0[k][0]), fu), _mm_set1_ps(x0_base[k]));
          const __m128 b = _mm_add_ps(_mm_mul_ps(_mm_set1_ps(ex1[k][0]), fu), _mm_set1_ps(x1_base[k]));
          ix = _mm_max_ps(ix, _mm_max_ps(a, b));
        }
        // Hit: entry before exit (1 / entry >= 1 / exit), and in front of the camera.
        const __m128 hit = _mm_and_ps(_mm_cmpge_ps(_mm_mul_ps(ie, widen), ix), _mm_cmpgt_ps(ie, zero));
        const __m128 cur = _mm_loadu_ps(row + u);
        _mm_storeu_ps(row + u, _mm_max_ps(cur, _mm_and_ps(hit, ie)));
      }
#endif
      for (; u <= c1; ++u) {
        const float fu = float(u);
        float ie = inv_near, ix = -std::numeric_limits<float>::infinity();
        for (int k = 0; k < 3; ++k) {
          ie = std::min(ie, en[k][0] * fu + e_base[k]);
          ix = std::max({ix, ex0[k][0] * fu + x0_base[k], ex1[k][0] * fu + x1_base[k]});
        }
        if (ie * kWiden >= ix && ie > 0) row[u] = std::max(row[u], ie);
      }
    }
  };
  // The boxes: the cells of scale 1 (2^3 voxels) of each block in view whose summary holds an
  // occupied cell (the block's cells at scale 1 and coarser, else its first pyramid level).
  for (const ViewGrid::Surface& sf : grid.surface) {
    const Block& b = *sf.block;
    const Vec3 lo_K = m.voxelCorner(b.coord * kBlockSize);
    const int s = std::max(1, int(b.scale)), n = cellsPerEdge(s);
    const Cell* boxes = b.scale >= 1 ? b.cells.data() : b.pyr_max.data();
    const double e = m.v * (1 << s);
    for (int k = 0; k < n * n * n; ++k) {
      const Cell& mx = boxes[k];
      if (!(mx.weight && fieldOf(mx) > 0)) continue;
      fillBox(lo_K + Vec3(k % n, (k / n) % n, k / (n * n)) * e, e);
    }
  }
}

void renderImpl(const OccupancyMap::Impl& m, const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out,
                bool bounded) {
  out.depth.create(cam.height, cam.width, CV_32FC1);
  out.normals.create(cam.height, cam.width, CV_32FC3);
  out.colour.create(cam.height, cam.width, CV_8UC3);
  out.segments.create(cam.height, cam.width, CV_32SC1);
  const double near = m.cfg.near_plane, far = m.cfg.far_plane;
  // Kept between calls, one image per calling thread. The workers below must read the
  // caller's image through this reference: naming a thread_local inside the parallel body
  // would give each worker its own (empty) instance.
  thread_local cv::Mat bound_storage;
  thread_local ViewGrid grid_storage;
  cv::Mat& bound = bound_storage;
  ViewGrid& grid = grid_storage;
  const int threads = m.cfg.threads > 0 ? m.cfg.threads : int(tbb::task_arena::automatic);
  // Rows [0, height) split over the threads, f(row_lo, row_hi) per part.
  auto parallelRows = [&](int grain, auto&& f) {
    if (threads == 1) return f(0, cam.height);
    tbb::task_arena arena(threads);
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<int>(0, cam.height, grain),
                        [&](const tbb::blocked_range<int>& r) { f(r.begin(), r.end()); });
    });
  };
  buildViewGrid(m, cam, T_KC, grid);
  if (bounded) {
    bound.create(cam.height, cam.width, CV_32FC1);
    // Bands of rows, each thread visiting every box for its band: few and large (the box set-up
    // is repeated per band).
    const int band = (cam.height + std::max(1, threads) - 1) / std::max(1, threads);
    parallelRows(band, [&](int r0, int r1) { surfaceBounds(m, grid, cam, T_KC, bound, r0, r1); });
  }
  const RayCaster caster(m, grid, T_KC.translation());
  // Pixel rays in voxel units: D(u, v) = D_0 + u D_u + v D_v.
  const Eigen::Matrix3d R = T_KC.linear() * m.inv_v;
  const Eigen::Vector3f D_0 = (R * cam.ray(0, 0)).cast<float>();
  const Eigen::Vector3f D_u = (R.col(0) / cam.fx).cast<float>(), D_v = (R.col(1) / cam.fy).cast<float>();
  auto rows = [&](int r0, int r1) {
    for (int row = r0; row < r1; ++row) {
      float* depth_row = out.depth.ptr<float>(row);
      auto* colour_row = out.colour.ptr<std::uint8_t>(row);
      auto* seg_row = reinterpret_cast<std::uint32_t*>(out.segments.ptr<std::int32_t>(row));
      for (int u = 0; u < cam.width; ++u) {
        depth_row[u] = 0.f;
        colour_row[3 * u] = colour_row[3 * u + 1] = colour_row[3 * u + 2] = 0;
        seg_row[u] = kNotMapped;
        float t0 = float(near);
        if (bounded) {
          const float inv_z = bound.ptr<float>(row)[u];
          if (!(inv_z * float(far) >= 1.f)) continue;  // no occupied cell within range on this ray
          t0 = std::max(float(near), 1.f / inv_z - float(m.v));
        }
        Hit hit;
        if (!caster.cast(D_0 + D_u * float(u) + D_v * float(row), t0, float(far), hit)) continue;
        depth_row[u] = hit.depth;
        if (!hit.block->ids.empty()) {
          seg_row[u] = hit.block->ids[hit.cell];
          std::copy_n(&hit.block->rgb[3 * hit.cell], 3, &colour_row[3 * u]);
        } else {
          seg_row[u] = kNoId;
        }
      }
    }
  };
  parallelRows(4, rows);
  // Normals from the rendered depth: n = (P(u, v+1) - P(u, v)) x (P(u+1, v) - P(u, v)) of the
  // back-projected points P, normalised, turned towards the camera; 0 where a neighbour has no
  // depth (and on the last row and column). Four pixels at a time with SSE2.
  const float ifx = float(1.0 / cam.fx), ify = float(1.0 / cam.fy), cx = float(cam.cx), cy = float(cam.cy);
  parallelRows(16, [&](int r0, int r1) {
    for (int row = r0; row < r1; ++row) {
      float* n_row = out.normals.ptr<float>(row);
      std::fill_n(n_row, 3 * cam.width, 0.f);
      if (row + 1 >= cam.height) continue;
      const float* z_row = out.depth.ptr<float>(row);
      const float* z_next = out.depth.ptr<float>(row + 1);
      const float y0 = (float(row) - cy) * ify, y1 = (float(row + 1) - cy) * ify;
      auto normal = [&](float xc, float xr, float zc, float zr, float zd, float* n) {
        // P = (x z, y z, z) with x = (u - cx) / fx, y = (v - cy) / fy.
        const float ax = xc * (zd - zc), ay = y1 * zd - y0 * zc, az = zd - zc;   // P(u, v+1) - P(u, v)
        const float bx = xr * zr - xc * zc, by = y0 * (zr - zc), bz = zr - zc;  // P(u+1, v) - P(u, v)
        float nx = ay * bz - az * by, ny = az * bx - ax * bz, nz = ax * by - ay * bx;
        const float len2 = nx * nx + ny * ny + nz * nz;
        if (!(zc > 0 && zr > 0 && zd > 0) || !(len2 > 1e-24f)) return;
        float inv = 1.f / std::sqrt(len2);
        if (nx * xc + ny * y0 + nz > 0) inv = -inv;  // n . P(u, v) > 0: facing away
        n[0] = nx * inv, n[1] = ny * inv, n[2] = nz * inv;
      };
      const int last = cam.width - 1;  // the last column has no right neighbour
      int u = 0;
#if defined(__SSE2__)
      const __m128 zero = _mm_setzero_ps(), one = _mm_set1_ps(1.f), tiny = _mm_set1_ps(1e-24f);
      const __m128 y0v = _mm_set1_ps(y0), y1v = _mm_set1_ps(y1), ifxv = _mm_set1_ps(ifx);
      const __m128 sign = _mm_set1_ps(-0.f);
      __m128 xcv = _mm_mul_ps(_mm_sub_ps(_mm_set_ps(3.f, 2.f, 1.f, 0.f), _mm_set1_ps(cx)), ifxv);
      const __m128 x_step = _mm_set1_ps(4.f * ifx);
      for (; u + 4 <= last; u += 4, xcv = _mm_add_ps(xcv, x_step)) {
        const __m128 zc = _mm_loadu_ps(z_row + u), zr = _mm_loadu_ps(z_row + u + 1), zd = _mm_loadu_ps(z_next + u);
        const __m128 xr = _mm_add_ps(xcv, ifxv);
        const __m128 az = _mm_sub_ps(zd, zc), bz = _mm_sub_ps(zr, zc);
        const __m128 ax = _mm_mul_ps(xcv, az), ay = _mm_sub_ps(_mm_mul_ps(y1v, zd), _mm_mul_ps(y0v, zc));
        const __m128 bx = _mm_sub_ps(_mm_mul_ps(xr, zr), _mm_mul_ps(xcv, zc)), by = _mm_mul_ps(y0v, bz);
        const __m128 nx = _mm_sub_ps(_mm_mul_ps(ay, bz), _mm_mul_ps(az, by));
        const __m128 ny = _mm_sub_ps(_mm_mul_ps(az, bx), _mm_mul_ps(ax, bz));
        const __m128 nz = _mm_sub_ps(_mm_mul_ps(ax, by), _mm_mul_ps(ay, bx));
        const __m128 len2 = _mm_add_ps(_mm_add_ps(_mm_mul_ps(nx, nx), _mm_mul_ps(ny, ny)), _mm_mul_ps(nz, nz));
        const __m128 valid = _mm_and_ps(_mm_and_ps(_mm_cmpgt_ps(zc, zero), _mm_cmpgt_ps(zr, zero)),
                                        _mm_and_ps(_mm_cmpgt_ps(zd, zero), _mm_cmpgt_ps(len2, tiny)));
        if (_mm_movemask_ps(valid) == 0) continue;
        __m128 inv = _mm_div_ps(one, _mm_sqrt_ps(_mm_max_ps(len2, tiny)));
        const __m128 facing = _mm_add_ps(_mm_add_ps(_mm_mul_ps(nx, xcv), _mm_mul_ps(ny, y0v)), nz);
        inv = _mm_and_ps(valid, _mm_xor_ps(inv, _mm_and_ps(_mm_cmpgt_ps(facing, zero), sign)));
        alignas(16) float n[3][4];
        _mm_store_ps(n[0], _mm_mul_ps(nx, inv)), _mm_store_ps(n[1], _mm_mul_ps(ny, inv)), _mm_store_ps(n[2], _mm_mul_ps(nz, inv));
        for (int k = 0; k < 4; ++k)
          for (int a = 0; a < 3; ++a) n_row[3 * (u + k) + a] = n[a][k];
      }
#endif
      for (; u < last; ++u)
        normal((float(u) - cx) * ifx, (float(u + 1) - cx) * ifx, z_row[u], z_row[u + 1], z_next[u], &n_row[3 * u]);
    }
  });
}

}  // namespace

void OccupancyMap::render(const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out) const {
  renderImpl(*impl_, cam, T_KC, out, true);
}

void OccupancyMap::renderReference(const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out) const {
  renderImpl(*impl_, cam, T_KC, out, false);
}

}  // namespace fa::map
