// Ray casting of the occupancy map: depth, normals, colour and segment ids from any pose.
//
// Every ray is marched through the octree (skipping empty octants whole, cell-exact
// Amanatides-Woo traversal inside blocks) to the first occupied cell; the zero crossing of
// the occupancy is interpolated between that cell's sample and the previous one.
//
// Fast path: most of a ray's length lies in free or unknown space before the surface. The
// blocks that hold an occupied cell are projected once per view into a grid of 8x8-pixel
// tiles, each tile keeping the nearest and farthest depth of the surface blocks whose
// projection overlaps it. A pixel's ray starts at its tile's nearest depth (less one voxel,
// so that the cell in front of the surface is sampled for the interpolation) and stops at
// the farthest: the bound is conservative (perspective projection maps a box to the convex
// hull of its projected corners), so the first occupied cell is the same as from the near
// plane. Pixels of tiles without surface blocks are empty at once. renderReference() marches
// every ray from the near plane to the far plane; the tests compare the two.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "fa/map/map_impl.hpp"

namespace fa::map {
namespace {

// Ray parameter at which the ray o + t d leaves the axis-aligned cube [lo, lo + size);
// inv_d = 1 / d per component (0 for a zero component, which never limits).
double exitT(const Vec3& o, const Vec3& inv_d, const Vec3& lo, double size) {
  double t = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (inv_d[a] > 0) t = std::min(t, (lo[a] + size - o[a]) * inv_d[a]);
    else if (inv_d[a] < 0) t = std::min(t, (lo[a] - o[a]) * inv_d[a]);
  }
  return t;
}

struct Hit {
  float depth = 0;
  const Block* block = nullptr;
  std::size_t cell = 0;
};

/// Marches the ray o + t d (d with camera z = 1, so t is the depth along the optical axis)
/// from t_begin to t_end; returns the first zero crossing into an occupied cell.
bool castRay(const OccupancyMap::Impl& m, const Vec3& o, const Vec3& d, double t_begin, double t_end, Hit& hit) {
  const double v = m.v, t_near = m.cfg.near_plane;
  const double eps = 1e-3 * v;  // past an octant's exit face, so the next lookup lands in the next octant
  Vec3 inv_d;
  for (int a = 0; a < 3; ++a) inv_d[a] = std::abs(d[a]) > 1e-12 ? 1.0 / d[a] : 0.0;
  // The largest ancestor of node ni (ni included) that holds no occupied cell: a ray can skip
  // it whole (its max field covers every observed cell below; unknown space has no surface).
  auto climbEmpty = [&](std::int32_t ni) {
    while (m.nodes[std::size_t(ni)].parent >= 0 && m.nodes[std::size_t(m.nodes[std::size_t(ni)].parent)].max_field <= 0)
      ni = m.nodes[std::size_t(ni)].parent;
    return ni;
  };
  constexpr float kUnknown = std::numeric_limits<float>::quiet_NaN();
  double t = t_begin, prev_t = t_begin;
  float prev = kUnknown;  // the last sample (mean log-odds), NaN when unknown
  // A skipped region is summarised by one sample at its exit face: the interpolation of a
  // crossing right behind it then spans a fraction of a cell, not the whole region.
  auto skipTo = [&](double t_exit, float sample) {
    t = std::max(t, t_exit);
    prev = sample, prev_t = t;
    t += eps;
  };
  std::int32_t node_hint = 0;  // the last node visited: the next one is close in the tree
  while (t < t_end) {
    const Vec3 p = o + d * t;
    const Eigen::Vector3i vox = m.voxelIndex(p);
    if (!m.inside(vox)) return false;
    const Block* b = m.findBlock(vox);
    if (!b) {
      // Skip the whole empty (free or unknown) octant the point lies in.
      node_hint = m.deepestNodeFrom(node_hint, vox);
      const Node& n = m.nodes[std::size_t(node_hint)];
      if (n.max_field <= 0) {  // nothing occupied anywhere in this node: skip the largest such ancestor
        const Node& tn = m.nodes[std::size_t(climbEmpty(node_hint))];
        skipTo(exitT(o, inv_d, m.voxelCorner(tn.corner), tn.size * v), tn.observed ? -1.f : kUnknown);
        continue;
      }
      Eigen::Vector3i corner = n.corner;
      int size = n.size;
      float sample = n.data.weight ? occOf(n.data) : kUnknown;
      if (n.hasChildren()) {  // the missing child octant is unknown
        size = n.size / 2;
        const Eigen::Vector3i rel = vox - n.corner;
        corner += Eigen::Vector3i((rel.x() >= size) * size, (rel.y() >= size) * size, (rel.z() >= size) * size);
        sample = kUnknown;
      }
      skipTo(exitT(o, inv_d, m.voxelCorner(corner), size * v), sample);
      continue;
    }
    node_hint = b->parent;
    const Vec3 block_lo = m.voxelCorner(b->coord * kBlockSize);
    if (b->max_field <= 0) {  // nothing occupied inside: skip the block, or a larger empty ancestor
      const float sample = b->observed ? -1.f : kUnknown;
      if (m.nodes[std::size_t(b->parent)].max_field <= 0) {
        const Node& tn = m.nodes[std::size_t(climbEmpty(b->parent))];
        skipTo(exitT(o, inv_d, m.voxelCorner(tn.corner), tn.size * v), sample);
      } else {
        skipTo(exitT(o, inv_d, block_lo, kBlockSize * v), sample);
      }
      continue;
    }
    // Cell-exact traversal of the block (Amanatides & Woo): each cell is sampled once, at
    // the middle of the ray's segment inside it; the zero crossing is interpolated between
    // consecutive samples.
    const int s = b->scale, nc = cellsPerEdge(s);
    const double cell = v * (1 << s);
    const Eigen::Vector3i lv = vox - b->coord * kBlockSize;
    Eigen::Vector3i c(std::clamp(lv.x(), 0, kBlockSize - 1) >> s, std::clamp(lv.y(), 0, kBlockSize - 1) >> s,
                      std::clamp(lv.z(), 0, kBlockSize - 1) >> s);
    Eigen::Vector3i step;
    Vec3 t_max, t_delta;
    for (int a = 0; a < 3; ++a) {
      step[a] = d[a] > 0 ? 1 : (d[a] < 0 ? -1 : 0);
      if (step[a] == 0) {
        t_max[a] = t_delta[a] = std::numeric_limits<double>::infinity();
        continue;
      }
      const double boundary = block_lo[a] + (c[a] + (step[a] > 0 ? 1 : 0)) * cell;
      t_max[a] = (boundary - o[a]) * inv_d[a];
      t_delta[a] = cell * std::abs(inv_d[a]);
    }
    // The first cell is entered where the ray crosses its last boundary (or at the near
    // plane): the same sample point whether the march started in front of the block or not.
    double t_enter = t_near;
    for (int a = 0; a < 3; ++a)
      if (step[a] != 0) t_enter = std::max(t_enter, t_max[a] - t_delta[a]);
    t_enter = std::min(t_enter, t);
    double t_leave = t;
    while (t_enter < t_end) {
      int axis = 0;
      if (t_max[1] < t_max[axis]) axis = 1;
      if (t_max[2] < t_max[axis]) axis = 2;
      t_leave = std::max(t_max[axis], t_enter);
      const double t_mid = 0.5 * (t_enter + std::min(t_leave, t_end));
      const std::size_t ci = b->index(c.x(), c.y(), c.z());
      const Cell& cc = b->cells[ci];
      const float occ = cc.weight ? occOf(cc) : kUnknown;
      if (occ > 0) {  // the first occupied cell along the ray is the surface
        // Interpolate the zero crossing when the previous sample was observed and not
        // occupied; coming from unknown space, the cell entry is the best estimate.
        const double th = prev <= 0 ? prev_t + (t_mid - prev_t) * double(prev / (prev - occ)) : t_enter;
        hit.depth = float(th);
        hit.block = b;
        hit.cell = ci;
        return true;
      }
      prev = occ, prev_t = t_mid;
      c[axis] += step[axis];
      if (c[axis] < 0 || c[axis] >= nc) break;  // left the block
      t_max[axis] += t_delta[axis];
      t_enter = t_leave;
    }
    t = std::max(t, t_leave + eps);
  }
  return false;
}

/// Per pixel, a lower bound of the depth at which its ray can first meet a block that holds an
/// occupied cell (+inf: it meets none). Each such block is projected (clipped at the near
/// plane), the convex hull of its projected corners is scan-converted with half a pixel of
/// margin, and the covered pixels keep the minimum of the block's nearest depth.
void surfaceBounds(const OccupancyMap::Impl& m, const PinholeCamera& cam, const Transform& T_KC, cv::Mat& bound) {
  bound.create(cam.height, cam.width, CV_32FC1);
  bound.setTo(std::numeric_limits<float>::infinity());
  const Eigen::Matrix3d R_CK = T_KC.linear().transpose();
  const Vec3 t_CK = -R_CK * T_KC.translation();
  const Eigen::Matrix3d R_KC = T_KC.linear();
  const Vec3 o_K = T_KC.translation();
  const double near = m.cfg.near_plane, far = m.cfg.far_plane, edge = kBlockSize * m.v;
  static constexpr int kEdges[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7}, {0, 2}, {1, 3},
                                        {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
  std::array<Eigen::Vector2d, 20> pts;
  std::array<Eigen::Vector2d, 41> hull;
  // One box (min corner lo_K, edge e) at a time.
  auto fillBox = [&](const Vec3& lo_K, double e) {
    const Vec3 lo_C = R_CK * lo_K + t_CK;
    std::array<Vec3, 8> c;
    double z0 = std::numeric_limits<double>::infinity(), z1 = -z0;
    for (int k = 0; k < 8; ++k) {
      c[std::size_t(k)] = lo_C + R_CK.col(0) * (e * (k & 1)) + R_CK.col(1) * (e * ((k >> 1) & 1)) +
                          R_CK.col(2) * (e * ((k >> 2) & 1));
      z0 = std::min(z0, c[std::size_t(k)].z()), z1 = std::max(z1, c[std::size_t(k)].z());
    }
    if (z1 < near || z0 > far) return;
    // The part of the box in front of the near plane: its corners there and the crossings
    // of its edges with the plane, projected.
    int n = 0;
    auto project = [&](const Vec3& p) { pts[std::size_t(n++)] = {cam.fx * p.x() / p.z() + cam.cx, cam.fy * p.y() / p.z() + cam.cy}; };
    for (const auto& p : c)
      if (p.z() >= near) project(p);
    if (z0 < near)
      for (const auto& e : kEdges) {
        const Vec3 &p = c[std::size_t(e[0])], &q = c[std::size_t(e[1])];
        if ((p.z() < near) != (q.z() < near)) project(p + (q - p) * ((near - p.z()) / (q.z() - p.z())));
      }
    // Convex hull (Andrew's monotone chain), counter-clockwise in image coordinates.
    std::sort(pts.begin(), pts.begin() + n, [](const auto& a, const auto& b) { return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y()); });
    auto cross = [](const Eigen::Vector2d& o, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
      return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
    };
    int h = 0;
    for (int i = 0; i < n; ++i) {
      while (h >= 2 && cross(hull[std::size_t(h - 2)], hull[std::size_t(h - 1)], pts[std::size_t(i)]) <= 0) --h;
      hull[std::size_t(h++)] = pts[std::size_t(i)];
    }
    for (int i = n - 2, lower = h + 1; i >= 0; --i) {
      while (h >= lower && cross(hull[std::size_t(h - 2)], hull[std::size_t(h - 1)], pts[std::size_t(i)]) <= 0) --h;
      hull[std::size_t(h++)] = pts[std::size_t(i)];
    }
    if (h > 1) --h;  // the last point repeats the first
    double vmin = hull[0].y(), vmax = vmin;
    for (int i = 1; i < h; ++i) vmin = std::min(vmin, hull[std::size_t(i)].y()), vmax = std::max(vmax, hull[std::size_t(i)].y());
    const int r0 = std::max(0, int(std::ceil(vmin - 0.5))), r1 = std::min(cam.height - 1, int(std::floor(vmax + 0.5)));
    // Exact entry depth of a pixel's ray into the box: t = max over the axes whose slab the
    // camera is outside of, t_a = (face_a - o_a) / d_a(u, v); 1 / t_a is affine in (u, v),
    // so the pixel loop adds three increments and divides once.
    double A[3], B[3], C[3];
    int na = 0;
    for (int a = 0; a < 3; ++a) {
      const double lo = lo_K[a], hi = lo + e;
      if (o_K[a] >= lo && o_K[a] <= hi) continue;  // inside the slab: no constraint
      const double w = 1.0 / ((o_K[a] < lo ? lo : hi) - o_K[a]);
      A[na] = R_KC(a, 0) / cam.fx * w;
      B[na] = R_KC(a, 1) / cam.fy * w;
      C[na] = (R_KC(a, 2) - R_KC(a, 0) * cam.cx / cam.fx - R_KC(a, 1) * cam.cy / cam.fy) * w;
      ++na;
    }
    for (int r = r0; r <= r1; ++r) {
      // x-extent of the hull over the band [r - 0.5, r + 0.5]: each edge clipped to the band.
      const double ya = r - 0.5, yb = r + 0.5;
      double xmin = std::numeric_limits<double>::infinity(), xmax = -xmin;
      for (int i = 0; i < h; ++i) {
        const Eigen::Vector2d& p = hull[std::size_t(i)];
        const Eigen::Vector2d& q = hull[std::size_t((i + 1) % h)];
        const double lo = std::max(ya, std::min(p.y(), q.y())), hi = std::min(yb, std::max(p.y(), q.y()));
        if (lo > hi) continue;
        if (p.y() == q.y()) {
          xmin = std::min({xmin, p.x(), q.x()}), xmax = std::max({xmax, p.x(), q.x()});
          continue;
        }
        const double xa = p.x() + (q.x() - p.x()) * (lo - p.y()) / (q.y() - p.y());
        const double xb = p.x() + (q.x() - p.x()) * (hi - p.y()) / (q.y() - p.y());
        xmin = std::min({xmin, xa, xb}), xmax = std::max({xmax, xa, xb});
      }
      if (h == 1) xmin = xmax = hull[0].x();
      const int c0 = std::max(0, int(std::ceil(xmin - 0.5))), c1 = std::min(cam.width - 1, int(std::floor(xmax + 0.5)));
      float* row = bound.ptr<float>(r);
      if (c0 > c1) continue;
      if (na == 0) {  // the camera is inside the box
        for (int u = c0; u <= c1; ++u) row[u] = std::min(row[u], float(near));
        continue;
      }
      float inv[3], step[3];
      for (int k = 0; k < na; ++k) inv[k] = float(A[k] * c0 + B[k] * r + C[k]), step[k] = float(A[k]);
      for (int u = c0; u <= c1; ++u) {
        float mn = inv[0];
        for (int k = 1; k < na; ++k) mn = std::min(mn, inv[k]);
        for (int k = 0; k < na; ++k) inv[k] += step[k];
        if (mn > 0) row[u] = std::min(row[u], 1.f / mn);  // mn <= 0: the ray misses the box (margin pixel)
      }
    }
  };
  // The boxes: the octants (4^3 voxels) of a block whose max summary holds an occupied cell,
  // or the whole block when it is stored at scale 3. Octants are 8 times smaller in volume
  // than blocks: the bound skips the free half of a block that a surface crosses.
  const double half_edge = edge / 2;
  for (const Block& b : m.blocks) {
    if (!b.alive || b.max_field <= 0) continue;
    const Vec3 lo_K = m.voxelCorner(b.coord * kBlockSize);
    if (b.scale == kBlockMaxScale) {
      fillBox(lo_K, edge);
      continue;
    }
    // Summaries of scale 2 (2^3 cells of 4 voxels): the cells themselves at scale 2, else the
    // pyramid level after those of the scales between.
    const Cell* octants = b.scale == 2 ? b.cells.data() : b.pyr_max.data() + (b.scale == 0 ? cellCount(1) : 0);
    for (int k = 0; k < 8; ++k) {
      const Cell& mx = octants[k];
      if (!(mx.weight && fieldOf(mx) > 0)) continue;
      fillBox(lo_K + Vec3((k & 1) * half_edge, ((k >> 1) & 1) * half_edge, (k >> 2) * half_edge), half_edge);
    }
  }
}

void renderImpl(const OccupancyMap::Impl& m, const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out,
                bool bounded) {
  out.depth.create(cam.height, cam.width, CV_32FC1);
  out.normals.create(cam.height, cam.width, CV_32FC3);
  out.colour.create(cam.height, cam.width, CV_8UC3);
  out.segments.create(cam.height, cam.width, CV_32SC1);
  const Eigen::Matrix3d R = T_KC.linear();
  const Vec3 o = T_KC.translation();
  const double near = m.cfg.near_plane, far = m.cfg.far_plane;
  // Kept between calls, one image per calling thread. The workers below must read the
  // caller's image through this reference: naming a thread_local inside the parallel body
  // would give each worker its own (empty) instance.
  thread_local cv::Mat bound_storage;
  cv::Mat& bound = bound_storage;
  if (bounded) surfaceBounds(m, cam, T_KC, bound);
  const int threads = m.cfg.threads > 0 ? m.cfg.threads : int(tbb::task_arena::automatic);
  auto rows = [&](int r0, int r1) {
    for (int row = r0; row < r1; ++row) {
      float* depth_row = out.depth.ptr<float>(row);
      auto* colour_row = out.colour.ptr<std::uint8_t>(row);
      auto* seg_row = reinterpret_cast<std::uint32_t*>(out.segments.ptr<std::int32_t>(row));
      for (int u = 0; u < cam.width; ++u) {
        depth_row[u] = 0.f;
        colour_row[3 * u] = colour_row[3 * u + 1] = colour_row[3 * u + 2] = 0;
        seg_row[u] = kNotMapped;
        double t0 = near, t1 = far;
        if (bounded) {
          const float z = bound.ptr<float>(row)[u];
          if (!(z <= far)) continue;  // no surface block projects here
          t0 = std::max(near, double(z) - m.v);
        }
        Hit hit;
        if (!castRay(m, o, R * cam.ray(u, row), t0, t1, hit)) continue;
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
  if (threads == 1) {
    rows(0, cam.height);
  } else {
    tbb::task_arena arena(threads);
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<int>(0, cam.height, 4),
                        [&](const tbb::blocked_range<int>& r) { rows(r.begin(), r.end()); });
    });
  }
  // Normals from the rendered depth (cross product of neighbouring back-projected points).
  const float ifx = float(1.0 / cam.fx), ify = float(1.0 / cam.fy), cx = float(cam.cx), cy = float(cam.cy);
  auto backProject = [&](int u, int v, float z) {
    return Eigen::Vector3f((float(u) - cx) * ifx * z, (float(v) - cy) * ify * z, z);
  };
  for (int row = 0; row < cam.height; ++row) {
    auto* n_row = out.normals.ptr<cv::Vec3f>(row);
    const float* z_row = out.depth.ptr<float>(row);
    const float* z_next = out.depth.ptr<float>(std::min(row + 1, cam.height - 1));
    for (int u = 0; u < cam.width; ++u) {
      n_row[u] = cv::Vec3f(0, 0, 0);
      if (u + 1 >= cam.width || row + 1 >= cam.height) continue;
      const float zc = z_row[u], zr = z_row[u + 1], zd = z_next[u];
      if (zc <= 0 || zr <= 0 || zd <= 0) continue;
      const Eigen::Vector3f pc = backProject(u, row, zc);
      Eigen::Vector3f n = (backProject(u, row + 1, zd) - pc).cross(backProject(u + 1, row, zr) - pc);
      const float len = n.norm();
      if (len < 1e-12f) continue;
      n /= len;
      if (n.dot(pc) > 0) n = -n;
      n_row[u] = cv::Vec3f(n.x(), n.y(), n.z());
    }
  }
}

}  // namespace

void OccupancyMap::render(const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out) const {
  renderImpl(*impl_, cam, T_KC, out, true);
}

void OccupancyMap::renderReference(const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out) const {
  renderImpl(*impl_, cam, T_KC, out, false);
}

}  // namespace fa::map
