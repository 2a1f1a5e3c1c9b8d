#include "fa/explore/map_view.hpp"

#include <cmath>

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
  const Occupancy o = state(p_W, 0);
  if (o == Occupancy::Free) return true;
  return o == Occupancy::Unknown && free_radius_ > 0 && (p_W - free_centre_).norm() <= free_radius_;
}

bool MapView::freeSphere(const Vec3& c, double r) const {
  if (!freePoint(c)) return false;
  static const double k = 1 / std::sqrt(3.0);
  static const Vec3 dirs[14] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}, {k, k, k},
                                {k, k, -k}, {k, -k, k}, {k, -k, -k}, {-k, k, k}, {-k, k, -k}, {-k, -k, k}, {-k, -k, -k}};
  for (const Vec3& d : dirs)
    if (!freePoint(c + r * d)) return false;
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
  // The centre line and 8 shell lines (every 45 degrees): between two lines the shell is at
  // least r cos(22.5 deg) = 0.92 r from the centre.
  const double k = r / std::sqrt(2.0);
  const Vec3 offsets[9] = {Vec3::Zero(), r * e1, -r * e1, r * e2, -r * e2, k * (e1 + e2), k * (e1 - e2), -k * (e1 + e2), -k * (e1 - e2)};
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
