// Storage, queries and invariants of the occupancy octree.
#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "fa/map/map_impl.hpp"

namespace fa::map {
namespace {

/// Grows a pool by a quarter instead of std::vector's doubling: up to half of a doubled pool
/// would be reserved and unused (and memoryBytes counts what is reserved). Moving the pool
/// costs a few hundred microseconds and happens a few dozen times over a sequence.
template <class T>
void growPool(std::vector<T>& pool) {
  if (pool.size() == pool.capacity()) pool.reserve(pool.capacity() + pool.capacity() / 4 + 256);
}

/// A free slot of a pool: the last one freed, else a new one at the end.
template <class T>
std::int32_t takeSlot(std::vector<T>& pool, std::vector<std::int32_t>& free_list) {
  if (!free_list.empty()) {
    const std::int32_t i = free_list.back();
    free_list.pop_back();
    return i;
  }
  growPool(pool);
  pool.emplace_back();
  return std::int32_t(pool.size() - 1);
}

}  // namespace

OccupancyMap::Impl::Impl(const MapConfig& c) : cfg(c), v(c.voxel_size), inv_v(1.0 / c.voxel_size), half(c.map_size / 2) {
  if (c.voxel_size <= 0) throw std::invalid_argument("map.voxel_size must be positive");
  if (c.map_size < 16 || (c.map_size & (c.map_size - 1)) != 0)
    throw std::invalid_argument("map.map_size must be a power of two >= 16");
  if (c.map_size > 8192)  // the id lookup packs block coordinates in 3 x 10 bits
    throw std::invalid_argument("map.map_size must be at most 8192 voxels (use submaps for larger areas)");
  if (!(c.near_plane > 0)) throw std::invalid_argument("map.near_plane must be positive");
  if (c.far_plane <= c.near_plane) throw std::invalid_argument("map.far_plane must exceed map.near_plane");
  if (c.uncertainty_model != "quadratic" && c.uncertainty_model != "linear")
    throw std::invalid_argument("map.uncertainty_model must be quadratic or linear");
  linear_uncertainty = c.uncertainty_model == "linear";
  newNode(Eigen::Vector3i::Zero(), c.map_size, -1);  // the root is node 0
}

std::int32_t OccupancyMap::Impl::newNode(const Eigen::Vector3i& corner, int size, std::int32_t parent) {
  const std::int32_t i = takeSlot(nodes, free_nodes);
  nodes[std::size_t(i)] = Node{};
  Node& n = nodes[std::size_t(i)];
  n.corner = corner;
  n.size = size;
  n.parent = parent;
  n.alive = true;
  return i;
}

std::int32_t OccupancyMap::Impl::newBlock(const Eigen::Vector3i& coord, std::int32_t parent, const Cell& init,
                                          int scale) {
  const std::int32_t i = takeSlot(blocks, free_blocks);  // a reused block keeps its arrays' capacity
  Block& b = blocks[std::size_t(i)];
  b.coord = coord;
  b.parent = parent;
  b.scale = std::int8_t(scale);
  b.alive = true;
  b.cells.assign(std::size_t(cellCount(scale)), init);
  b.rgb = {}, b.ids = {}, b.votes = {}, b.colour_w = {};
  summariseBlock(b);
  block_of[blockKey(coord)] = i;
  ++stats.blocks_allocated;
  return i;
}

void OccupancyMap::Impl::freeSubtree(std::int32_t ni) {
  Node& n = nodes[std::size_t(ni)];
  for (int c = 0; c < 8; ++c) {
    const std::int32_t ci = n.child[std::size_t(c)];
    if (ci < 0) continue;
    if (n.child_is_block & (1u << c)) {
      Block& b = blocks[std::size_t(ci)];
      block_of.erase(blockKey(b.coord));
      b.alive = false;
      b.cells = {};
      b.pyr_max = {}, b.pyr_min = {}, b.pyr_mean = {}, b.rgb = {}, b.ids = {}, b.votes = {}, b.colour_w = {};
      free_blocks.push_back(ci);
    } else {
      freeSubtree(ci);
      nodes[std::size_t(ci)].alive = false;
      free_nodes.push_back(ci);
    }
    n.child[std::size_t(c)] = -1;
  }
  n.child_is_block = 0;
}

std::int32_t OccupancyMap::Impl::childNode(std::int32_t ni, int c) {
  if (nodes[std::size_t(ni)].child[std::size_t(c)] >= 0) return nodes[std::size_t(ni)].child[std::size_t(c)];
  const bool had_children = nodes[std::size_t(ni)].hasChildren();
  const Node parent = nodes[std::size_t(ni)];  // copy: newNode may reallocate the pool
  const int hs = parent.size / 2;
  auto make = [&](int k) {
    const Eigen::Vector3i corner = parent.corner + Eigen::Vector3i((k & 1) * hs, ((k >> 1) & 1) * hs, ((k >> 2) & 1) * hs);
    const std::int32_t ci = newNode(corner, hs, ni);
    Node& child = nodes[std::size_t(ci)];
    if (!had_children && parent.data.weight > 0) {  // split coarse data: children inherit it
      child.data = parent.data;
      child.observed = parent.observed;
      child.min_field = child.max_field = fieldOf(parent.data);
    }
    nodes[std::size_t(ni)].child[std::size_t(k)] = ci;
  };
  if (!had_children && parent.data.weight > 0) {
    for (int k = 0; k < 8; ++k) make(k);
  } else {
    make(c);
  }
  return nodes[std::size_t(ni)].child[std::size_t(c)];
}

std::int32_t OccupancyMap::Impl::childBlock(std::int32_t ni, int c) {
  Node& n = nodes[std::size_t(ni)];
  if (n.child_is_block & (1u << c)) return n.child[std::size_t(c)];
  Cell init;
  // A size-8 child node (coarse data) becomes a block with that data.
  std::int32_t child = childNode(ni, c);
  const Node cn = nodes[std::size_t(child)];
  init = cn.data;
  nodes[std::size_t(child)].alive = false;
  free_nodes.push_back(child);
  const Eigen::Vector3i coord(cn.corner.x() >> 3, cn.corner.y() >> 3, cn.corner.z() >> 3);
  const std::int32_t bi = newBlock(coord, ni, init, 0);
  nodes[std::size_t(ni)].child[std::size_t(c)] = bi;
  nodes[std::size_t(ni)].child_is_block |= std::uint8_t(1u << c);
  return bi;
}

std::int32_t OccupancyMap::Impl::deepestNodeFrom(std::int32_t start, const Eigen::Vector3i& voxel) const {
  std::int32_t ni = start;
  auto contains = [&](const Node& n) {
    const Eigen::Vector3i rel = voxel - n.corner;
    return (rel.array() >= 0).all() && (rel.array() < n.size).all();
  };
  while (ni > 0 && !contains(nodes[std::size_t(ni)])) ni = nodes[std::size_t(ni)].parent;
  while (true) {
    const Node& n = nodes[std::size_t(ni)];
    if (n.size <= kBlockSize) return ni;
    const int hs = n.size / 2;
    const Eigen::Vector3i rel = voxel - n.corner;
    const int c = (rel.x() >= hs) | ((rel.y() >= hs) << 1) | ((rel.z() >= hs) << 2);
    const std::int32_t ci = n.child[std::size_t(c)];
    if (ci < 0 || (n.child_is_block & (1u << c))) return ni;
    ni = ci;
  }
}

void OccupancyMap::Impl::setBlockScale(Block& b, int scale) {
  if (scale == b.scale) return;
  const int n_old = cellsPerEdge(b.scale), n_new = cellsPerEdge(scale);
  std::vector<Cell> cells(std::size_t(cellCount(scale)));
  std::vector<std::uint8_t> rgb(b.rgb.empty() ? 0 : 3 * cells.size());
  std::vector<std::uint32_t> ids(b.ids.empty() ? 0 : cells.size());
  std::vector<std::uint8_t> votes(b.votes.empty() ? 0 : cells.size());
  std::vector<std::uint8_t> colour_w(b.colour_w.empty() ? 0 : cells.size());
  if (scale < b.scale) {
    // Finer: every new cell copies the coarse cell it lies in.
    const int f = n_new / n_old;
    for (int z = 0; z < n_new; ++z)
      for (int y = 0; y < n_new; ++y)
        for (int x = 0; x < n_new; ++x) {
          const std::size_t j = std::size_t(x + n_new * (y + n_new * z));
          const std::size_t i = std::size_t(x / f + n_old * (y / f + n_old * (z / f)));
          cells[j] = b.cells[i];
          if (!rgb.empty()) std::copy_n(&b.rgb[3 * i], 3, &rgb[3 * j]);
          if (!ids.empty()) ids[j] = b.ids[i], votes[j] = b.votes[i];
          if (!colour_w.empty()) colour_w[j] = b.colour_w[i];
        }
  } else {
    // Coarser: the mean of the observed fine cells (ids and colour of the strongest).
    const int f = n_old / n_new;
    for (int z = 0; z < n_new; ++z)
      for (int y = 0; y < n_new; ++y)
        for (int x = 0; x < n_new; ++x) {
          float sum = 0;
          int w = 0, count = 0, observed = 0;
          std::size_t best = 0;
          float best_field = kNoMax;
          for (int k = 0; k < f; ++k)
            for (int j = 0; j < f; ++j)
              for (int i = 0; i < f; ++i) {
                const std::size_t idx = std::size_t((x * f + i) + n_old * ((y * f + j) + n_old * (z * f + k)));
                const Cell& c = b.cells[idx];
                observed += c.observed;
                if (!c.weight) continue;
                sum += occOf(c), w += c.weight, ++count;
                if (fieldOf(c) > best_field) best_field = fieldOf(c), best = idx;
              }
          const std::size_t jdx = std::size_t(x + n_new * (y + n_new * z));
          Cell& out = cells[jdx];
          if (count) {
            out.occ_q = std::int16_t(std::lround(sum / count * kOccScale));
            out.weight = std::uint8_t(std::min(w / count, cfg.max_weight));
          }
          out.observed = observed == f * f * f;
          if (!rgb.empty()) std::copy_n(&b.rgb[3 * best], 3, &rgb[3 * jdx]);
          if (!ids.empty()) ids[jdx] = b.ids[best], votes[jdx] = b.votes[best];
          if (!colour_w.empty()) colour_w[jdx] = b.colour_w[best];
        }
  }
  b.cells = std::move(cells);
  b.rgb = std::move(rgb), b.ids = std::move(ids), b.votes = std::move(votes), b.colour_w = std::move(colour_w);
  b.scale = std::int8_t(scale);
}

void OccupancyMap::Impl::ensureAttributes(Block& b) {
  if (!b.ids.empty()) return;
  b.rgb.assign(3 * b.cells.size(), 0);
  b.ids.assign(b.cells.size(), kNoId);
  b.votes.assign(b.cells.size(), 0);
  b.colour_w.assign(b.cells.size(), 0);
}

void OccupancyMap::Impl::summariseBlock(Block& b) {
  // Max / min pyramid from the current scale up to scale 3.
  std::size_t total = 0;
  for (int s = b.scale + 1; s <= kBlockMaxScale; ++s) total += std::size_t(cellCount(s));
  b.pyr_max.resize(total);
  b.pyr_min.resize(total);
  b.pyr_mean.resize(total);
  const Cell* child_max = b.cells.data();
  const Cell* child_min = b.cells.data();
  // Child means and whether each child holds any observation (cells: weight > 0).
  thread_local std::vector<float> mean_prev, mean_next;
  thread_local std::vector<std::uint8_t> seen_prev, seen_next;
  mean_prev.resize(b.cells.size());
  seen_prev.resize(b.cells.size());
  for (std::size_t i = 0; i < b.cells.size(); ++i) mean_prev[i] = occOf(b.cells[i]), seen_prev[i] = b.cells[i].weight > 0;
  std::size_t offset = 0;
  for (int s = b.scale + 1; s <= kBlockMaxScale; ++s) {
    const int n = cellsPerEdge(s), nc = 2 * n;
    Cell* pmax = b.pyr_max.data() + offset;
    Cell* pmin = b.pyr_min.data() + offset;
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
          Cell mx, mn;
          float fmx = kNoMax, fmn = kNoMin;
          int observed = 0;
          for (int k = 0; k < 8; ++k) {
            const std::size_t ci = std::size_t((2 * x + (k & 1)) + nc * ((2 * y + ((k >> 1) & 1)) + nc * (2 * z + (k >> 2))));
            const Cell& a = child_max[ci];
            const Cell& c = child_min[ci];
            observed += a.observed ? 1 : 0;
            if (a.weight && fieldOf(a) > fmx) fmx = fieldOf(a), mx = a;
            if (c.weight && fieldOf(c) < fmn) fmn = fieldOf(c), mn = c;
          }
          const std::size_t pi = std::size_t(x + n * (y + n * z));
          mx.observed = mn.observed = observed == 8;
          pmax[pi] = mx;
          pmin[pi] = mn;
          float sum = 0;
          int seen = 0;
          for (int k = 0; k < 8; ++k) {
            const std::size_t ci = std::size_t((2 * x + (k & 1)) + nc * ((2 * y + ((k >> 1) & 1)) + nc * (2 * z + (k >> 2))));
            if (seen_prev[ci]) sum += mean_prev[ci], ++seen;
          }
          mean_next.resize(std::size_t(cellCount(s)));
          seen_next.resize(mean_next.size());
          mean_next[pi] = seen ? sum / float(seen) : 0.f;
          seen_next[pi] = seen > 0;
          b.pyr_mean[offset + pi] = std::int16_t(fastRound(mean_next[pi] * kOccScale));
        }
    child_max = pmax;
    child_min = pmin;
    std::swap(mean_prev, mean_next);
    std::swap(seen_prev, seen_next);
    offset += std::size_t(cellCount(s));
  }
  // Block-level summary: the single coarsest cell (or the cells themselves at scale 3).
  if (b.scale == kBlockMaxScale) {
    const Cell& c = b.cells[0];
    b.max_field = c.weight ? fieldOf(c) : kNoMax;
    b.min_field = c.weight ? fieldOf(c) : kNoMin;
    b.observed = c.observed;
  } else {
    const Cell& mx = b.pyr_max.back();
    const Cell& mn = b.pyr_min.back();
    b.max_field = mx.weight ? fieldOf(mx) : kNoMax;
    b.min_field = mn.weight ? fieldOf(mn) : kNoMin;
    b.observed = mx.observed;
  }
}

