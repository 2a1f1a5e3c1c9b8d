#include "fa/sim/texture.hpp"

#include <cmath>

namespace fa::sim {
namespace {

inline std::uint32_t hash3(int x, int y, int z, std::uint32_t seed) {
  std::uint32_t h = seed * 0x9E3779B1u ^ std::uint32_t(x) * 0x85EBCA77u ^ std::uint32_t(y) * 0xC2B2AE3Du ^
                    std::uint32_t(z) * 0x27D4EB2Fu;
  h ^= h >> 15;
  h *= 0x2C1B3C6Du;
  h ^= h >> 12;
  h *= 0x297A2D39u;
  h ^= h >> 15;
  return h;
}

// Lattice values come from a 64^3 table (256 KiB, fits L2) instead of hashing each corner:
// texturing dominated the render time with per-corner hashing. The seed shifts the
// table origin, so different materials still see different noise.
constexpr int kLatticeBits = 6, kLattice = 1 << kLatticeBits, kLatticeMask = kLattice - 1;
struct LatticeTable {
  float v[kLattice * kLattice * kLattice];
  LatticeTable() {
    for (int i = 0; i < kLattice * kLattice * kLattice; ++i) v[i] = (hash3(i, i >> 6, i >> 12, 0x5eed) & 0xFFFFFF) / float(0xFFFFFF);
  }
};
const LatticeTable& table() {
  static const LatticeTable t;
  return t;
}
inline float lattice(int x, int y, int z, std::uint32_t seed) {
  const int ox = int(seed & 63u), oy = int((seed >> 6) & 63u), oz = int((seed >> 12) & 63u);
  return table().v[(((z + oz) & kLatticeMask) << (2 * kLatticeBits)) | (((y + oy) & kLatticeMask) << kLatticeBits) |
                   ((x + ox) & kLatticeMask)];
}
inline float smooth(float t) { return t * t * (3 - 2 * t); }
inline float fract(float x) { return x - std::floor(x); }

// Two in-plane coordinates of p on the face with normal n (for 2-D patterns).
inline Eigen::Vector2f planar(const Eigen::Vector3f& p, const Eigen::Vector3f& n) {
  const Eigen::Vector3f a = n.cwiseAbs();
  if (a.z() >= a.x() && a.z() >= a.y()) return {p.x(), p.y()};
  if (a.x() >= a.y()) return {p.y(), p.z()};
  return {p.x(), p.z()};
}

inline int fastFloor(float x) {
  const int i = int(x);
  return i - (x < float(i));
}

// 2-D value noise on a 256 x 256 table: 4 lookups per sample. Surfaces are textured in the
// two in-plane coordinates of their dominant axis, so 2-D noise is enough and half the cost.
constexpr int kTable2Bits = 8, kTable2 = 1 << kTable2Bits, kTable2Mask = kTable2 - 1;
struct Table2 {
  float v[kTable2 * kTable2];
  Table2() {
    for (int i = 0; i < kTable2 * kTable2; ++i) v[i] = (hash3(i & kTable2Mask, i >> kTable2Bits, 7, 0xbeef) & 0xFFFFFF) / float(0xFFFFFF);
  }
};
const Table2 kTable2Data;

inline float noise2(float x, float y, std::uint32_t seed) {
  x += float(seed & 255u);
  y += float((seed >> 8) & 255u);
  const int xi = fastFloor(x), yi = fastFloor(y);
  const float fx = smooth(x - xi), fy = smooth(y - yi);
  const int x0 = xi & kTable2Mask, x1 = (xi + 1) & kTable2Mask;
  const int y0 = (yi & kTable2Mask) << kTable2Bits, y1 = ((yi + 1) & kTable2Mask) << kTable2Bits;
  const float* t = kTable2Data.v;
  const float a = t[y0 | x0] + (t[y0 | x1] - t[y0 | x0]) * fx;
  const float b = t[y1 | x0] + (t[y1 | x1] - t[y1 | x0]) * fx;
  return a + (b - a) * fy;
}

inline float fbm2(float x, float y, std::uint32_t seed) {
  return (4.f * noise2(x, y, seed) + 2.f * noise2(2.03f * x, 2.03f * y, seed + 101) +
          noise2(4.1f * x, 4.1f * y, seed + 202)) * (1.f / 7.f);
}

}  // namespace

float valueNoise(const Eigen::Vector3f& p, std::uint32_t seed) {
  const int xi = int(std::floor(p.x())), yi = int(std::floor(p.y())), zi = int(std::floor(p.z()));
  const float fx = smooth(p.x() - xi), fy = smooth(p.y() - yi), fz = smooth(p.z() - zi);
  float c[2][2][2];
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) c[dz][dy][dx] = lattice(xi + dx, yi + dy, zi + dz, seed);
  auto lerp = [](float a, float b, float t) { return a + (b - a) * t; };
  const float x00 = lerp(c[0][0][0], c[0][0][1], fx), x10 = lerp(c[0][1][0], c[0][1][1], fx);
  const float x01 = lerp(c[1][0][0], c[1][0][1], fx), x11 = lerp(c[1][1][0], c[1][1][1], fx);
  return lerp(lerp(x00, x10, fy), lerp(x01, x11, fy), fz);
}

