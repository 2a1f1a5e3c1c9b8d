#include "fa/explore/frontiers.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <stdexcept>

#include <fmt/format.h>

namespace fa::explore {

using map::Occupancy;

namespace {

std::uint64_t pack(const Eigen::Vector3i& c) {
  auto u = [](int v) { return std::uint64_t(std::uint32_t(v + (1 << 20)) & 0x1FFFFF); };
  return u(c.x()) | (u(c.y()) << 21) | (u(c.z()) << 42);
}
Eigen::Vector3i unpack(std::uint64_t k) {
  auto s = [](std::uint64_t v) { return int(v & 0x1FFFFF) - (1 << 20); };
  return {s(k), s(k >> 21), s(k >> 42)};
}
Vec3 centreOf(const Eigen::Vector3i& c, double cell) { return (c.cast<double>() + Vec3::Constant(0.5)) * cell; }

const Eigen::Vector3i kFaces[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};

}  // namespace

std::vector<Eigen::Vector3i> scanFrontiers(const map::OccupancyMap& m, double cell, const Eigen::AlignedBox3i& cells) {
  const int scale = int(std::lround(std::log2(cell / m.voxelSize())));
  std::vector<Eigen::Vector3i> out;
  if (cells.isEmpty()) return out;
  for (int z = cells.min().z(); z <= cells.max().z(); ++z)
    for (int y = cells.min().y(); y <= cells.max().y(); ++y)
      for (int x = cells.min().x(); x <= cells.max().x(); ++x) {
        const Eigen::Vector3i c(x, y, z);
        if (cellState(m, centreOf(c, cell), scale) != Occupancy::Free) continue;
        for (const auto& f : kFaces)
          if (cellState(m, centreOf(c + f, cell), scale) == Occupancy::Unknown) {
            out.push_back(c);
            break;
          }
      }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return pack(a) < pack(b); });
  return out;
}

FrontierMap::FrontierMap(double voxel_size, double cell, double margin) : voxel_(voxel_size), cell_(cell), margin_(margin) {
  const double r = cell / voxel_size;
  scale_ = int(std::lround(std::log2(r)));
  if (scale_ < 0 || scale_ > 3 || std::abs(std::ldexp(1.0, scale_) - r) > 1e-6)
    throw std::invalid_argument(fmt::format("planner.frontier_cell ({} m) must be the voxel size ({} m) times 1, 2, 4 or 8", cell, voxel_size));
  if (!(margin >= 0)) throw std::invalid_argument("planner.frontier_margin must be >= 0");
}

void FrontierMap::clear() {
  local_.clear();
  bounds_W_.setEmpty();
}

std::size_t FrontierMap::examine(const map::OccupancyMap& m, std::size_t submap, const Eigen::AlignedBox3i& cells) {
  // One state lookup per cell of the box grown by one cell (the face neighbours), then the
  // frontier test from that grid: 1 lookup per cell instead of 7.
  const Eigen::Vector3i lo = cells.min() - Eigen::Vector3i::Ones(), hi = cells.max() + Eigen::Vector3i::Ones();
  const Eigen::Vector3i n = hi - lo + Eigen::Vector3i::Ones();
  const std::size_t total = std::size_t(n.x()) * n.y() * n.z();
  grid_.resize(total);
  std::size_t i = 0;
  for (int z = lo.z(); z <= hi.z(); ++z)
    for (int y = lo.y(); y <= hi.y(); ++y)
      for (int x = lo.x(); x <= hi.x(); ++x) grid_[i++] = std::uint8_t(cellState(m, centreOf({x, y, z}, cell_), scale_));
  auto at = [&](int x, int y, int z) { return Occupancy(grid_[std::size_t(x - lo.x()) + n.x() * (std::size_t(y - lo.y()) + std::size_t(n.y()) * (z - lo.z()))]); };
  auto& set = local_[submap];
  for (int z = cells.min().z(); z <= cells.max().z(); ++z)
    for (int y = cells.min().y(); y <= cells.max().y(); ++y)
      for (int x = cells.min().x(); x <= cells.max().x(); ++x) {
        const std::uint64_t k = pack({x, y, z});
        bool frontier = false;
        if (at(x, y, z) == Occupancy::Free)
          for (const auto& f : kFaces)
            if (at(x + f.x(), y + f.y(), z + f.z()) == Occupancy::Unknown) {
              frontier = true;
              break;
            }
        if (frontier)
          set.insert(k);
        else
          set.erase(k);
      }
  return std::size_t(cells.sizes().x() + 1) * (cells.sizes().y() + 1) * (cells.sizes().z() + 1);
}

