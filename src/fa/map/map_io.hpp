#pragma once
// The binary map file of OccupancyMap::save / OccupancyMap::load (map_io.cpp).
//
// Layout, every value in the writer's byte order (little-endian on every machine we build
// for; the byte-order tag lets a reader of the other order refuse the file):
//   header  magic "FAMAP\0\0\0" (8 bytes), u32 format version, u32 byte-order tag 0x01020304,
//           u64 file size (bytes, checksum included), u32 header size (offset of the node
//           records), u32 node count, u32 block count, then MapConfig: f64 voxel_size,
//           i32 map_size, f64 near_plane, f64 far_plane, f32 log_odd_min, f32 log_odd_max,
//           i32 max_weight, u32 length + chars uncertainty_model, f32 k_sigma,
//           sigma_min_factor, sigma_max_factor, k_tau, tau_min_factor, tau_max_factor,
//           prune_threshold, free_threshold, occupied_threshold, f64 scale_1_footprint,
//           scale_2_footprint, scale_3_footprint, f32 surface_band, i32 id_vote_max, i32 threads.
//   nodes   kNodeRecordBytes each, root first: i32 corner[3] (voxels), i32 size (voxels),
//           i32 parent, i32 child[8] (node or block index, -1 = none), u8 child_is_block,
//           cell (i16 occ_q, u8 weight, u8 observed), f32 min_field, f32 max_field, u8 observed.
//   blocks  i32 coord[3] (block coordinates), i32 parent, u8 scale, u8 attribute flags
//           (kHasRgb | kHasIds | kHasVotes | kHasColourWeight), u8 observed, f32 min_field, f32 max_field, then
//           the (8 >> scale)^3 cells, the max and the min pyramid (cells of scales
//           scale+1 .. 3), and the flagged arrays: rgb (3 bytes per cell, BGR), ids (u32 per
//           cell), votes (u8 per cell), colour weights (u8 per cell).
//   u32     CRC-32 (IEEE 802.3, the one of zlib and PNG) of every byte before it.
// Only live pool entries are written, re-indexed compactly in pool order, so that
// save -> load -> save writes the same bytes.
#include <array>
#include <cstddef>
#include <cstdint>

namespace fa::map {

namespace map_file {
inline constexpr std::array<char, 8> kMagic = {'F', 'A', 'M', 'A', 'P', '\0', '\0', '\0'};
inline constexpr std::uint32_t kVersion = 1;
inline constexpr std::uint32_t kByteOrderTag = 0x01020304;
// Byte offsets of the fixed header fields.
inline constexpr std::size_t kVersionOffset = 8;
inline constexpr std::size_t kByteOrderOffset = 12;
inline constexpr std::size_t kFileSizeOffset = 16;
inline constexpr std::size_t kHeaderSizeOffset = 24;
inline constexpr std::size_t kNodeCountOffset = 28;
inline constexpr std::size_t kBlockCountOffset = 32;
inline constexpr std::size_t kConfigOffset = 36;
inline constexpr std::size_t kNodeRecordBytes = 66;
inline constexpr std::size_t kChecksumBytes = 4;
// Block attribute flags.
inline constexpr std::uint8_t kHasRgb = 1, kHasIds = 2, kHasVotes = 4, kHasColourWeight = 8;
}  // namespace map_file

/// CRC-32 (IEEE 802.3 polynomial, reflected, initial and final value 0xFFFFFFFF) of
/// `size` bytes; `crc32("123456789") == 0xCBF43926`.
std::uint32_t crc32(const void* data, std::size_t size);

}  // namespace fa::map