float fbm(const Eigen::Vector3f& p, std::uint32_t seed) {
  float sum = 0, amp = 0.5f, norm = 0;
  Eigen::Vector3f q = p;
  for (int o = 0; o < 3; ++o) {
    sum += amp * valueNoise(q, seed + o);
    norm += amp;
    amp *= 0.5f;
    q *= 2.03f;
  }
  return sum / norm;
}

Eigen::Vector3f albedo(const Material& m, const Eigen::Vector3f& p, const Eigen::Vector3f& n) {
  const float s = m.scale;
  const Eigen::Vector2f uv = planar(p, n);
  const float x = uv.x() * 10.f * s, y = uv.y() * 10.f * s;  // about 10 cm features at scale 1
  auto mix = [&](float t) -> Eigen::Vector3f { return m.base * (1 - t) + m.accent * t; };
  switch (m.pattern) {
    case Pattern::Paint: {
      // Soft stains plus a mid-frequency mottle: enough structure for feature tracking.
      const float stain = fbm2(uv.x() * 3.f * s, uv.y() * 3.f * s, m.seed);
      const float mottle = noise2(uv.x() * 18.f * s, uv.y() * 18.f * s, m.seed + 7);
      return m.base * ((0.62f + 0.55f * stain) * (0.88f + 0.2f * mottle));
    }
    case Pattern::Wood: {
      const float ring = fract((uv.x() + 0.05f * fbm2(x * 0.5f, y * 0.05f, m.seed)) * 12.f * s);
      return mix(0.6f * smooth(ring)) * (0.9f + 0.15f * noise2(x * 3.f, y * 0.3f, m.seed + 1));
    }
    case Pattern::Tiles: {
      const float tx = uv.x() * 3.3f * s, ty = uv.y() * 3.3f * s;  // 30 cm tiles at scale 1
      const float gx = fract(tx), gy = fract(ty);
      const bool grout = gx < 0.04f || gy < 0.04f;
      const float tint = lattice(fastFloor(tx), fastFloor(ty), 0, m.seed);
      return grout ? Eigen::Vector3f(m.accent) : Eigen::Vector3f(m.base * (0.88f + 0.2f * tint));
    }
    case Pattern::Fabric:
      return mix(0.35f * noise2(x * 2.f, y * 2.f, m.seed)) * (0.85f + 0.25f * fbm2(x * 0.4f, y * 0.4f, m.seed + 3));
    case Pattern::Carpet:
      return mix(0.5f * fbm2(x, y, m.seed)) * (0.8f + 0.3f * noise2(x * 4.f, y * 4.f, m.seed + 5));
    case Pattern::Metal:
      return m.base * (0.85f + 0.2f * noise2(uv.x() * 3.f, uv.y() * 200.f, m.seed));
    case Pattern::Screen: {
      const float block = lattice(fastFloor(uv.x() * 8.f * s), fastFloor(uv.y() * 16.f * s), 1, m.seed);
      return block > 0.7f ? Eigen::Vector3f(m.accent) : Eigen::Vector3f(m.base * (1.f + block));
    }
    case Pattern::Glass:
      return mix(0.6f * fbm2(uv.x() * 0.8f * s, uv.y() * 0.8f * s, m.seed));
    case Pattern::Stone:
      return mix(0.55f * fbm2(x * 0.6f, y * 0.6f, m.seed)) * (0.9f + 0.2f * noise2(x * 5.f, y * 5.f, m.seed + 9));
    case Pattern::Sign: {
      const float block = lattice(fastFloor(uv.x() * 12.f * s), fastFloor(uv.y() * 12.f * s), 2, m.seed);
      return block > 0.55f ? Eigen::Vector3f(m.accent) : Eigen::Vector3f(m.base);
    }
    case Pattern::Poster: {
      const float b = fbm2(uv.x() * 3.f * s, uv.y() * 3.f * s, m.seed);
      const float c = fbm2(uv.x() * 3.f * s, uv.y() * 3.f * s, m.seed + 11);
      return Eigen::Vector3f(m.base * (1 - b) + m.accent * b)
          .cwiseProduct(Eigen::Vector3f(0.7f + 0.6f * c, 1.f, 1.3f - 0.6f * c))
          .cwiseMin(1.f);
    }
  }
  return m.base;
}

}  // namespace fa::sim
