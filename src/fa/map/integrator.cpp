// OccupancyMap::integrate: volume carving, per-cell inverse sensor model, propagation.
//
// The inverse sensor model is supereight2's multi-resolution occupancy (Funk et al., RA-L
// 2021; reference-notes.md): with d the measured depth of the pixel a cell projects to and
// r the signed distance of the cell behind that surface along the ray,
//   r < -3 sigma(d)            : l_min                                   (free)
//   -3 sigma <= r < tau(d) / 2 : l_min - l_min / (3 sigma) (r + 3 sigma)  (ramp through 0 at r = 0)
//   tau / 2 <= r < tau         : -l_min tau / (6 sigma)                   (occupied plateau)
//   r >= tau                   : no update (behind the surface: unknown)
// capped at l_max; sigma = clamp(k_sigma d^2, sigma_min, sigma_max), tau = clamp(k_tau d,
// tau_min, tau_max), bounds in voxels of the cell's scale. Each cell keeps the running mean
// of its last max_weight samples.
#include <algorithm>
#include <chrono>
#include <cmath>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "fa/map/map_impl.hpp"

namespace fa::map {
namespace {

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

enum class Verdict { Skip, Free, Descend };

struct FrameContext {
  const cv::Mat* depth;
  PinholeCamera cam;
  Eigen::Matrix3d R_CK;
  Vec3 t_CK;
  float near, far;
};

}  // namespace

float OccupancyMap::Impl::threeSigma(float d, int scale) const {
  const float unit = float(v) * float(1 << scale);
  const float s = linear_uncertainty ? cfg.k_sigma * d : cfg.k_sigma * d * d;
  return 3.f * std::clamp(s, cfg.sigma_min_factor * unit, cfg.sigma_max_factor * unit);
}

float OccupancyMap::Impl::tau(float d, int scale) const {
  const float unit = float(v) * float(1 << scale);
  return std::clamp(cfg.k_tau * d, cfg.tau_min_factor * unit, cfg.tau_max_factor * unit);
}

namespace {

class Integrator {
 public:
  Integrator(OccupancyMap::Impl& m, const IntegrationInput& in) : m_(m), in_(in) {
    ctx_.depth = in.depth;
    ctx_.cam = in.depth_camera;
    const Transform T_CK = in.T_KC.inverse();
    ctx_.R_CK = T_CK.linear();
    ctx_.t_CK = T_CK.translation();
    ctx_.near = float(m.cfg.near_plane);
    ctx_.far = float(m.cfg.far_plane);
  }

  void run() {
    auto t0 = Clock::now();
    m_.pyramid.build(*in_.depth, ctx_.near, ctx_.far);
    m_.stats.pyramid_ms = msSince(t0);
    t0 = Clock::now();
    m_.update_list.clear();
    free_blocks_.clear();
    m_.touched_nodes.clear();
    m_.changed_nodes.clear();
    const Verdict root = classify(m_.nodes[0].corner, m_.nodes[0].size);
    if (root == Verdict::Free) freeOctant(0);
    else if (root == Verdict::Descend) carve(0);
    m_.stats.carve_ms = msSince(t0);
    t0 = Clock::now();
    updateBlocks();
    m_.stats.update_ms = msSince(t0);
    t0 = Clock::now();
    // What this frame changes, for snapshots (only while tracked: a batch run keeps nothing):
    // the blocks updated or carved free here, the voxel box of every touched node; pruning
    // (propagate) adds the blocks it removes.
    m_.changed_blocks.clear();
    m_.changed_voxels.setEmpty();
    pruned_.clear();
    if (m_.track_changes) {
      for (const auto bi : m_.update_list) m_.changed_blocks.push_back(m_.blocks[std::size_t(bi)].coord);
      for (const auto bi : free_blocks_) m_.changed_blocks.push_back(m_.blocks[std::size_t(bi)].coord);
      for (const auto ni : m_.touched_nodes) {
        const Node& n = m_.nodes[std::size_t(ni)];
        m_.changed_voxels.extend(n.corner);
        m_.changed_voxels.extend(n.corner + Eigen::Vector3i::Constant(n.size));
      }
    }
    propagate();
    if (m_.track_changes) {
      m_.changed_blocks.insert(m_.changed_blocks.end(), pruned_.begin(), pruned_.end());
      addBlocksNextToChangedNodes();  // after pruning: the blocks that are left
    }
    m_.stats.propagate_ms = msSince(t0);
  }

