// Ray casting of the occupancy map: depth, normals, colour and segment ids from any pose.
//
// Per view:
// 1. A view grid: the block-sized regions of the frustum's bounding box, each a block that
//    holds an occupied cell (with a 512-bit occupancy mask) or an empty region (free or
//    unknown), filled by one descent of the octree.
// 2. The fast path (render) marches no ray. Cells are disjoint boxes, so the first occupied
//    cell a ray's march meets is the occupied cell it enters first. The occupied cells that a
//    ray can meet first (the surface's first layer: collectCellBoxes) are rasterised into a
//    depth buffer with an exact slab test per pixel (rasterizeCells, SSE2), and each pixel's
//    winner gives the march's answer in closed form: the zero crossing between its sample and
//    that of the cell across its entry face (resolveRow / finishHit).
// 3. The reference (renderReference) marches every ray from the near plane through the grid
//    and the cells of surface blocks (Amanatides & Woo) to the first occupied cell, with the
//    same samples (RayCaster documents them). The tests require the two to agree (depth to
//    1e-4 m and id) on all but 1 in 10,000 pixels, and both to agree with an independent fine
//    march through the public point query.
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
    Eigen::Vector3i base;  ///< the block's min corner in grid voxel units (relative to lo)
    const std::uint32_t* ids;  ///< the block's surface attributes (null when it has none)
    const std::uint8_t* rgb;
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
          sf.base = (b.coord - lo) * kBlockSize;
          sf.ids = b.ids.empty() ? nullptr : b.ids.data(), sf.rgb = b.ids.empty() ? nullptr : b.rgb.data();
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
  const std::uint32_t* ids = nullptr;  ///< the block's segment ids and colours (null: none)
  const std::uint8_t* rgb = nullptr;
  std::size_t cell = 0;
};

/// A cell's sample along a ray: its mean log-odds, NaN when unobserved.
inline float sampleOf(const Cell& c) {
  const float occ = occOf(c), nan = std::numeric_limits<float>::quiet_NaN();
  return c.weight ? occ : nan;
}

