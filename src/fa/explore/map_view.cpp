#include "fa/explore/map_view.hpp"

#include <cmath>
#include <vector>

namespace fa::explore {

using map::Occupancy;

map::Occupancy cellState(const map::OccupancyMap& m, const Vec3& p_K, int scale) {
  const auto d = m.data(p_K, scale);
  if (!d || !d->weight) return Occupancy::Unknown;
  if (d->occupancy > m.config().occupied_threshold) return Occupancy::Occupied;  // max-pooled: any voxel
  if (d->observed && d->occupancy < m.config().free_threshold) return Occupancy::Free;
  return Occupancy::Unknown;
}

MapView::MapView(const submap::SubmapManager& submaps) : submaps_(submaps), voxel_(submaps.mapConfig().voxel_size) {}

map::Occupancy MapView::state(const Vec3& p_W, int scale) const {
  bool free = false;
  for (std::size_t i = 0; i < submaps_.size(); ++i) {
    const auto& s = submaps_.submap(i);
    const Occupancy o = cellState(s.map, s.T_KW * p_W, scale);
    if (o == Occupancy::Occupied) return o;
    free |= o == Occupancy::Free;
  }
  return free ? Occupancy::Free : Occupancy::Unknown;
}

bool MapView::freePoint(const Vec3& p_W) const {
  const Occupancy o = state(p_W, check_scale_);
  if (o == Occupancy::Free) return true;
  return o == Occupancy::Unknown && free_radius_ > 0 && (p_W - free_centre_).norm() <= free_radius_;
}

bool MapView::freeSphere(const Vec3& c, double r) const {
  // The centre and 26 points (the 3 x 3 x 3 directions) on the sphere and on half of it:
  // between two directions (45 degrees apart at most) an edge can reach 2.4 % of r inside.
  static const std::vector<Vec3> dirs = [] {
    std::vector<Vec3> d;
    for (int z = -1; z <= 1; ++z)
      for (int y = -1; y <= 1; ++y)
        for (int x = -1; x <= 1; ++x)
          if (x || y || z) d.push_back(Vec3(x, y, z).normalized());
    return d;
  }();
  if (!freePoint(c)) return false;
  for (const Vec3& d : dirs)
    if (!freePoint(c + r * d) || !freePoint(c + 0.5 * r * d)) return false;
  return true;
}

bool MapView::freeSegment(const Vec3& a, const Vec3& b, double r, double step) const {
  if (!freeSphere(a, r) || !freeSphere(b, r)) return false;
  const Vec3 d = b - a;
  const double L = d.norm();
  if (L < 1e-9) return true;
  const Vec3 u = d / L;
  // Two directions perpendicular to the segment: the shell lines at +-e1, +-e2.
  const Vec3 e1 = (std::abs(u.z()) < 0.9 ? u.cross(Vec3::UnitZ()) : u.cross(Vec3::UnitX())).normalized();
  const Vec3 e2 = u.cross(e1);
  // The centre line, 16 shell lines at r (every 22.5 degrees: between two, an edge reaches
  // 2 % of r inside) and 8 at r / 2.
  Vec3 offsets[25];
  offsets[0] = Vec3::Zero();
  for (int i = 0; i < 16; ++i) {
    const double a = 2 * M_PI * i / 16;
    offsets[1 + i] = r * (std::cos(a) * e1 + std::sin(a) * e2);
  }
  for (int i = 0; i < 8; ++i) offsets[17 + i] = 0.5 * offsets[1 + 2 * i];
  const int n = std::max(1, int(std::ceil(L / step)));
  for (int i = 0; i <= n; ++i) {
    const Vec3 p = a + d * (double(i) / n);
    for (const Vec3& o : offsets)
      if (!freePoint(p + o)) return false;
  }
  return true;
}

std::optional<float> MapView::logOdds(const Vec3& p_W, int scale, bool& occupied) const {
  occupied = false;
  std::optional<float> best;
  for (std::size_t i = 0; i < submaps_.size(); ++i) {
    const auto& s = submaps_.submap(i);
    const auto d = s.map.data(s.T_KW * p_W, scale);
    if (!d || !d->weight) continue;
    if (d->occupancy > s.map.config().occupied_threshold) {
      occupied = true;
      return d->occupancy;
    }
    if (!d->observed) continue;  // partly observed and not occupied: counted as unknown
    const float l = d->mean_occupancy;
    if (!best || l > *best) best = l;
  }
  return best;
}

}  // namespace fa::explore