 private:
  // Classifies the octant [corner, corner + size) voxels against the depth image.
  Verdict classify(const Eigen::Vector3i& corner, int size) const {
    const Vec3 lo_K = m_.voxelCorner(corner);
    const double e = size * m_.v;
    const Vec3 c0 = ctx_.R_CK * lo_K + ctx_.t_CK;
    const Vec3 ex = ctx_.R_CK.col(0) * e, ey = ctx_.R_CK.col(1) * e, ez = ctx_.R_CK.col(2) * e;
    // Frustum culling first: an octant with every corner outside one side plane (through the
    // camera centre) or beyond the near / far planes is not seen at all.
    const PinholeCamera& cam = ctx_.cam;
    const double W = cam.width, H = cam.height;
    const double far_limit = ctx_.far + m_.tau(ctx_.far, 0);
    double zmin = 1e30, zmax = -1e30, umin = 1e30, umax = -1e30, vmin = 1e30, vmax = -1e30;
    int in_left = 0, in_right = 0, in_top = 0, in_bottom = 0;
    bool behind = false;
    for (int k = 0; k < 8; ++k) {
      const Vec3 p = c0 + ((k & 1) ? ex : Vec3::Zero()) + ((k & 2) ? ey : Vec3::Zero()) + ((k & 4) ? ez : Vec3::Zero());
      zmin = std::min(zmin, p.z()), zmax = std::max(zmax, p.z());
      in_left += cam.fx * p.x() + (cam.cx + 0.5) * p.z() >= 0;
      in_right += -cam.fx * p.x() + (W - 0.5 - cam.cx) * p.z() >= 0;
      in_top += cam.fy * p.y() + (cam.cy + 0.5) * p.z() >= 0;
      in_bottom += -cam.fy * p.y() + (H - 0.5 - cam.cy) * p.z() >= 0;
      if (p.z() < ctx_.near) {
        behind = true;
        continue;
      }
      const double u = cam.fx * p.x() / p.z() + cam.cx, w = cam.fy * p.y() / p.z() + cam.cy;
      umin = std::min(umin, u), umax = std::max(umax, u), vmin = std::min(vmin, w), vmax = std::max(vmax, w);
    }
    if (!in_left || !in_right || !in_top || !in_bottom) return Verdict::Skip;
    if (zmax < ctx_.near || zmin > far_limit) return Verdict::Skip;
    if (behind) return Verdict::Descend;  // crosses the near plane inside the view: look closer
    if (umax < -0.5 || vmax < -0.5 || umin > W - 0.5 || vmin > H - 0.5) return Verdict::Skip;  // outside the view
    const bool partial = umin < -0.5 || vmin < -0.5 || umax > W - 0.5 || vmax > H - 0.5;
    const auto r = m_.pyramid.query(int(std::floor(umin + 0.5)), int(std::floor(vmin + 0.5)), int(std::floor(umax + 0.5)),
                                    int(std::floor(vmax + 0.5)));
    if (!r.any_valid) return Verdict::Skip;
    if (zmin > r.max + m_.tau(r.max, 0)) return Verdict::Skip;  // behind every surface it covers
    if (partial || r.any_invalid) return Verdict::Descend;
    if (zmax < r.min - m_.threeSigma(r.min, 0)) return Verdict::Free;  // in front of every surface it covers
    return Verdict::Descend;
  }

  void touch(std::int32_t ni) { m_.touched_nodes.push_back(ni); }

  // Marks the whole octant free: node-level updates where there are no children.
  void freeOctant(std::int32_t ni) {
    touch(ni);
    if (!m_.nodes[std::size_t(ni)].hasChildren()) {
      updateCell(m_.nodes[std::size_t(ni)].data, m_.cfg.log_odd_min, m_.cfg.max_weight);
      ++m_.stats.nodes_freed_coarse;
      if (m_.track_changes) m_.changed_nodes.push_back(ni);
      return;
    }
    for (int c = 0; c < 8; ++c) {
      const Node& n = m_.nodes[std::size_t(ni)];
      if (n.child_is_block & (1u << c)) {
        free_blocks_.push_back(n.child[std::size_t(c)]);
        continue;
      }
      freeOctant(m_.childNode(ni, c));  // missing children are unobserved space: now free
    }
  }