/// Index (0, 1, 2) of the smallest of three values, without branches.
inline int argMin3(const float* v) {
  const int a = v[1] < v[0];
  return v[2] < v[a] ? 2 : a;
}
inline int argMax3(const float* v) {
  const int a = v[1] > v[0];
  return v[2] > v[a] ? 2 : a;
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
/// (the fast path, which resolves the crossing from the first cell, relies on it).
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
    // A ray that starts outside the grid (a camera outside the map's cube: the grid is
    // clipped to the map) starts where it enters the grid.
    float g_exit = t_end;
    for (int a = 0; a < 3; ++a) {
      const float size = float(g.dim[a] * kBlockSize);
      if (D[a] == 0) {
        if (!(Q[a] >= 0.f && Q[a] < size)) return false;
        continue;
      }
      const float t0 = -Q[a] / D[a], t1 = (size - Q[a]) / D[a];
      t_begin = std::max(t_begin, std::min(t0, t1)), g_exit = std::min(g_exit, std::max(t0, t1));
    }
    if (!(t_begin < g_exit)) return false;
    for (int a = 0; a < 3; ++a) {
      // On the grid's boundary, rounding may put the start just outside it.
      const float q = std::clamp(Q[a] + D[a] * t_begin, 0.f, float(g.dim[a] * kBlockSize) - 1e-3f);
      b[a] = int(q) / kBlockSize;      // q >= 0: truncation is floor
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
        hit.ids = blk.ids, hit.rgb = blk.rgb;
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

/// The view's geometry in grid voxel units (the frame of RayCaster: voxel coordinates relative
/// to the view grid's first region). Pixel (u, v)'s ray is q(t) = Q + D(u, v) t with
/// D(u, v) = D_0 + u D_u + v D_v and t its depth along the optical axis (camera z = 1), so a
/// point p projects through (u t, v t, t) = M^-1 (p - Q) with M = [D_u D_v D_0].
struct ViewRays {
  Eigen::Vector3f Q, D_0, D_u, D_v;
  Eigen::Matrix3f M_inv;
  float near = 0, far = 0;

  ViewRays(const OccupancyMap::Impl& m, const ViewGrid& g, const PinholeCamera& cam, const Transform& T_KC)
      : near(float(m.cfg.near_plane)), far(float(m.cfg.far_plane)) {
    Q = ((T_KC.translation() * m.inv_v).array() + double(m.half) - (g.lo * kBlockSize).cast<double>().array())
            .matrix()
            .cast<float>();
    const Eigen::Matrix3d R = T_KC.linear() * m.inv_v;
    const Eigen::Vector3d d0 = R * cam.ray(0, 0), du = R.col(0) / cam.fx, dv = R.col(1) / cam.fy;
    D_0 = d0.cast<float>(), D_u = du.cast<float>(), D_v = dv.cast<float>();
    Eigen::Matrix3d M;
    M << du, dv, d0;
    M_inv = M.inverse().cast<float>();
  }
  Eigen::Vector3f ray(int u, int v) const { return D_0 + D_u * float(u) + D_v * float(v); }
};

/// An occupied cell that some ray may meet first: its box in grid voxel units and where its
/// data is (surface index in the view grid << 9 | cell index at the block's scale).
struct CellBox {
  float lo[3];
  float size;
  std::uint32_t ref;
};
constexpr int kCellBits = 9;  // a block has at most 8^3 = 512 cells

/// Voxel offset of cell ci's min corner in a block at `scale` (cells x fastest), with shifts
/// (integer division by a variable cell count cost more than the rest of a pixel's work).
inline Eigen::Vector3i cellOffset(int ci, int scale) {
  const int bits = 3 - scale, mask = (1 << bits) - 1;
  return Eigen::Vector3i((ci & mask) << scale, ((ci >> bits) & mask) << scale, (ci >> (2 * bits)) << scale);
}
/// Index at `scale` of the cell holding voxel offset `local` (0..7 per axis) of a block.
inline int cellIndex(const Eigen::Vector3i& local, int scale) {
  const int bits = 3 - scale;
  return (local.x() >> scale) | ((local.y() >> scale) << bits) | ((local.z() >> scale) << (2 * bits));
}
inline int fastFloorF(float x) {
  const int i = int(x);
  return i - (x < float(i));
}

/// The region of the view grid holding voxel p (grid voxel units), or kUnknownRegion outside.
inline std::int32_t regionAt(const ViewGrid& g, const Eigen::Vector3i& p) {
  Eigen::Vector3i b;
  for (int a = 0; a < 3; ++a) {
    if (p[a] < 0) return kUnknownRegion;
    b[a] = p[a] / kBlockSize;
    if (b[a] >= g.dim[a]) return kUnknownRegion;
  }
  return g.region[std::size_t(b.x() + g.dim.x() * (b.y() + g.dim.y() * b.z()))];
}

/// The occupied cells of the view's surface blocks that a ray can meet first. A ray enters a
/// cell through a face that looks at the camera; when the cell across every such face is
/// occupied (a cell at the same or a coarser scale covers the face), the ray was in that cell
/// just before, which it met first. So the cell is left out unless it reaches the near plane
/// (a ray may start inside it). This leaves the surface's first layer of cells.
void collectCellBoxes(const OccupancyMap::Impl& m, const ViewGrid& g, const ViewRays& view, std::vector<CellBox>& out) {
  out.clear();
  const Eigen::Vector3f& Q = view.Q;
  const Eigen::RowVector3f depth_of = view.M_inv.row(2);  // depth (m) per voxel offset from Q
  // Is the cell covering the face next to voxel p (p outside this cell) occupied, at scale >= s?
  auto occludes = [&](const Eigen::Vector3i& p, int s) {
    const std::int32_t r = regionAt(g, p);
    if (r < 0) return false;
    const ViewGrid::Surface& sf = g.surface[std::size_t(r)];
    if (sf.scale < s) return false;  // finer cells: one of them may be free
    const int ci = cellIndex(p - sf.base, sf.scale);
    return ((sf.occupied[std::size_t(ci >> 6)] >> (ci & 63)) & 1) != 0;
  };
  for (std::size_t si = 0; si < g.surface.size(); ++si) {
    const ViewGrid::Surface& sf = g.surface[si];
    const int s = sf.scale, n = cellsPerEdge(s), cs = 1 << s;
    const Eigen::Vector3i& base = sf.base;
    const float half_diag = 0.87f * float(cs) * depth_of.norm();
    for (int w = 0; w < 8; ++w) {
      for (std::uint64_t bits = sf.occupied[std::size_t(w)]; bits != 0; bits &= bits - 1) {
        const int ci = w * 64 + __builtin_ctzll(bits);
        if (ci >= n * n * n) break;
        const Eigen::Vector3i lo = base + cellOffset(ci, s);
        const Eigen::Vector3f lo_f = lo.cast<float>();
        const float z_centre = depth_of.dot(lo_f + Eigen::Vector3f::Constant(0.5f * float(cs)) - Q);
        if (z_centre + half_diag < view.near || z_centre - half_diag > view.far) continue;  // out of range
        bool hidden = z_centre - half_diag > view.near;
        for (int a = 0; a < 3 && hidden; ++a) {
          Eigen::Vector3i p = lo;
          if (Q[a] < lo_f[a]) {
            p[a] -= 1;
          } else if (Q[a] > lo_f[a] + float(cs)) {
            p[a] += cs;
          } else {
            continue;  // inside this slab: no face on this axis looks at the camera
          }
          hidden = occludes(p, s);
        }
        if (hidden) continue;
        CellBox& box = out.emplace_back();
        box.lo[0] = lo_f.x(), box.lo[1] = lo_f.y(), box.lo[2] = lo_f.z();
        box.size = float(cs);
        box.ref = std::uint32_t(si) << kCellBits | std::uint32_t(ci);
      }
    }
  }
}

/// Per pixel, the nearest of the boxes its ray meets: the inverse of the depth where the ray
/// enters it (0: none) and its ref. Cells are disjoint boxes, so the first occupied cell of a
/// ray's march is the one it enters first: this is the march's answer without marching.
///
/// Each box is visited over the bounding rectangle of its projected corners (and of the
/// crossings of its edges with the near plane) with an exact slab test per pixel, four pixels
/// at a time with SSE2: the entry depth is the largest of the per-axis entry depths (and the
/// near plane), the exit the smallest of the exit depths, and 1 / t is affine in (u, v) for a
/// face, D_a(u, v) / (face_a - Q_a), so the loop needs no division. Writes rows
/// [row_lo, row_hi) (threads take bands of rows, each visiting every box).
void rasterizeCells(const std::vector<CellBox>& boxes, const ViewRays& view, int width, cv::Mat& inv_depth, cv::Mat& refs,
                    int row_lo, int row_hi) {
  for (int r = row_lo; r < row_hi; ++r) std::fill_n(inv_depth.ptr<float>(r), width, 0.f);
  const Eigen::Vector3f& Q = view.Q;
  const float near = view.near, far = view.far, inv_near = 1.f / near, inv_far = 1.f / far;
  const Eigen::Matrix3f& Mi = view.M_inv;
  for (const CellBox& box : boxes) {
    const float e = box.size;
    const Eigen::Vector3f c0 = Mi * (Eigen::Vector3f(box.lo[0], box.lo[1], box.lo[2]) - Q);
    const Eigen::Vector3f ex = Mi.col(0) * e, ey = Mi.col(1) * e, ez = Mi.col(2) * e;
    // Depth range of the corners: c0's, plus the negative (or positive) parts of the edges.
    const float z0 = c0.z() + std::min(ex.z(), 0.f) + std::min(ey.z(), 0.f) + std::min(ez.z(), 0.f);
    const float z1 = c0.z() + std::max(ex.z(), 0.f) + std::max(ey.z(), 0.f) + std::max(ez.z(), 0.f);
    if (z1 < near || z0 > far) continue;
    float u0 = std::numeric_limits<float>::infinity(), u1 = -u0, v0 = u0, v1 = -u0;
#if defined(__SSE2__)
    if (z0 >= near) {  // the common case: all eight corners in front, projected four at a time
      auto corners = [&](int a, __m128& lo4, __m128& hi4) {  // coordinate a of corners 0-3 and 4-7
        lo4 = _mm_add_ps(_mm_set1_ps(c0[a]), _mm_set_ps(ex[a] + ey[a], ey[a], ex[a], 0.f));
        hi4 = _mm_add_ps(lo4, _mm_set1_ps(ez[a]));
      };
      __m128 x0, x1, y0, y1, zl, zh;
      corners(0, x0, x1), corners(1, y0, y1), corners(2, zl, zh);
      const __m128 ul = _mm_div_ps(x0, zl), uh = _mm_div_ps(x1, zh), vl = _mm_div_ps(y0, zl), vh = _mm_div_ps(y1, zh);
      auto hmin = [](__m128 a) {
        a = _mm_min_ps(a, _mm_shuffle_ps(a, a, _MM_SHUFFLE(1, 0, 3, 2)));
        return _mm_cvtss_f32(_mm_min_ps(a, _mm_shuffle_ps(a, a, _MM_SHUFFLE(2, 3, 0, 1))));
      };
      auto hmax = [](__m128 a) {
        a = _mm_max_ps(a, _mm_shuffle_ps(a, a, _MM_SHUFFLE(1, 0, 3, 2)));
        return _mm_cvtss_f32(_mm_max_ps(a, _mm_shuffle_ps(a, a, _MM_SHUFFLE(2, 3, 0, 1))));
      };
      u0 = hmin(_mm_min_ps(ul, uh)), u1 = hmax(_mm_max_ps(ul, uh));
      v0 = hmin(_mm_min_ps(vl, vh)), v1 = hmax(_mm_max_ps(vl, vh));
    } else
#endif
    {
      std::array<Eigen::Vector3f, 8> c;
      for (int k = 0; k < 8; ++k)
        c[std::size_t(k)] = c0 + ((k & 1) ? ex : Eigen::Vector3f::Zero()) + ((k & 2) ? ey : Eigen::Vector3f::Zero()) +
                            ((k & 4) ? ez : Eigen::Vector3f::Zero());
      auto project = [&](const Eigen::Vector3f& p) {
        const float iz = 1.f / p.z(), u = p.x() * iz, v = p.y() * iz;
        u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
      };
      for (const auto& p : c)
        if (p.z() >= near) project(p);
      if (z0 < near) {
        static constexpr int kEdges[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7}, {0, 2}, {1, 3},
                                              {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
        for (const auto& ed : kEdges) {
          const Eigen::Vector3f &p = c[std::size_t(ed[0])], &q = c[std::size_t(ed[1])];
          if ((p.z() < near) != (q.z() < near)) project(p + (q - p) * ((near - p.z()) / (q.z() - p.z())));
        }
      }
    }
    // Nothing projected (rounding put every corner behind the near plane although the box
    // reaches it): nothing to draw. Clamped before the integer conversion.
    if (!(u0 <= u1 && v0 <= v1)) continue;
    u0 = std::max(u0, -2.f), u1 = std::min(u1, float(width) + 1), v0 = std::max(v0, -2.f), v1 = std::min(v1, float(row_hi) + 1);
    // The pixel centres (integer u, v) inside the projection, with a hundredth of a pixel of
    // margin for the rounding of the corners' projections (the slab test decides, exactly).
    const int cu0 = std::max(0, fastFloorF(u0 - 0.01f) + 1), cu1 = std::min(width - 1, fastFloorF(u1 + 0.01f));
    const int r0 = std::max(row_lo, fastFloorF(v0 - 0.01f) + 1), r1 = std::min(row_hi - 1, fastFloorF(v1 + 0.01f));
    if (cu0 > cu1 || r0 > r1) continue;
    // Per axis, the faces' inverse-depth coefficients [u, v, 1] / (face - Q_a): entry (camera
    // outside the slab only) and exit (the far face; inside the slab, whichever face the ray
    // heads for: the larger value).
    float en[3][3], ex0[3][3], ex1[3][3];
    int n_en = 0;
    for (int a = 0; a < 3; ++a) {
      const float lo = box.lo[a], hi = lo + e;
      auto coeff = [&](float face, float* out) {
        float d = face - Q[a];
        // Camera inside the slab, on a face's plane (a pose on a voxel boundary): infinite
        // coefficients would give NaN sums. The distance is kept off zero with the sign that
        // keeps the face on its side (lo behind, hi ahead), so rays heading out of the slab
        // get an infinite inverse exit (they leave at once) and the others a finite one.
        if (face == lo && !(Q[a] < lo)) d = std::min(d, -1e-20f);
        if (face == hi && !(Q[a] > hi)) d = std::max(d, 1e-20f);
        const float w = 1.f / d;
        out[0] = view.D_u[a] * w, out[1] = view.D_v[a] * w, out[2] = view.D_0[a] * w;
      };
      if (Q[a] < lo) {
        coeff(lo, en[n_en++]), coeff(hi, ex0[a]), coeff(hi, ex1[a]);
      } else if (Q[a] > hi) {
        coeff(hi, en[n_en++]), coeff(lo, ex0[a]), coeff(lo, ex1[a]);
      } else {
        coeff(lo, ex0[a]), coeff(hi, ex1[a]);
      }
    }
    for (int k = n_en; k < 3; ++k) en[k][0] = en[k][1] = 0, en[k][2] = inv_near;  // no constraint
    const std::int32_t ref = std::int32_t(box.ref);
    for (int r = r0; r <= r1; ++r) {
      float* row = inv_depth.ptr<float>(r);
      std::int32_t* ref_row = refs.ptr<std::int32_t>(r);
      const float fr = float(r);
      float e_base[3], x0_base[3], x1_base[3];
      for (int k = 0; k < 3; ++k) {
        e_base[k] = en[k][1] * fr + en[k][2];
        x0_base[k] = ex0[k][1] * fr + ex0[k][2];
        x1_base[k] = ex1[k][1] * fr + ex1[k][2];
      }
      int u = cu0;
#if defined(__SSE2__)
      const __m128 inv_near4 = _mm_set1_ps(inv_near), inv_far4 = _mm_set1_ps(inv_far);
      const __m128i ref4 = _mm_set1_epi32(ref);
      for (; u + 4 <= cu1 + 1; u += 4) {
        const __m128 fu = _mm_set_ps(float(u + 3), float(u + 2), float(u + 1), float(u));
        __m128 ie = inv_near4, ix = _mm_set1_ps(-std::numeric_limits<float>::infinity());
        for (int k = 0; k < 3; ++k) {
          ie = _mm_min_ps(ie, _mm_add_ps(_mm_mul_ps(_mm_set1_ps(en[k][0]), fu), _mm_set1_ps(e_base[k])));
          const __m128 a = _mm_add_ps(_mm_mul_ps(_mm_set1_ps(ex0[k][0]), fu), _mm_set1_ps(x0_base[k]));
          const __m128 b = _mm_add_ps(_mm_mul_ps(_mm_set1_ps(ex1[k][0]), fu), _mm_set1_ps(x1_base[k]));
          ix = _mm_max_ps(ix, _mm_max_ps(a, b));
        }
        // Hit: entry before exit (1 / entry >= 1 / exit), before the far plane, and nearer
        // than what the pixel has.
        const __m128 cur = _mm_loadu_ps(row + u);
        const __m128 take = _mm_and_ps(_mm_and_ps(_mm_cmpge_ps(ie, ix), _mm_cmpgt_ps(ie, inv_far4)), _mm_cmpgt_ps(ie, cur));
        if (_mm_movemask_ps(take) == 0) continue;
        _mm_storeu_ps(row + u, _mm_or_ps(_mm_and_ps(take, ie), _mm_andnot_ps(take, cur)));
        const __m128i take_i = _mm_castps_si128(take);
        __m128i* rp = reinterpret_cast<__m128i*>(ref_row + u);
        _mm_storeu_si128(rp, _mm_or_si128(_mm_and_si128(take_i, ref4), _mm_andnot_si128(take_i, _mm_loadu_si128(rp))));
      }
#endif
      for (; u <= cu1; ++u) {
        const float fu = float(u);
        float ie = inv_near, ix = -std::numeric_limits<float>::infinity();
        for (int k = 0; k < 3; ++k) {
          ie = std::min(ie, en[k][0] * fu + e_base[k]);
          ix = std::max({ix, ex0[k][0] * fu + x0_base[k], ex1[k][0] * fu + x1_base[k]});
        }
        if (ie >= ix && ie > inv_far && ie > row[u]) row[u] = ie, ref_row[u] = ref;
      }
    }
  }
}

/// A ray direction component, kept off zero: 1 / 0 would make a slab's entry 0 * inf = NaN
/// when the camera lies on the slab's plane; a tiny component gives 0 or a huge value.
inline float nonZero(float d) { return d == 0.f ? 1e-30f : d; }

/// The entry and exit depth of ray q(t) = Q + D t through the box [lo, lo + size]: per axis,
/// the slab's entry and exit (inv_d = 1 / D, infinite for a zero component), then the box's
/// entry is the last slab entry (its axis is the entry face's) and its exit the first slab exit.
/// Branch-free (min / max): this runs for every pixel.
struct Slab {
  float t_in[3];
  float enter, exit;
  int axis;
};
inline Slab slab(const Eigen::Vector3f& Q, const float* inv_d, const Eigen::Vector3f& lo, float size) {
  Slab s;
  float t_out[3];
  for (int a = 0; a < 3; ++a) {
    const float t0 = (lo[a] - Q[a]) * inv_d[a], t1 = (lo[a] + size - Q[a]) * inv_d[a];
    s.t_in[a] = std::min(t0, t1), t_out[a] = std::max(t0, t1);
  }
  s.axis = argMax3(s.t_in);
  s.enter = s.t_in[s.axis];
  s.exit = std::min(t_out[0], std::min(t_out[1], t_out[2]));
  return s;
}

/// The march's samples before a ray's first occupied cell is entered (RayCaster::cast
/// documents them): the previous segment's sample and depth. That segment is the cell across
/// the entry face (at its own block's scale) or an empty region; none when the ray starts in
/// the cell (prev stays unknown). c is the ray's slab through the cell (ci of surface sf, at
/// offset in its block), D its direction and inv_d = 1 / D.
inline void previousSample(const ViewGrid& g, const ViewRays& view, const Eigen::Vector3f& D, const float* inv_d,
                           const Slab& c, const ViewGrid::Surface& sf, int ci, const Eigen::Vector3i& offset, float& prev,
                           float& prev_t) {
  prev = std::numeric_limits<float>::quiet_NaN(), prev_t = std::max(c.enter, view.near);
  if (!(c.enter > view.near)) return;  // the ray starts in the cell
  const int s = sf.scale, cs = 1 << s;
  const int a = c.axis, back = D[a] > 0 ? -1 : 1;  // towards the neighbour
  const int n_off = offset[a] + (back < 0 ? -1 : cs);
  if (unsigned(n_off) < unsigned(kBlockSize)) {
    // In the same block, at the same scale: the cell one step back on axis a, whose slabs on
    // the other axes are this cell's (its entry is the later of those and its own on a).
    static constexpr int kStride[4][3] = {{1, 8, 64}, {1, 4, 16}, {1, 2, 4}, {1, 1, 1}};
    static constexpr int kOther[3][2] = {{1, 2}, {0, 2}, {0, 1}};
    prev = sampleOf(sf.cells[ci + back * kStride[s][a]]);
    const float n_enter =
        std::max(c.enter - float(cs) * std::abs(inv_d[a]), std::max(c.t_in[kOther[a][0]], c.t_in[kOther[a][1]]));
    prev_t = 0.5f * (std::max(n_enter, view.near) + c.enter);
    return;
  }
  // In the next region, found through the grid: a block of any scale, or an empty region
  // (sampled at its exit, which is this cell's entry).
  const Eigen::Vector3i lo = sf.base + offset;
  Eigen::Vector3i p;
  for (int k = 0; k < 3; ++k) p[k] = std::clamp(fastFloorF(view.Q[k] + D[k] * c.enter), lo[k], lo[k] + cs - 1);
  p[a] = lo[a] + (back < 0 ? -1 : cs);
  const std::int32_t r = regionAt(g, p);
  if (r == kFreeRegion) {
    prev = -1.f;
  } else if (r >= 0) {
    const ViewGrid::Surface& nb = g.surface[std::size_t(r)];
    const int nci = cellIndex(p - nb.base, nb.scale);
    prev = sampleOf(nb.cells[nci]);
    const Slab pc = slab(view.Q, inv_d, (nb.base + cellOffset(nci, nb.scale)).cast<float>(), float(1 << nb.scale));
    prev_t = 0.5f * (std::max(pc.enter, view.near) + c.enter);
  }
}

/// The surface's depth: the zero crossing of the occupancy between the previous sample and the
/// cell's (at the middle of the ray's segment in it), or the cell's entry when the previous
/// sample is unknown (RayCaster::traverseBlock, the same operations in the same order).
inline float crossing(float prev, float prev_t, float occ, float t_enter, float t_mid) {
  return prev <= 0 ? prev_t + (t_mid - prev_t) * (prev / (prev - occ)) : t_enter;
}

/// The march's answer for a ray whose first occupied cell is known (ref), with its slab c
/// through the cell (D its direction, inv_d = 1 / D).
bool finishHit(const ViewGrid& g, const ViewRays& view, const Eigen::Vector3f& D, const float* inv_d, const Slab& c,
               std::uint32_t ref, Hit& hit) {
  if (!(c.enter < view.far)) return false;
  const ViewGrid::Surface& sf = g.surface[ref >> kCellBits];
  const int ci = int(ref & ((1u << kCellBits) - 1));
  float prev, prev_t;
  previousSample(g, view, D, inv_d, c, sf, ci, cellOffset(ci, sf.scale), prev, prev_t);
  const float t_enter = std::max(c.enter, view.near);
  hit.depth = crossing(prev, prev_t, occOf(sf.cells[ci]), t_enter, 0.5f * (t_enter + std::min(c.exit, view.far)));
  hit.ids = sf.ids, hit.rgb = sf.rgb;
  hit.cell = std::size_t(ci);
  return true;
}

/// The hit cell's box of a ref, in grid voxel units.
inline Eigen::Vector3i cellLo(const ViewGrid& g, std::uint32_t ref, int& size) {
  const ViewGrid::Surface& sf = g.surface[ref >> kCellBits];
  size = 1 << sf.scale;
  return sf.base + cellOffset(int(ref & ((1u << kCellBits) - 1)), sf.scale);
}

bool resolveHit(const ViewGrid& g, const ViewRays& view, const Eigen::Vector3f& D, std::uint32_t ref, Hit& hit) {
  int cs = 1;
  const Eigen::Vector3i lo = cellLo(g, ref, cs);
  float inv_d[3];
  for (int a = 0; a < 3; ++a) inv_d[a] = 1.f / nonZero(D[a]);
  return finishHit(g, view, D, inv_d, slab(view.Q, inv_d, lo.cast<float>(), float(cs)), ref, hit);
}

/// Writes a hit's depth, id and colour (kNoId and black for a map without them).
inline void writeHit(const Hit& hit, float& depth, std::uint32_t& id, std::uint8_t* bgr) {
  depth = hit.depth;
  if (hit.ids) {
    id = hit.ids[hit.cell];
    const std::uint8_t* c = hit.rgb + 3 * hit.cell;
    bgr[0] = c[0], bgr[1] = c[1], bgr[2] = c[2];
  } else {
    id = kNoId;
  }
}

#if defined(__SSE2__)
/// Four floats written one at a time, as a vector: loading them with one 16-byte load would
/// stall on store forwarding (the four stores cannot forward to one load).
inline __m128 load4(const float* p) { return _mm_set_ps(p[3], p[2], p[1], p[0]); }
#endif

/// One row of the fast path (every output pixel written): the hit cells' slabs four pixels at
/// a time with SSE2 (the same min / max as slab()), then finishHit per hit pixel.
void resolveRow(const ViewGrid& g, const ViewRays& view, int row, int width, const float* inv_row, const std::int32_t* ref_row,
                float* depth_row, std::uint8_t* colour_row, std::uint32_t* seg_row) {
  int u = 0;
#if defined(__SSE2__)
  const Eigen::Vector3f D_row = view.D_0 + view.D_v * float(row);
  __m128 Q4[3], D_row4[3], D_u4[3];
  for (int a = 0; a < 3; ++a) Q4[a] = _mm_set1_ps(view.Q[a]), D_row4[a] = _mm_set1_ps(D_row[a]), D_u4[a] = _mm_set1_ps(view.D_u[a]);
  const __m128 zero = _mm_setzero_ps(), one = _mm_set1_ps(1.f), half = _mm_set1_ps(0.5f), tiny4 = _mm_set1_ps(1e-30f);
  const __m128 near4 = _mm_set1_ps(view.near), far4 = _mm_set1_ps(view.far), block4 = _mm_set1_ps(float(kBlockSize));
  const __m128 all_ones = _mm_castsi128_ps(_mm_set1_epi32(-1)), sign_bit = _mm_set1_ps(-0.f);
  const __m128i not_mapped = _mm_set1_epi32(std::int32_t(kNotMapped));
  // Lane masks by movemask value.
  static const __m128i valid4[16] = {
      _mm_set_epi32(0, 0, 0, 0),    _mm_set_epi32(0, 0, 0, -1),    _mm_set_epi32(0, 0, -1, 0),    _mm_set_epi32(0, 0, -1, -1),
      _mm_set_epi32(0, -1, 0, 0),   _mm_set_epi32(0, -1, 0, -1),   _mm_set_epi32(0, -1, -1, 0),   _mm_set_epi32(0, -1, -1, -1),
      _mm_set_epi32(-1, 0, 0, 0),   _mm_set_epi32(-1, 0, 0, -1),   _mm_set_epi32(-1, 0, -1, 0),   _mm_set_epi32(-1, 0, -1, -1),
      _mm_set_epi32(-1, -1, 0, 0),  _mm_set_epi32(-1, -1, 0, -1),  _mm_set_epi32(-1, -1, -1, 0),  _mm_set_epi32(-1, -1, -1, -1)};
  for (; u + 4 <= width; u += 4) {
    const int mask = _mm_movemask_ps(_mm_cmpgt_ps(_mm_loadu_ps(inv_row + u), zero));
    if (mask == 0) {  // no surface on these four rays
      _mm_storeu_ps(depth_row + u, zero);
      _mm_storeu_si128(reinterpret_cast<__m128i*>(seg_row + u), not_mapped);
      std::fill_n(colour_row + 3 * u, 12, std::uint8_t(0));
      continue;
    }
    alignas(16) float lo[3][4], off[3][4], size[4], occ[4], prev[4], prev_t[4];
    const ViewGrid::Surface* sfs[4];
    int cis[4];
    for (int k = 0; k < 4; ++k) {
      const std::uint32_t ref = (mask >> k) & 1 ? std::uint32_t(ref_row[u + k]) : std::uint32_t(ref_row[u + __builtin_ctz(unsigned(mask))]);
      sfs[k] = &g.surface[ref >> kCellBits];
      cis[k] = int(ref & ((1u << kCellBits) - 1));
      const Eigen::Vector3i o = cellOffset(cis[k], sfs[k]->scale), l = sfs[k]->base + o;
      lo[0][k] = float(l.x()), lo[1][k] = float(l.y()), lo[2][k] = float(l.z()), size[k] = float(1 << sfs[k]->scale);
      off[0][k] = float(o.x()), off[1][k] = float(o.y()), off[2][k] = float(o.z());
      occ[k] = occOf(sfs[k]->cells[cis[k]]);
    }
    const __m128 fu = _mm_set_ps(float(u + 3), float(u + 2), float(u + 1), float(u)), size4 = load4(size);
    alignas(16) float d[3][4], inv_d[3][4], t_in[3][4], t_out[3][4];
    for (int a = 0; a < 3; ++a) {
      __m128 da = _mm_add_ps(D_row4[a], _mm_mul_ps(D_u4[a], fu));
      da = _mm_or_ps(da, _mm_and_ps(_mm_cmpeq_ps(da, zero), tiny4));  // as nonZero()
      const __m128 ia = _mm_div_ps(one, da);
      const __m128 t0 = _mm_mul_ps(_mm_sub_ps(load4(lo[a]), Q4[a]), ia);
      const __m128 t1 = _mm_mul_ps(_mm_sub_ps(_mm_add_ps(load4(lo[a]), size4), Q4[a]), ia);
      _mm_store_ps(d[a], da), _mm_store_ps(inv_d[a], ia);
      _mm_store_ps(t_in[a], _mm_min_ps(t0, t1)), _mm_store_ps(t_out[a], _mm_max_ps(t0, t1));
    }
    const __m128 enter = _mm_max_ps(_mm_load_ps(t_in[0]), _mm_max_ps(_mm_load_ps(t_in[1]), _mm_load_ps(t_in[2])));
    const __m128 exit = _mm_min_ps(_mm_load_ps(t_out[0]), _mm_min_ps(_mm_load_ps(t_out[1]), _mm_load_ps(t_out[2])));
    const int valid = mask & _mm_movemask_ps(_mm_cmplt_ps(enter, far4));
    // The previous sample in the common case with SSE2: the entry axis (argMax3's choice, as
    // masks), the neighbour one cell back on it in the same block (same scale) and its entry
    // depth; previousSample per lane for the others (another block, or the ray starts inside).
    const __m128 tx = _mm_load_ps(t_in[0]), ty = _mm_load_ps(t_in[1]), tz = _mm_load_ps(t_in[2]);
    const __m128 gy = _mm_cmpgt_ps(ty, tx), mz = _mm_cmpgt_ps(tz, _mm_max_ps(tx, ty));
    const __m128 my = _mm_andnot_ps(mz, gy), mx = _mm_andnot_ps(mz, _mm_andnot_ps(gy, all_ones));
    auto sel = [&](__m128 x, __m128 y, __m128 z) {
      return _mm_or_ps(_mm_and_ps(mx, x), _mm_or_ps(_mm_and_ps(my, y), _mm_and_ps(mz, z)));
    };
    const __m128 d_a = sel(_mm_load_ps(d[0]), _mm_load_ps(d[1]), _mm_load_ps(d[2]));
    const __m128 inv_a = _mm_andnot_ps(sign_bit, sel(_mm_load_ps(inv_d[0]), _mm_load_ps(inv_d[1]), _mm_load_ps(inv_d[2])));
    const __m128 off_a = sel(load4(off[0]), load4(off[1]), load4(off[2]));
    const __m128 back_lo = _mm_cmpgt_ps(d_a, zero);  // the neighbour is on the low side
    const __m128 n_off = _mm_or_ps(_mm_and_ps(back_lo, _mm_sub_ps(off_a, one)), _mm_andnot_ps(back_lo, _mm_add_ps(off_a, size4)));
    const __m128 starts_before = _mm_cmpgt_ps(enter, near4);
    const int in_block = _mm_movemask_ps(
        _mm_and_ps(starts_before, _mm_and_ps(_mm_cmpge_ps(n_off, zero), _mm_cmplt_ps(n_off, block4))));
    const __m128 other = sel(_mm_max_ps(ty, tz), _mm_max_ps(tx, tz), _mm_max_ps(tx, ty));
    const __m128 n_enter = _mm_max_ps(_mm_sub_ps(enter, _mm_mul_ps(size4, inv_a)), other);
    _mm_store_ps(prev_t, _mm_mul_ps(half, _mm_add_ps(_mm_max_ps(n_enter, near4), enter)));
    const int ax_y = _mm_movemask_ps(my), ax_z = _mm_movemask_ps(mz), lo_side = _mm_movemask_ps(back_lo);
    const int before = _mm_movemask_ps(starts_before);
    static constexpr int kStride[4][3] = {{1, 8, 64}, {1, 4, 16}, {1, 2, 4}, {1, 1, 1}};
    for (int k = 0; k < 4; ++k) {
      const ViewGrid::Surface& sf = *sfs[k];
      if ((in_block >> k) & 1) {
        const int a = (ax_z >> k) & 1 ? 2 : (ax_y >> k) & 1;
        prev[k] = sampleOf(sf.cells[cis[k] + ((lo_side >> k) & 1 ? -1 : 1) * kStride[sf.scale][a]]);
      } else if ((before >> k) & 1) {
        // In the next region: an empty one, a block at the same scale (the same-scale entry
        // above holds), or at another scale (previousSample).
        const int a = (ax_z >> k) & 1 ? 2 : (ax_y >> k) & 1;
        Eigen::Vector3i p = sf.base + cellOffset(cis[k], sf.scale);
        p[a] += (lo_side >> k) & 1 ? -1 : 1 << sf.scale;
        const std::int32_t r = regionAt(g, p);
        if (r < 0) {
          prev[k] = r == kFreeRegion ? -1.f : std::numeric_limits<float>::quiet_NaN();
          prev_t[k] = t_in[a][k];  // the region's exit: this cell's entry
          continue;
        }
        const ViewGrid::Surface& nb = g.surface[std::size_t(r)];
        if (nb.scale == sf.scale) {
          prev[k] = sampleOf(nb.cells[cellIndex(p - nb.base, nb.scale)]);
          continue;
        }
        Slab c;
        for (int a = 0; a < 3; ++a) c.t_in[a] = t_in[a][k];
        c.axis = argMax3(c.t_in);
        c.enter = c.t_in[c.axis];
        const float id[3] = {inv_d[0][k], inv_d[1][k], inv_d[2][k]};
        previousSample(g, view, Eigen::Vector3f(d[0][k], d[1][k], d[2][k]), id, c, sf, cis[k], cellOffset(cis[k], sf.scale),
                       prev[k], prev_t[k]);
      } else {
        prev[k] = std::numeric_limits<float>::quiet_NaN();  // the ray starts in the cell
      }
    }
    const __m128 t_enter = _mm_max_ps(enter, near4), t_mid = _mm_mul_ps(half, _mm_add_ps(t_enter, _mm_min_ps(exit, far4)));
    const __m128 p = load4(prev), pt = load4(prev_t);
    const __m128 z = _mm_add_ps(pt, _mm_mul_ps(_mm_sub_ps(t_mid, pt), _mm_div_ps(p, _mm_sub_ps(p, load4(occ)))));
    const __m128 known = _mm_cmple_ps(p, zero);
    _mm_storeu_ps(depth_row + u, _mm_and_ps(_mm_castsi128_ps(valid4[valid]),
                                            _mm_or_ps(_mm_and_ps(known, z), _mm_andnot_ps(known, t_enter))));
    for (int k = 0; k < 4; ++k) {
      std::uint8_t* bgr = colour_row + 3 * (u + k);
      if ((valid >> k) & 1 && sfs[k]->ids) {
        seg_row[u + k] = sfs[k]->ids[cis[k]];
        const std::uint8_t* c = sfs[k]->rgb + 3 * cis[k];
        bgr[0] = c[0], bgr[1] = c[1], bgr[2] = c[2];
      } else {
        seg_row[u + k] = (valid >> k) & 1 ? kNoId : kNotMapped;
        bgr[0] = bgr[1] = bgr[2] = 0;
      }
    }
  }
#endif
  Hit hit;
  for (; u < width; ++u) {
    depth_row[u] = 0.f, seg_row[u] = kNotMapped;
    std::fill_n(colour_row + 3 * u, 3, std::uint8_t(0));
    if (inv_row[u] > 0.f && resolveHit(g, view, view.ray(u, row), std::uint32_t(ref_row[u]), hit))
      writeHit(hit, depth_row[u], seg_row[u], &colour_row[3 * u]);
  }
}

void renderImpl(const OccupancyMap::Impl& m, const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out,
                bool fast) {
  out.depth.create(cam.height, cam.width, CV_32FC1);
  out.normals.create(cam.height, cam.width, CV_32FC3);
  out.colour.create(cam.height, cam.width, CV_8UC3);
  out.segments.create(cam.height, cam.width, CV_32SC1);
  const double near = m.cfg.near_plane, far = m.cfg.far_plane;
  // Kept between calls, one image per calling thread. The workers below must read the
  // caller's image through this reference: naming a thread_local inside the parallel body
  // would give each worker its own (empty) instance.
  thread_local cv::Mat inv_depth_storage, refs_storage;
  thread_local ViewGrid grid_storage;
  thread_local std::vector<CellBox> boxes_storage;
  cv::Mat &inv_depth = inv_depth_storage, &refs = refs_storage;
  ViewGrid& grid = grid_storage;
  std::vector<CellBox>& boxes = boxes_storage;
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
  const ViewRays view(m, grid, cam, T_KC);
  // A ref packs the surface index above the cell bits: a (huge) view with more surface blocks
  // than that takes the reference path.
  if (grid.surface.size() >= (std::size_t(1) << (32 - kCellBits))) fast = false;
  if (fast) {
    collectCellBoxes(m, grid, view, boxes);
    inv_depth.create(cam.height, cam.width, CV_32FC1);
    refs.create(cam.height, cam.width, CV_32SC1);
    // Bands of rows, each thread visiting every box for its band: few and large (the box set-up
    // is repeated per band).
    const int workers = threads > 0 ? threads : tbb::this_task_arena::max_concurrency();
    const int band = (cam.height + std::max(1, workers) - 1) / std::max(1, workers);
    parallelRows(band, [&](int r0, int r1) { rasterizeCells(boxes, view, cam.width, inv_depth, refs, r0, r1); });
  }
  const RayCaster caster(m, grid, T_KC.translation());
  auto rows = [&](int r0, int r1) {
    for (int row = r0; row < r1; ++row) {
      float* depth_row = out.depth.ptr<float>(row);
      auto* colour_row = out.colour.ptr<std::uint8_t>(row);
      auto* seg_row = reinterpret_cast<std::uint32_t*>(out.segments.ptr<std::int32_t>(row));
      if (fast) {
        resolveRow(grid, view, row, cam.width, inv_depth.ptr<float>(row), refs.ptr<std::int32_t>(row), depth_row, colour_row,
                   seg_row);
        continue;
      }
      std::fill_n(depth_row, cam.width, 0.f);
      std::fill_n(colour_row, 3 * cam.width, std::uint8_t(0));
      std::fill_n(seg_row, cam.width, kNotMapped);
      Hit hit;
      for (int u = 0; u < cam.width; ++u)
        if (caster.cast(view.ray(u, row), float(near), float(far), hit))
          writeHit(hit, depth_row[u], seg_row[u], &colour_row[3 * u]);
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