FrontierStats FrontierMap::update(const submap::SubmapManager& submaps, const submap::SubmapChanges& changes,
                                  const Eigen::AlignedBox3d& reach_W) {
  const auto t0 = std::chrono::steady_clock::now();
  FrontierStats st;
  const int margin_cells = int(std::ceil(margin_ / cell_ - 1e-9));
  for (const auto& [id, vox] : changes.voxels) {
    if (vox.isEmpty() || id >= submaps.size()) continue;
    const auto& s = submaps.submap(id);
    const int half = s.map.config().map_size / 2;
    // Voxel grid indices [min, max) -> metres in K -> cells.
    Vec3 lo_K = (vox.min().cast<double>() - Vec3::Constant(half)) * voxel_;
    Vec3 hi_K = (vox.max().cast<double>() - Vec3::Constant(half)) * voxel_;
    if (!reach_W.isEmpty()) {
      Eigen::AlignedBox3d reach_K;  // the reach box's corners in K
      for (int c = 0; c < 8; ++c) reach_K.extend(s.T_KW * reach_W.corner(Eigen::AlignedBox3d::CornerType(c)));
      lo_K = lo_K.cwiseMax(reach_K.min());
      hi_K = hi_K.cwiseMin(reach_K.max());
      if ((hi_K.array() < lo_K.array()).any()) continue;
    }
    Eigen::AlignedBox3i cells;
    cells.min() = (lo_K / cell_).array().floor().cast<int>().matrix() - Eigen::Vector3i::Constant(margin_cells);
    cells.max() = (hi_K / cell_).array().ceil().cast<int>().matrix() + Eigen::Vector3i::Constant(margin_cells);
    st.cells_examined += examine(s.map, id, cells);
    // The observed bounds, in W (the box's corners moved by the submap's pose).
    for (int c = 0; c < 8; ++c)
      bounds_W_.extend(s.T_WK * Vec3(c & 1 ? hi_K.x() : lo_K.x(), c & 2 ? hi_K.y() : lo_K.y(), c & 4 ? hi_K.z() : lo_K.z()));
  }
  st.local = localCount();
  st.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return st;
}

std::size_t FrontierMap::localCount() const {
  std::size_t n = 0;
  for (const auto& [id, set] : local_) n += set.size();
  return n;
}

std::vector<Eigen::Vector3i> FrontierMap::local(std::size_t submap) const {
  std::vector<Eigen::Vector3i> out;
  const auto it = local_.find(submap);
  if (it == local_.end()) return out;
  std::vector<std::uint64_t> keys(it->second.begin(), it->second.end());
  std::sort(keys.begin(), keys.end());
  for (auto k : keys) out.push_back(unpack(k));
  return out;
}

std::vector<FrontierCell> FrontierMap::global(const submap::SubmapManager& submaps, std::uint64_t trusted_from) const {
  std::vector<FrontierCell> out;
  // Deterministic order: by submap, then by packed key.
  std::map<std::size_t, std::vector<std::uint64_t>> sorted;
  for (const auto& [id, set] : local_) {
    auto& v = sorted[id];
    v.assign(set.begin(), set.end());
    std::sort(v.begin(), v.end());
  }
  for (const auto& [id, keys] : sorted) {
    if (id >= submaps.size() || submaps.submap(id).keyframe_id < trusted_from) continue;
    const auto& s = submaps.submap(id);
    for (auto k : keys) {
      const Eigen::Vector3i c = unpack(k);
      const Vec3 p_W = s.T_WK * centreOf(c, cell_);
      bool known_elsewhere = false;
      for (std::size_t j = 0; j < submaps.size() && !known_elsewhere; ++j) {
        const auto& o = submaps.submap(j);
        if (j == id || o.keyframe_id < trusted_from) continue;
        known_elsewhere = cellState(o.map, o.T_KW * p_W, scale_) != Occupancy::Unknown;
      }
      if (!known_elsewhere) out.push_back({p_W, id, c});
    }
  }
  return out;
}

std::vector<FrontierCluster> clusterFrontiers(const std::vector<FrontierCell>& cells, double cell, std::size_t min_size) {
  std::unordered_map<std::uint64_t, std::size_t> index;
  std::vector<Eigen::Vector3i> key(cells.size());
  for (std::size_t i = 0; i < cells.size(); ++i) {
    key[i] = (cells[i].centre_W / cell).array().floor().cast<int>().matrix();
    index.emplace(pack(key[i]), i);
  }
  std::vector<char> seen(cells.size(), 0);
  std::vector<FrontierCluster> out;
  std::vector<std::size_t> stack;
  for (std::size_t i = 0; i < cells.size(); ++i) {
    if (seen[i]) continue;
    FrontierCluster c;
    stack = {i};
    seen[i] = 1;
    while (!stack.empty()) {
      const std::size_t a = stack.back();
      stack.pop_back();
      c.members.push_back(a);
      c.centroid_W += cells[a].centre_W;
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const auto it = index.find(pack(key[a] + Eigen::Vector3i(dx, dy, dz)));
            if (it != index.end() && !seen[it->second]) {
              seen[it->second] = 1;
              stack.push_back(it->second);
            }
          }
    }
    c.centroid_W /= double(c.members.size());
    if (c.members.size() >= min_size) out.push_back(std::move(c));
  }
  std::stable_sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.members.size() > b.members.size(); });
  return out;
}

}  // namespace fa::explore