void OccupancyMap::Impl::summariseNode(Node& n) {
  if (!n.hasChildren()) {
    n.min_field = n.data.weight ? fieldOf(n.data) : kNoMin;
    n.max_field = n.data.weight ? fieldOf(n.data) : kNoMax;
    n.observed = n.data.observed;
    return;
  }
  float mn = kNoMin, mx = kNoMax;
  int observed = 0;
  for (int c = 0; c < 8; ++c) {
    const std::int32_t ci = n.child[std::size_t(c)];
    if (ci < 0) continue;
    if (n.child_is_block & (1u << c)) {
      const Block& b = blocks[std::size_t(ci)];
      mn = std::min(mn, b.min_field), mx = std::max(mx, b.max_field);
      observed += b.observed;
    } else {
      const Node& ch = nodes[std::size_t(ci)];
      mn = std::min(mn, ch.min_field), mx = std::max(mx, ch.max_field);
      observed += ch.observed;
    }
  }
  n.min_field = mn;
  n.max_field = mx;
  n.observed = observed == 8;
}

std::optional<VoxelData> OccupancyMap::Impl::dataAt(const Eigen::Vector3i& voxel, int scale) const {
  if (!inside(voxel)) return std::nullopt;
  VoxelData d;
  if (const Block* b = findBlock(voxel)) {
    const Eigen::Vector3i local(voxel.x() & 7, voxel.y() & 7, voxel.z() & 7);
    const Cell* c;
    if (scale <= b->scale || b->scale == kBlockMaxScale) {
      const int s = b->scale;
      const std::size_t i = b->index(local.x() >> s, local.y() >> s, local.z() >> s);
      c = &b->cells[i];
      d.scale = s;
      if (!b->ids.empty()) {
        d.segment = b->ids[i];
        d.b = b->rgb[3 * i], d.g = b->rgb[3 * i + 1], d.r = b->rgb[3 * i + 2];
      }
    } else {
      const int s = std::min(scale, kBlockMaxScale);
      std::size_t offset = 0;
      for (int t = b->scale + 1; t < s; ++t) offset += std::size_t(cellCount(t));
      const int n = cellsPerEdge(s);
      const std::size_t pi = offset + std::size_t((local.x() >> s) + n * ((local.y() >> s) + n * (local.z() >> s)));
      c = &b->pyr_max[pi];
      d.scale = s;
      d.mean_occupancy = b->pyr_mean[pi] / kOccScale;
    }
    if (!c->observed && !c->weight) return std::nullopt;
    d.occupancy = occOf(*c);
    if (d.scale == b->scale) d.mean_occupancy = d.occupancy;
    d.weight = c->weight;
    d.observed = c->observed;
    return d;
  }
  const Node& n = nodes[std::size_t(deepestNode(voxel))];
  if (n.hasChildren() || !n.data.weight) return std::nullopt;  // an empty child slot: never observed
  d.occupancy = d.mean_occupancy = occOf(n.data);
  d.weight = n.data.weight;
  d.observed = n.data.observed;
  d.scale = int(std::lround(std::log2(n.size)));
  return d;
}

