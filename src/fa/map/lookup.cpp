// Image-space reads of the map: the segment-id lookup used by tracking, and ray casting.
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
      Eigen::Vector3i cached_coord(-1, -1, -1);
      const Block* cached = nullptr;
      int last_x = -1, last_y = -1, last_z = -1;
      std::uint32_t last_id = kNotMapped;
      for (u = 0; u < depth.cols; ++u) {
        const int x = X[std::size_t(u)], y = Y[std::size_t(u)], z = Z[std::size_t(u)];
        if (x < 0) {
          out[u] = kNotMapped;
          continue;
        }
        if (x == last_x && y == last_y && z == last_z) {
          out[u] = last_id;
          continue;
        }
        last_x = x, last_y = y, last_z = z;
        last_id = kNotMapped;
        const Eigen::Vector3i bc(x >> 3, y >> 3, z >> 3);
        if (bc != cached_coord) {
          auto it = m.block_of.find(blockKey(bc));
          cached = it == m.block_of.end() ? nullptr : &m.blocks[std::size_t(it->second)];
          cached_coord = bc;
        }
        if (cached) {  // not in a block: free or unknown space, no surface here yet
          const int s = cached->scale;
          const std::size_t i = cached->index((x & 7) >> s, (y & 7) >> s, (z & 7) >> s);
          if (cached->cells[i].weight) last_id = (cached->ids.empty() || !cached->votes[i]) ? kNoId : cached->ids[i];
        }
        out[u] = last_id;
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

namespace fa::map {
namespace {

// Ray parameter at which the ray o + t d leaves the axis-aligned cube [lo, lo + size);
// inv_d = 1 / d per component (infinite for a zero component).
double exitT(const Vec3& o, const Vec3& inv_d, const Vec3& lo, double size) {
  double t = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (inv_d[a] > 0) t = std::min(t, (lo[a] + size - o[a]) * inv_d[a]);
    else if (inv_d[a] < 0) t = std::min(t, (lo[a] - o[a]) * inv_d[a]);
  }
  return t;
}

}  // namespace

void OccupancyMap::render(const PinholeCamera& cam, const Transform& T_KC, RenderOutput& out) const {
  const Impl& m = *impl_;
  out.depth.create(cam.height, cam.width, CV_32FC1);
  out.normals.create(cam.height, cam.width, CV_32FC3);
  out.colour.create(cam.height, cam.width, CV_8UC3);
  out.segments.create(cam.height, cam.width, CV_32SC1);
  const Eigen::Matrix3d R = T_KC.linear();
  const Vec3 o = T_KC.translation();
  const double near = m.cfg.near_plane, far = m.cfg.far_plane, v = m.v;
  const double eps = 1e-3 * v;  // past an octant's exit face, so the next lookup lands in the next octant
  const int threads = m.cfg.threads > 0 ? m.cfg.threads : int(tbb::task_arena::automatic);
  // The largest ancestor of node ni (ni included) that holds no occupied cell: a ray can skip
  // it whole (its max field covers every observed cell below; unknown space has no surface).
  auto climbEmpty = [&](std::int32_t ni) {
    while (m.nodes[std::size_t(ni)].parent >= 0 && m.nodes[std::size_t(m.nodes[std::size_t(ni)].parent)].max_field <= 0)
      ni = m.nodes[std::size_t(ni)].parent;
    return ni;
  };
  tbb::task_arena arena(threads);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, cam.height, 4), [&](const tbb::blocked_range<int>& rows) {
      for (int row = rows.begin(); row < rows.end(); ++row) {
        float* depth_row = out.depth.ptr<float>(row);
        auto* colour_row = out.colour.ptr<std::uint8_t>(row);
        auto* seg_row = reinterpret_cast<std::uint32_t*>(out.segments.ptr<std::int32_t>(row));
        for (int u = 0; u < cam.width; ++u) {
          // Direction with camera z = 1: the ray parameter is the depth along the optical axis.
          const Vec3 d = R * cam.ray(u, row);
          Vec3 inv_d;
          for (int a = 0; a < 3; ++a)
            inv_d[a] = std::abs(d[a]) > 1e-12 ? 1.0 / d[a] : 0.0;
          depth_row[u] = 0.f;
          colour_row[3 * u] = colour_row[3 * u + 1] = colour_row[3 * u + 2] = 0;
          seg_row[u] = kNotMapped;
          double t = near, prev_t = 0;
          float prev = std::numeric_limits<float>::quiet_NaN();
          std::int32_t node_hint = 0;  // the last node visited: the next one is close in the tree
          while (t < far) {
            const Vec3 p = o + d * t;
            const Eigen::Vector3i vox = m.voxelIndex(p);
            if (!m.inside(vox)) break;
            const Block* b = m.findBlock(vox);
            if (b) node_hint = b->parent;
            if (!b) {
              // Skip the whole empty (free or unknown) octant the point lies in.
              node_hint = m.deepestNodeFrom(node_hint, vox);
              const Node& n = m.nodes[std::size_t(node_hint)];
              Eigen::Vector3i corner = n.corner;
              int size = n.size;
              if (n.max_field <= 0) {
                // Nothing occupied anywhere in this node: skip the largest such ancestor.
                const std::int32_t top = climbEmpty(node_hint);
                const Node& tn = m.nodes[std::size_t(top)];
                prev = tn.observed ? -1.f : std::numeric_limits<float>::quiet_NaN();
                prev_t = t;
                t = std::max(t, exitT(o, inv_d, m.voxelCorner(tn.corner), tn.size * v)) + eps;
                continue;
              }
              if (n.hasChildren()) {
                size = n.size / 2;
                const Eigen::Vector3i rel = vox - n.corner;
                corner += Eigen::Vector3i((rel.x() >= size) * size, (rel.y() >= size) * size, (rel.z() >= size) * size);
                prev = std::numeric_limits<float>::quiet_NaN();  // never observed
              } else {
                prev = n.data.weight ? occOf(n.data) : std::numeric_limits<float>::quiet_NaN();
              }
              prev_t = t;
              t = std::max(t, exitT(o, inv_d, m.voxelCorner(corner), size * v)) + eps;
              continue;
            }
            const Vec3 block_lo = m.voxelCorner(b->coord * kBlockSize);
            if (b->max_field <= 0) {  // nothing occupied inside: skip the block, or a larger empty ancestor
              prev = b->observed ? -1.f : std::numeric_limits<float>::quiet_NaN();
              prev_t = t;
              if (m.nodes[std::size_t(b->parent)].max_field <= 0) {
                const Node& tn = m.nodes[std::size_t(climbEmpty(b->parent))];
                t = std::max(t, exitT(o, inv_d, m.voxelCorner(tn.corner), tn.size * v)) + eps;
              } else {
                t = std::max(t, exitT(o, inv_d, block_lo, kBlockSize * v)) + eps;
              }
              continue;
            }
            // Cell-exact traversal of the block (Amanatides & Woo): each cell is sampled once, at
            // the middle of the ray's segment inside it; the zero crossing is interpolated
            // between consecutive samples.
            const int s = b->scale, nc = cellsPerEdge(s);
            const double cell = v * (1 << s);
            const Eigen::Vector3i lv = m.voxelIndex(o + d * t) - b->coord * kBlockSize;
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
            double t_enter = t, t_leave = t;
            bool hit = false;
            while (t_enter < far) {
              int axis = 0;
              if (t_max[1] < t_max[axis]) axis = 1;
              if (t_max[2] < t_max[axis]) axis = 2;
              t_leave = std::max(t_max[axis], t_enter);
              const double t_mid = 0.5 * (t_enter + std::min(t_leave, far));
              const std::size_t ci = b->index(c.x(), c.y(), c.z());
              const Cell& cc = b->cells[ci];
              const float occ = cc.weight ? occOf(cc) : std::numeric_limits<float>::quiet_NaN();
              if (occ > 0) {  // the first occupied cell along the ray is the surface
                // Interpolate the zero crossing when the previous sample was observed and not
                // occupied; coming from unknown space, the cell entry is the best estimate.
                const double th = prev <= 0 ? prev_t + (t_mid - prev_t) * double(prev / (prev - occ)) : t_enter;
                depth_row[u] = float(th);
                if (!b->ids.empty()) {
                  seg_row[u] = b->ids[ci];
                  std::copy_n(&b->rgb[3 * ci], 3, &colour_row[3 * u]);
                } else {
                  seg_row[u] = kNoId;
                }
                hit = true;
                break;
              }
              prev = occ, prev_t = t_mid;
              c[axis] += step[axis];
              if (c[axis] < 0 || c[axis] >= nc) break;  // left the block
              t_max[axis] += t_delta[axis];
              t_enter = t_leave;
            }
            const double t_out = t_leave;
            if (hit) break;
            t = std::max(t, t_out + eps);
          }
        }
      }
    });
  });
  // Normals from the rendered depth (cross product of neighbouring back-projected points).
  for (int row = 0; row < cam.height; ++row) {
    auto* n_row = out.normals.ptr<cv::Vec3f>(row);
    for (int u = 0; u < cam.width; ++u) {
      n_row[u] = cv::Vec3f(0, 0, 0);
      if (u == 0 || row == 0 || u + 1 >= cam.width || row + 1 >= cam.height) continue;
      const float zc = out.depth.at<float>(row, u), zr = out.depth.at<float>(row, u + 1), zd = out.depth.at<float>(row + 1, u);
      if (zc <= 0 || zr <= 0 || zd <= 0) continue;
      const Vec3 pc = cam.backProject(u, row, zc), pr = cam.backProject(u + 1, row, zr), pd = cam.backProject(u, row + 1, zd);
      Vec3 n = (pd - pc).cross(pr - pc);
      if (n.norm() < 1e-12) continue;
      n.normalize();
      if (n.dot(pc) > 0) n = -n;
      n_row[u] = cv::Vec3f(float(n.x()), float(n.y()), float(n.z()));
    }
  }
}

}  // namespace fa::map