  void carve(std::int32_t ni) {
    touch(ni);
    const Eigen::Vector3i corner = m_.nodes[std::size_t(ni)].corner;
    const int hs = m_.nodes[std::size_t(ni)].size / 2;
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3i cc = corner + Eigen::Vector3i((c & 1) * hs, ((c >> 1) & 1) * hs, ((c >> 2) & 1) * hs);
      const Verdict verdict = classify(cc, hs);
      if (verdict == Verdict::Skip) continue;
      const Node& n = m_.nodes[std::size_t(ni)];
      const bool is_block = n.child_is_block & (1u << c);
      if (verdict == Verdict::Free) {
        if (is_block) free_blocks_.push_back(n.child[std::size_t(c)]);
        else freeOctant(m_.childNode(ni, c));
        continue;
      }
      if (hs == kBlockSize) m_.update_list.push_back(m_.childBlock(ni, c));
      else carve(m_.childNode(ni, c));
    }
  }

  void updateBlocks() {
    const int threads = m_.cfg.threads > 0 ? m_.cfg.threads : int(tbb::task_arena::automatic);
    tbb::task_arena arena(threads);
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m_.update_list.size(), 8), [&](const auto& r) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) updateBlock(m_.blocks[std::size_t(m_.update_list[i])]);
      });
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, free_blocks_.size(), 16), [&](const auto& r) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          Block& b = m_.blocks[std::size_t(free_blocks_[i])];
          for (Cell& c : b.cells) updateCell(c, m_.cfg.log_odd_min, m_.cfg.max_weight);
          m_.summariseBlock(b);
        }
      });
    });
    m_.stats.blocks_updated = m_.update_list.size() + free_blocks_.size();
  }

  int scaleFor(double z) const {
    const double footprint = z / (ctx_.cam.fx * m_.v);  // voxels per pixel at this depth
    if (footprint < m_.cfg.scale_1_footprint) return 0;
    if (footprint < m_.cfg.scale_2_footprint) return 1;
    if (footprint < m_.cfg.scale_3_footprint) return 2;
    return 3;
  }

  void updateBlock(Block& b) {
    const double v = m_.v;
    const Vec3 origin_K = m_.voxelCorner(b.coord * kBlockSize);
    const Vec3 centre_C = ctx_.R_CK * (origin_K + Vec3::Constant(0.5 * kBlockSize * v)) + ctx_.t_CK;
    m_.setBlockScale(b, scaleFor(std::max(centre_C.z(), double(ctx_.near))));
    const int s = b.scale, n = cellsPerEdge(s);
    const double cell = v * (1 << s);
    const float band = m_.cfg.surface_band * float(cell);
    const cv::Mat& depth = *ctx_.depth;
    const PinholeCamera& cam = ctx_.cam;
    const Vec3 step_x = ctx_.R_CK.col(0) * cell;
    const float l_min = m_.cfg.log_odd_min, l_max = m_.cfg.log_odd_max;
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y) {
        Vec3 p_C = ctx_.R_CK * (origin_K + Vec3(0.5 * cell, (y + 0.5) * cell, (z + 0.5) * cell)) + ctx_.t_CK;
        for (int x = 0; x < n; ++x, p_C += step_x) {
          if (p_C.z() < ctx_.near) continue;
          const double inv_z = 1.0 / p_C.z();
          const int u = fastRound(cam.fx * p_C.x() * inv_z + cam.cx);
          const int w = fastRound(cam.fy * p_C.y() * inv_z + cam.cy);
          if (u < 0 || w < 0 || u >= cam.width || w >= cam.height) continue;
          const float d = depth.ptr<float>(w)[u];
          if (!(d >= ctx_.near && d <= ctx_.far)) continue;
          const float range_diff = float((p_C.z() - d) * p_C.norm() * inv_z);
          const float three_sigma = m_.threeSigma(d, s), tau = m_.tau(d, s);
          float sample;
          if (range_diff < -three_sigma) sample = l_min;
          else if (range_diff < tau / 2) sample = std::min(l_min - l_min / three_sigma * (range_diff + three_sigma), l_max);
          else if (range_diff < tau) sample = std::min(-l_min * tau / (2 * three_sigma), l_max);
          else continue;
          const std::size_t idx = b.index(x, y, z);
          Cell& c = b.cells[idx];
          updateCell(c, sample, m_.cfg.max_weight);
          if (std::abs(range_diff) > band) continue;
          // Near the surface: colour and segment id.
          if (in_.colour || in_.segments) m_.ensureAttributes(b);
          if (in_.colour) {
            const PinholeCamera& cc = in_.colour_camera;
            const int uc = fastRound(cc.fx * p_C.x() * inv_z + cc.cx), vc = fastRound(cc.fy * p_C.y() * inv_z + cc.cy);
            if (uc >= 0 && vc >= 0 && uc < cc.width && vc < cc.height) {
              // Running mean over the colour samples of this cell (its own count: the
              // occupancy weight also counts free-space updates without colour).
              const auto* px = in_.colour->ptr<std::uint8_t>(vc) + 3 * uc;
              const int wgt = b.colour_w[idx];
              for (int k = 0; k < 3; ++k)
                b.rgb[3 * idx + std::size_t(k)] =
                    std::uint8_t((b.rgb[3 * idx + std::size_t(k)] * wgt + px[k] + (wgt + 1) / 2) / (wgt + 1));
              if (wgt < m_.cfg.max_weight) b.colour_w[idx] = std::uint8_t(wgt + 1);
            }
          }
          if (in_.segments) {
            const PinholeCamera& sc = in_.segment_camera;
            const int us = fastRound(sc.fx * p_C.x() * inv_z + sc.cx), vs = fastRound(sc.fy * p_C.y() * inv_z + sc.cy);
            if (us >= 0 && vs >= 0 && us < sc.width && vs < sc.height) {
              const auto id = std::uint32_t(in_.segments->ptr<std::int32_t>(vs)[us]);
              // Segment-id vote: the same id strengthens, another weakens and replaces at zero.
              // Pixels without an id (0) never overwrite; free-space updates leave ids alone
              // (a voxel's id is only reported while it is occupied).
              if (id != kNoId && id != kNotMapped) {
                auto& cur = b.ids[idx];
                auto& votes = b.votes[idx];
                if (cur == id || votes == 0) {
                  cur = id;
                  votes = std::uint8_t(std::min<int>(votes + 1, m_.cfg.id_vote_max));
                } else if (--votes == 0) {
                  cur = id;
                  votes = 1;
                }
              }
            }
          }
        }
      }
    m_.summariseBlock(b);
  }

  // Bottom-up summaries over every touched node (reverse visiting order = children first),
  // then pruning of fully free subtrees and free blocks.
  void propagate() {
    auto& touched = m_.touched_nodes;
    for (auto it = touched.rbegin(); it != touched.rend(); ++it) {
      const std::int32_t ni = *it;
      Node& n = m_.nodes[std::size_t(ni)];
      if (!n.alive) continue;
      if (n.size == 2 * kBlockSize) pruneFreeBlocks(ni);
      m_.summariseNode(m_.nodes[std::size_t(ni)]);
      Node& nn = m_.nodes[std::size_t(ni)];
      if (nn.hasChildren() && nn.observed && nn.max_field < m_.cfg.prune_threshold) {
        if (m_.track_changes) {
          collectBlocks(ni, pruned_);  // gone with the subtree: their mesh parts go too
          m_.changed_nodes.push_back(ni);
        }
        m_.freeSubtree(ni);
        Node& p = m_.nodes[std::size_t(ni)];
        p.data.weight = std::uint8_t(m_.cfg.max_weight);
        p.data.occ_q = std::int16_t(std::lround(nn.max_field / m_.cfg.max_weight * kOccScale));
        p.data.observed = 1;
        m_.summariseNode(p);
        ++m_.stats.nodes_pruned;
      }
    }
  }

  // A block's mesh part samples the voxels of its neighbours: the allocated blocks next to a
  // coarse node whose free space changed changed too (only their border cubes; listed whole).
  // Also removes duplicates from the list.
  void addBlocksNextToChangedNodes() {
    for (const auto ni : m_.changed_nodes) {
      const Node& n = m_.nodes[std::size_t(ni)];
      const Eigen::Vector3i lo = Eigen::Vector3i(n.corner.x() >> 3, n.corner.y() >> 3, n.corner.z() >> 3) - Eigen::Vector3i::Ones();
      const int e = n.size / kBlockSize + 2;  // the node's blocks and a shell of one around them
      auto visit = [&](int x, int y, int z) {
        const Eigen::Vector3i b = lo + Eigen::Vector3i(x, y, z);
        if (m_.block_of.count(blockKey(b))) m_.changed_blocks.push_back(b);
      };
      // The shell's six faces only (the node itself holds no blocks).
      for (int a = 0; a < e; ++a)
        for (int c = 0; c < e; ++c) {
          visit(0, a, c), visit(e - 1, a, c);
          if (a > 0 && a < e - 1) visit(a, 0, c), visit(a, e - 1, c);
          if (a > 0 && a < e - 1 && c > 0 && c < e - 1) visit(a, c, 0), visit(a, c, e - 1);
        }
    }
    std::sort(m_.changed_blocks.begin(), m_.changed_blocks.end(),
              [](const Eigen::Vector3i& a, const Eigen::Vector3i& b) { return blockKey(a) < blockKey(b); });
    m_.changed_blocks.erase(std::unique(m_.changed_blocks.begin(), m_.changed_blocks.end()), m_.changed_blocks.end());
  }

  // The coordinates of every block under node ni.
  void collectBlocks(std::int32_t ni, std::vector<Eigen::Vector3i>& out) const {
    const Node& n = m_.nodes[std::size_t(ni)];
    for (int c = 0; c < 8; ++c) {
      const std::int32_t ci = n.child[std::size_t(c)];
      if (ci < 0) continue;
      if (n.child_is_block & (1u << c)) out.push_back(m_.blocks[std::size_t(ci)].coord);
      else collectBlocks(ci, out);
    }
  }

  // A fully observed block whose every cell is confidently free becomes a size-8 node.
  void pruneFreeBlocks(std::int32_t ni) {
    for (int c = 0; c < 8; ++c) {
      Node& n = m_.nodes[std::size_t(ni)];
      if (!(n.child_is_block & (1u << c))) continue;
      const std::int32_t bi = n.child[std::size_t(c)];
      const Block& b = m_.blocks[std::size_t(bi)];
      if (!b.observed || b.max_field >= m_.cfg.prune_threshold) continue;
      Cell data;
      data.weight = std::uint8_t(m_.cfg.max_weight);
      data.occ_q = std::int16_t(std::lround(b.max_field / m_.cfg.max_weight * kOccScale));
      data.observed = 1;
      const Eigen::Vector3i corner = b.coord * kBlockSize;
      if (m_.track_changes) pruned_.push_back(b.coord);  // usually updated this frame too; duplicates go at the end
      m_.block_of.erase(blockKey(b.coord));
      Block& dead = m_.blocks[std::size_t(bi)];
      dead.alive = false;
      dead.cells = {}, dead.pyr_max = {}, dead.pyr_min = {}, dead.pyr_mean = {}, dead.rgb = {}, dead.ids = {}, dead.votes = {}, dead.colour_w = {};
      m_.free_blocks.push_back(bi);
      const std::int32_t child = m_.newNode(corner, kBlockSize, ni);
      Node& cn = m_.nodes[std::size_t(child)];
      cn.data = data;
      m_.summariseNode(cn);
      Node& parent = m_.nodes[std::size_t(ni)];
      parent.child[std::size_t(c)] = child;
      parent.child_is_block &= std::uint8_t(~(1u << c));
      ++m_.stats.nodes_pruned;
    }
  }

  OccupancyMap::Impl& m_;
  const IntegrationInput& in_;
  FrameContext ctx_;
  std::vector<std::int32_t> free_blocks_;
  std::vector<Eigen::Vector3i> pruned_;  // blocks pruning removed this frame
};

}  // namespace