// ---- public API ------------------------------------------------------------------------

OccupancyMap::OccupancyMap(const MapConfig& cfg) : impl_(std::make_shared<Impl>(cfg)) {}
OccupancyMap::~OccupancyMap() = default;
OccupancyMap::OccupancyMap(OccupancyMap&&) noexcept = default;
OccupancyMap& OccupancyMap::operator=(OccupancyMap&&) noexcept = default;
OccupancyMap::OccupancyMap(const OccupancyMap&) = default;
OccupancyMap& OccupancyMap::operator=(const OccupancyMap&) = default;

const std::vector<Eigen::Vector3i>& OccupancyMap::lastChangedBlocks() const { return impl_->changed_blocks; }
Eigen::AlignedBox3i OccupancyMap::lastChangedVoxels() const { return impl_->changed_voxels; }
bool OccupancyMap::shared() const { return impl_.use_count() > 1; }
void OccupancyMap::trackChanges(bool on) {
  if (impl_->track_changes == on) return;
  if (impl_.use_count() > 1) impl_ = std::make_shared<Impl>(*impl_);  // copy-on-write
  impl_->track_changes = on;
}

const MapConfig& OccupancyMap::config() const { return impl_->cfg; }
double OccupancyMap::voxelSize() const { return impl_->v; }
std::size_t OccupancyMap::blockCount() const { return impl_->block_of.size(); }
std::size_t OccupancyMap::nodeCount() const { return impl_->nodes.size() - impl_->free_nodes.size(); }

