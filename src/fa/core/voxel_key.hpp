#pragma once
// Integer voxel coordinates packed into one 64-bit hash key, and a hash that mixes all of
// its bits. tsl::robin_map uses power-of-two buckets: with std::hash<uint64_t> (the
// identity) only the low field (z) would pick the bucket, probe chains would explode and the
// table would grow without bound.
#include <cstdint>

#include <Eigen/Core>

namespace fa {

/// Coordinates within +-2^20 of the origin, as three biased 21-bit fields.
inline std::uint64_t packVoxelKey(const Eigen::Vector3i& c) {
  constexpr int kBias = 1 << 20;
  return (std::uint64_t(std::uint32_t(c.x() + kBias) & 0x1FFFFF) << 42) |
         (std::uint64_t(std::uint32_t(c.y() + kBias) & 0x1FFFFF) << 21) | std::uint64_t(std::uint32_t(c.z() + kBias) & 0x1FFFFF);
}
inline Eigen::Vector3i unpackVoxelKey(std::uint64_t k) {
  constexpr int kBias = 1 << 20;
  return {int((k >> 42) & 0x1FFFFF) - kBias, int((k >> 21) & 0x1FFFFF) - kBias, int(k & 0x1FFFFF) - kBias};
}

/// The 64-bit finaliser of MurmurHash3.
struct VoxelKeyHash {
  std::size_t operator()(std::uint64_t k) const noexcept {
    k ^= k >> 33;
    k *= 0xFF51AFD7ED558CCDULL;
    k ^= k >> 33;
    k *= 0xC4CEB9FE1A85EC53ULL;
    k ^= k >> 33;
    return std::size_t(k);
  }
};

}  // namespace fa