void IntegrationInput::validate(const char* who) const {
  if (!depth || depth->type() != CV_32FC1) throw std::invalid_argument(std::string(who) + ": depth must be a CV_32FC1 image in metres");
  if (depth->cols != depth_camera.width || depth->rows != depth_camera.height)
    throw std::invalid_argument(std::string(who) + ": depth image size differs from its camera");
  if (colour && (colour->type() != CV_8UC3 || colour->cols != colour_camera.width || colour->rows != colour_camera.height))
    throw std::invalid_argument(std::string(who) + ": colour must be CV_8UC3 of its camera's size");
  if (segments && (segments->type() != CV_32SC1 || segments->cols != segment_camera.width || segments->rows != segment_camera.height))
    throw std::invalid_argument(std::string(who) + ": segment ids must be CV_32SC1 of their camera's size");
}

IntegrationStats OccupancyMap::integrate(const IntegrationInput& in) {
  in.validate("integrate");
  if (impl_.use_count() > 1) impl_ = std::make_shared<Impl>(*impl_);  // copy-on-write: a copy keeps the old data
  const auto t0 = Clock::now();
  impl_->stats = IntegrationStats{};
  Integrator(*impl_, in).run();
  impl_->stats.total_ms = msSince(t0);
  return impl_->stats;
}

}  // namespace fa::map