std::size_t OccupancyMap::memoryBytes() const {
  const Impl& m = *impl_;
  std::size_t bytes = m.nodes.capacity() * sizeof(Node) + m.blocks.capacity() * sizeof(Block);
  for (const Block& b : m.blocks) {
    if (!b.alive) continue;
    bytes += b.cells.capacity() * sizeof(Cell) + (b.pyr_max.capacity() + b.pyr_min.capacity()) * sizeof(Cell) + b.pyr_mean.capacity() * sizeof(std::int16_t) +
             b.rgb.capacity() + b.ids.capacity() * sizeof(std::uint32_t) + b.votes.capacity() + b.colour_w.capacity();
  }
  bytes += m.block_of.bucket_count() * (sizeof(std::uint64_t) + sizeof(std::int32_t) + 8);
  return bytes;
}

std::optional<VoxelData> OccupancyMap::data(const Vec3& p, int scale) const {
  return impl_->dataAt(impl_->voxelIndex(p), scale);
}

Occupancy OccupancyMap::state(const Vec3& p, int scale) const {
  const auto d = data(p, scale);
  if (!d || !d->observed || !d->weight) return Occupancy::Unknown;
  if (d->occupancy > impl_->cfg.occupied_threshold) return Occupancy::Occupied;
  if (d->occupancy < impl_->cfg.free_threshold) return Occupancy::Free;
  return Occupancy::Unknown;
}

