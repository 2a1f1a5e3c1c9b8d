#include "fa/explore/gain.hpp"

#include <algorithm>
#include <cmath>

namespace fa::explore {

double entropyBits(double l) {
  const double p = 1 / (1 + std::exp(-l));
  if (p <= 0 || p >= 1) return 0;
  return -p * std::log2(p) - (1 - p) * std::log2(1 - p);
}

Gain informationGain(const MapView& view, const Vec3& p, const GainConfig& cfg) {
  return informationGain([&view](const Vec3& q, int scale, bool& occupied) { return view.cellLogOdds(q, scale, occupied); },
                         view.voxelSize(), p, cfg);
}

Gain informationGain(const OccupancyField& field, double voxel, const Vec3& p, const GainConfig& cfg) {
  Gain g;
  const int na = std::max(1, cfg.azimuth), np = std::max(1, cfg.polar);
  const int first = std::max(1, int(std::ceil(cfg.near / cfg.step - 1e-9)));
  const int last = std::max(first, int(std::lround(cfg.range / cfg.step)));
  const int steps = last - first + 1;
  // The map scale whose cells match the step (step 0.1 m at 5 cm voxels: scale 1).
  const int scale = std::clamp(int(std::floor(std::log2(cfg.step / voxel + 1e-9))), 0, 3);
  const double floor = std::clamp(cfg.settled_bits, 0.0, 0.999), rescale = 1 / (1 - floor);
  const auto worth = [&](double bits) { return std::max(0.0, bits - floor) * rescale; };
  g.columns.assign(std::size_t(na), 0.0);
  for (int a = 0; a < na; ++a) {
    const double az = 2 * M_PI * a / na;
    double col = 0;
    for (int e = 0; e < np; ++e) {
      const double el = cfg.pitch - cfg.vfov / 2 + cfg.vfov * (e + 0.5) / np;
      const Vec3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      double sum = 0;
      // March from the centre (a surface nearer than the near plane blocks the ray), count
      // entropy from the near plane on.
      for (int k = 1; k <= last; ++k) {
        bool occupied = false;
        const auto l = field(p + d * (k * cfg.step), scale, occupied);
        if (occupied) break;
        if (k >= first) sum += l ? worth(entropyBits(*l)) : 1.0;
      }
      col += sum / steps;
    }
    g.columns[std::size_t(a)] = col / np;
  }
  // Best window of columns as wide as the horizontal field of view (circular).
  const int w = std::clamp(int(std::lround(cfg.hfov / (2 * M_PI) * na)), 1, na);
  g.gain = -1;
  for (int a = 0; a < na; ++a) {
    double s = 0;
    for (int k = 0; k < w; ++k) s += g.columns[std::size_t((a + k) % na)];
    s /= w;
    if (s > g.gain + 1e-12) {
      g.gain = s;
      g.yaw = std::remainder(2 * M_PI * (a + (w - 1) / 2.0) / na, 2 * M_PI);
    }
  }
  return g;
}

}  // namespace fa::explore