std::uint32_t OccupancyMap::segmentAt(const Vec3& p) const {
  const auto d = data(p, 0);
  if (!d || !d->weight) return kNotMapped;
  return d->occupancy > impl_->cfg.occupied_threshold ? d->segment : kNoId;
}

std::optional<float> OccupancyMap::interpOccupancy(const Vec3& p) const {
  // Samples at voxel centres: p = (i + 0.5) v.
  const double v = impl_->v;
  const Vec3 q = p / v - Vec3::Constant(0.5);
  const Eigen::Vector3i base(int(std::floor(q.x())), int(std::floor(q.y())), int(std::floor(q.z())));
  const Vec3 f = q - base.cast<double>();
  float acc = 0;
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector3i o((k & 1), (k >> 1) & 1, (k >> 2) & 1);
    const auto d = impl_->dataAt(base + o + Eigen::Vector3i::Constant(impl_->half), 0);
    if (!d || !d->weight) return std::nullopt;
    const double w = (o.x() ? f.x() : 1 - f.x()) * (o.y() ? f.y() : 1 - f.y()) * (o.z() ? f.z() : 1 - f.z());
    acc += float(w) * d->occupancy;
  }
  return acc;
}

std::optional<Vec3> OccupancyMap::gradient(const Vec3& p) const {
  const double h = impl_->v;
  Vec3 g;
  for (int a = 0; a < 3; ++a) {
    Vec3 e = Vec3::Zero();
    e[a] = h;
    const auto hi = interpOccupancy(p + e), lo = interpOccupancy(p - e);
    if (!hi || !lo) return std::nullopt;
    g[a] = (*hi - *lo) / (2 * h);
  }
  return g;
}

float OccupancyMap::maxOccupancy(const Eigen::AlignedBox3d& box) const {
  const Impl& m = *impl_;
  const Eigen::Vector3i lo = m.voxelIndex(box.min()), hi = m.voxelIndex(box.max());
  if (!m.inside(lo) || !m.inside(hi)) return std::numeric_limits<float>::infinity();
  float best = -std::numeric_limits<float>::infinity();
  // Walk the tree: whole octants inside the box use their summary, others recurse.
  std::function<bool(std::int32_t)> visit = [&](std::int32_t ni) -> bool {
    const Node& n = m.nodes[std::size_t(ni)];
    const Eigen::Vector3i nlo = n.corner, nhi = n.corner + Eigen::Vector3i::Constant(n.size - 1);
    if ((nhi.array() < lo.array()).any() || (nlo.array() > hi.array()).any()) return true;
    if (!n.hasChildren()) {
      if (!n.data.observed) return false;
      best = std::max(best, occOf(n.data));
      return true;
    }
    const int hs = n.size / 2;
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3i clo = n.corner + Eigen::Vector3i((c & 1) * hs, ((c >> 1) & 1) * hs, ((c >> 2) & 1) * hs);
      const Eigen::Vector3i chi = clo + Eigen::Vector3i::Constant(hs - 1);
      if ((chi.array() < lo.array()).any() || (clo.array() > hi.array()).any()) continue;
      const std::int32_t ci = n.child[std::size_t(c)];
      if (ci < 0) return false;  // unknown part
      if (n.child_is_block & (1u << c)) {
        const Block& b = m.blocks[std::size_t(ci)];
        const int s = b.scale, nc = cellsPerEdge(s);
        for (int z = 0; z < nc; ++z)
          for (int y = 0; y < nc; ++y)
            for (int x = 0; x < nc; ++x) {
              const Eigen::Vector3i vlo = clo + Eigen::Vector3i(x << s, y << s, z << s);
              const Eigen::Vector3i vhi = vlo + Eigen::Vector3i::Constant((1 << s) - 1);
              if ((vhi.array() < lo.array()).any() || (vlo.array() > hi.array()).any()) continue;
              const Cell& cell = b.cells[b.index(x, y, z)];
              if (!cell.observed || !cell.weight) return false;
              best = std::max(best, occOf(cell));
            }
      } else if (!visit(ci)) {
        return false;
      }
    }
    return true;
  };
  if (!visit(0)) return std::numeric_limits<float>::infinity();
  return best;
}

void OccupancyMap::forEachOccupiedCell(const std::function<void(const Vec3&, double, const VoxelData&)>& f) const {
  const Impl& m = *impl_;
  const float occupied = m.cfg.occupied_threshold;
  for (const Block& b : m.blocks) {
    if (!b.alive || b.max_field <= 0) continue;  // no occupied cell inside
    const int n = cellsPerEdge(b.scale), e = 1 << b.scale;
    const Vec3 lo = m.voxelCorner(b.coord * kBlockSize);
    const double edge = e * m.v;
    for (int z = 0, i = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x, ++i) {
          const Cell& c = b.cells[std::size_t(i)];
          if (!c.weight || occOf(c) <= occupied) continue;
          VoxelData d;
          d.occupancy = d.mean_occupancy = occOf(c);
          d.weight = c.weight;
          d.observed = c.observed;
          d.scale = b.scale;
          if (!b.ids.empty()) {
            d.segment = b.ids[std::size_t(i)];
            d.b = b.rgb[3 * std::size_t(i)], d.g = b.rgb[3 * std::size_t(i) + 1], d.r = b.rgb[3 * std::size_t(i) + 2];
          }
          f(lo + Vec3(x, y, z) * edge, edge, d);
        }
  }
}

Eigen::AlignedBox3d OccupancyMap::knownBoundsK() const {
  const Impl& m = *impl_;
  Eigen::AlignedBox3i b;  // voxel indices, [min, max)
  for (const Block& k : m.blocks)
    if (k.alive) b.extend(k.coord * kBlockSize), b.extend(k.coord * kBlockSize + Eigen::Vector3i::Constant(kBlockSize));
  for (const Node& n : m.nodes)
    if (n.alive && !n.hasChildren() && n.data.weight > 0) b.extend(n.corner), b.extend(n.corner + Eigen::Vector3i::Constant(n.size));
  if (b.isEmpty()) return {};
  const Eigen::Vector3i h = Eigen::Vector3i::Constant(m.half);
  return {(b.min() - h).cast<double>() * m.v, (b.max() - h).cast<double>() * m.v};
}

void OccupancyMap::forEachBlock(const std::function<void(const BlockView&)>& f) const {
  const Impl& m = *impl_;
  for (const Block& b : m.blocks) {
    if (!b.alive) continue;
    BlockView view;
    view.coord = b.coord;
    view.scale = b.scale;
    view.cells_per_edge = cellsPerEdge(b.scale);
    view.cell = [&b](int x, int y, int z) {
      const std::size_t i = b.index(x, y, z);
      VoxelData d;
      d.occupancy = occOf(b.cells[i]);
      d.weight = b.cells[i].weight;
      d.observed = b.cells[i].observed;
      d.scale = b.scale;
      if (!b.ids.empty()) {
        d.segment = b.ids[i];
        d.b = b.rgb[3 * i], d.g = b.rgb[3 * i + 1], d.r = b.rgb[3 * i + 2];
      }
      return d;
    };
    f(view);
  }
}

std::vector<std::string> OccupancyMap::checkInvariants() const {
  const Impl& m = *impl_;
  std::vector<std::string> errors;
  auto err = [&](std::string s) {
    if (errors.size() < 50) errors.push_back(std::move(s));
  };
  std::size_t blocks_in_tree = 0;
  std::function<void(std::int32_t)> visit = [&](std::int32_t ni) {
    const Node& n = m.nodes[std::size_t(ni)];
    if (!n.alive) err(fmt::format("node {} reachable but dead", ni));
    if (!n.hasChildren()) return;
    int observed = 0;
    for (int c = 0; c < 8; ++c) {
      const std::int32_t ci = n.child[std::size_t(c)];
      if (ci < 0) continue;
      float cmin, cmax;
      bool cobs;
      if (n.child_is_block & (1u << c)) {
        const Block& b = m.blocks[std::size_t(ci)];
        ++blocks_in_tree;
        if (n.size != 2 * kBlockSize) err(fmt::format("block {} under a node of size {}", ci, n.size));
        if (b.parent != ni) err(fmt::format("block {} has parent {}, expected {}", ci, b.parent, ni));
        auto it = m.block_of.find(blockKey(b.coord));
        if (it == m.block_of.end() || it->second != ci) err(fmt::format("block {} missing from the hash", ci));
        cmin = b.min_field, cmax = b.max_field, cobs = b.observed;
        bool all = true;
        for (const Cell& cell : b.cells) all = all && cell.observed;
        if (all != b.observed) err(fmt::format("block {} observed flag {} but cells say {}", ci, b.observed, all));
        // The id lookup relies on these: a cell has votes exactly when it has an id, and a
        // cell with an id is observed.
        for (std::size_t i = 0; i < b.ids.size(); ++i) {
          if ((b.votes[i] > 0) != (b.ids[i] != kNoId)) {
            err(fmt::format("block {} cell {}: id {} with {} votes", ci, i, b.ids[i], b.votes[i]));
            break;
          }
          if (b.ids[i] != kNoId && b.cells[i].weight == 0) {
            err(fmt::format("block {} cell {}: id {} in an unobserved cell", ci, i, b.ids[i]));
            break;
          }
        }
      } else {
        const Node& ch = m.nodes[std::size_t(ci)];
        if (ch.parent != ni) err(fmt::format("node {} has parent {}, expected {}", ci, ch.parent, ni));
        if (ch.size * 2 != n.size) err(fmt::format("node {} of size {} under size {}", ci, ch.size, n.size));
        visit(ci);
        cmin = ch.min_field, cmax = ch.max_field, cobs = ch.observed;
      }
      if (cmin < n.min_field - 1e-4f) err(fmt::format("child min {} < parent min {} at node {}", cmin, n.min_field, ni));
      if (cmax > n.max_field + 1e-4f) err(fmt::format("child max {} > parent max {} at node {}", cmax, n.max_field, ni));
      observed += cobs;
    }
    if ((observed == 8) != n.observed) err(fmt::format("node {} observed {} but {} of 8 children are", ni, n.observed, observed));
  };
  visit(0);
  if (blocks_in_tree != m.block_of.size())
    err(fmt::format("{} blocks in the tree but {} in the hash", blocks_in_tree, m.block_of.size()));
  return errors;
}

}  // namespace fa::map
