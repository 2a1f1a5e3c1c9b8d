// OccupancyMap::save / load: the binary map file described in map_io.hpp.
#include "fa/map/map_io.hpp"

#include <bit>
#include <cstring>
#include <string>
#include <type_traits>

#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/map/map_impl.hpp"

namespace fa::map {
namespace fs = std::filesystem;
using namespace map_file;

namespace {

static_assert(std::endian::native == std::endian::little || std::endian::native == std::endian::big,
              "mixed-endian machines are not supported");
static_assert(sizeof(Cell) == 4 && std::is_trivially_copyable_v<Cell>, "cells are written as raw 4-byte records");

constexpr std::uint32_t kCrcPolynomial = 0xEDB88320u;  // 0x04C11DB7 bit-reversed
constexpr std::uint32_t kCrcInit = 0xFFFFFFFFu;
constexpr std::size_t kFixedHeaderBytes = kConfigOffset;
constexpr std::size_t kBlockRecordBytes = 27;  // the fixed part of a block record, before its arrays
constexpr std::uint32_t kMaxModelNameBytes = 64;  // sanity bound of the uncertainty_model string

constexpr std::uint32_t byteSwapped(std::uint32_t v) {
  return (v >> 24) | ((v >> 8) & 0xFF00u) | ((v << 8) & 0xFF0000u) | (v << 24);
}

constexpr std::array<std::uint32_t, 256> makeCrcTable() {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? kCrcPolynomial ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<std::uint32_t, 256> kCrcTable = makeCrcTable();

/// Cells of the min / max pyramid of a block at `scale` (scales scale+1 .. 3).
std::size_t pyramidCells(int scale) {
  std::size_t n = 0;
  for (int s = scale + 1; s <= kBlockMaxScale; ++s) n += std::size_t(cellCount(s));
  return n;
}

class Writer {
 public:
  template <class T>
  void put(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    buf_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  template <class T>
  void putArray(const std::vector<T>& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    buf_.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  }
  void putString(const std::string& s) {
    put(std::uint32_t(s.size()));
    buf_.append(s);
  }
  template <class T>
  void patch(std::size_t offset, const T& v) { std::memcpy(buf_.data() + offset, &v, sizeof(T)); }
  std::size_t size() const { return buf_.size(); }
  std::string& bytes() { return buf_; }

 private:
  std::string buf_;
};

/// Bounded reads from the checked file contents; running past the end means the counts
/// in the file contradict its size.
class Reader {
 public:
  Reader(const fs::path& file, const unsigned char* data, std::size_t size) : file_(file), data_(data), size_(size) {}
  template <class T>
  T get() {
    static_assert(std::is_trivially_copyable_v<T>);
    need(sizeof(T));
    T v;
    std::memcpy(&v, data_ + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  template <class T>
  void getArray(std::vector<T>& v, std::size_t count) {
    need(count * sizeof(T));
    v.resize(count);
    if (count > 0) std::memcpy(v.data(), data_ + pos_, count * sizeof(T));  // an empty vector's data() may be null
    pos_ += count * sizeof(T);
  }
  std::string getString(std::uint32_t max_bytes) {
    const auto n = get<std::uint32_t>();
    if (n > max_bytes) fail(fmt::format("string of {} bytes in the header (at most {} expected)", n, max_bytes));
    need(n);
    std::string s(reinterpret_cast<const char*>(data_ + pos_), n);
    pos_ += n;
    return s;
  }
  std::size_t pos() const { return pos_; }
  std::size_t left() const { return size_ - pos_; }
  [[noreturn]] void fail(const std::string& what) const { throw InputError(file_, "inconsistent map file: " + what); }

 private:
  void need(std::size_t n) const {
    if (n > size_ - pos_) fail(fmt::format("a record at byte {} runs past the end of the data", pos_));
  }
  const fs::path& file_;
  const unsigned char* data_;
  std::size_t size_, pos_ = 0;
};

void putConfig(Writer& w, const MapConfig& c) {
  w.put(c.voxel_size);
  w.put(std::int32_t(c.map_size));
  w.put(c.near_plane);
  w.put(c.far_plane);
  w.put(c.log_odd_min);
  w.put(c.log_odd_max);
  w.put(std::int32_t(c.max_weight));
  w.putString(c.uncertainty_model);
  w.put(c.k_sigma);
  w.put(c.sigma_min_factor);
  w.put(c.sigma_max_factor);
  w.put(c.k_tau);
  w.put(c.tau_min_factor);
  w.put(c.tau_max_factor);
  w.put(c.prune_threshold);
  w.put(c.free_threshold);
  w.put(c.occupied_threshold);
  w.put(c.scale_1_footprint);
  w.put(c.scale_2_footprint);
  w.put(c.scale_3_footprint);
  w.put(c.surface_band);
  w.put(std::int32_t(c.id_vote_max));
  w.put(std::int32_t(c.threads));
}

MapConfig getConfig(Reader& r) {
  MapConfig c;
  c.voxel_size = r.get<double>();
  c.map_size = r.get<std::int32_t>();
  c.near_plane = r.get<double>();
  c.far_plane = r.get<double>();
  c.log_odd_min = r.get<float>();
  c.log_odd_max = r.get<float>();
  c.max_weight = r.get<std::int32_t>();
  c.uncertainty_model = r.getString(kMaxModelNameBytes);
  c.k_sigma = r.get<float>();
  c.sigma_min_factor = r.get<float>();
  c.sigma_max_factor = r.get<float>();
  c.k_tau = r.get<float>();
  c.tau_min_factor = r.get<float>();
  c.tau_max_factor = r.get<float>();
  c.prune_threshold = r.get<float>();
  c.free_threshold = r.get<float>();
  c.occupied_threshold = r.get<float>();
  c.scale_1_footprint = r.get<double>();
  c.scale_2_footprint = r.get<double>();
  c.scale_3_footprint = r.get<double>();
  c.surface_band = r.get<float>();
  c.id_vote_max = r.get<std::int32_t>();
  c.threads = r.get<std::int32_t>();
  return c;
}

void putCell(Writer& w, const Cell& c) {
  w.put(c.occ_q);
  w.put(c.weight);
  w.put(c.observed);
}

Cell getCell(Reader& r) {
  Cell c;
  c.occ_q = r.get<std::int16_t>();
  c.weight = r.get<std::uint8_t>();
  c.observed = r.get<std::uint8_t>();
  return c;
}

bool getBool(Reader& r, const char* what) {
  const auto b = r.get<std::uint8_t>();
  if (b > 1) r.fail(fmt::format("{} flag is {}, expected 0 or 1", what, b));
  return b != 0;
}

Eigen::Vector3i childCorner(const Node& n, int c) {
  const int hs = n.size / 2;
  return n.corner + Eigen::Vector3i((c & 1) * hs, ((c >> 1) & 1) * hs, ((c >> 2) & 1) * hs);
}

// Marks every node and block reachable from the root.
void markReachable(const OccupancyMap::Impl& m, std::vector<std::uint8_t>& node_live, std::vector<std::uint8_t>& block_live) {
  node_live.assign(m.nodes.size(), 0);
  block_live.assign(m.blocks.size(), 0);
  std::vector<std::int32_t> stack{0};
  while (!stack.empty()) {
    const std::int32_t ni = stack.back();
    stack.pop_back();
    node_live[std::size_t(ni)] = 1;
    const Node& n = m.nodes[std::size_t(ni)];
    for (int c = 0; c < 8; ++c) {
      const std::int32_t ci = n.child[std::size_t(c)];
      if (ci < 0) continue;
      if (n.child_is_block & (1u << c)) block_live[std::size_t(ci)] = 1;
      else stack.push_back(ci);
    }
  }
}

// Checks the decoded pools form one octree rooted at node 0 that matches the geometry:
// walks down from the root, so every corner is validated before its children's.
void checkTree(Reader& r, const MapConfig& cfg, const std::vector<Node>& nodes, const std::vector<Block>& blocks) {
  const Node& root = nodes[0];
  if (root.parent != -1 || root.corner != Eigen::Vector3i::Zero() || root.size != cfg.map_size)
    r.fail(fmt::format("node 0 is not the root (parent {}, size {}, map size {})", root.parent, root.size, cfg.map_size));
  std::vector<std::uint8_t> node_seen(nodes.size(), 0), block_seen(blocks.size(), 0);
  std::vector<std::int32_t> queue{0};
  node_seen[0] = 1;
  for (std::size_t q = 0; q < queue.size(); ++q) {
    const std::int32_t i = queue[q];
    const Node& n = nodes[std::size_t(i)];
    for (int c = 0; c < 8; ++c) {
      const std::int32_t ci = n.child[std::size_t(c)];
      const bool is_block = n.child_is_block & (1u << c);
      if (ci < 0) {
        if (ci != -1 || is_block) r.fail(fmt::format("node {} child {} is {} (block flag {})", i, c, ci, is_block));
        continue;
      }
      if (n.size == kBlockSize) r.fail(fmt::format("node {} of size {} has children", i, n.size));
      const Eigen::Vector3i corner = childCorner(n, c);
      if (is_block) {
        if (std::size_t(ci) >= blocks.size()) r.fail(fmt::format("node {} child {} is block {} of {}", i, c, ci, blocks.size()));
        const Block& b = blocks[std::size_t(ci)];
        if (n.size != 2 * kBlockSize) r.fail(fmt::format("block {} under node {} of size {}", ci, i, n.size));
        if (b.parent != i) r.fail(fmt::format("block {} has parent {}, its node is {}", ci, b.parent, i));
        if (b.coord != corner / kBlockSize) r.fail(fmt::format("block {} lies outside octant {} of node {}", ci, c, i));
        if (block_seen[std::size_t(ci)]++) r.fail(fmt::format("block {} is referenced twice", ci));
      } else {
        if (std::size_t(ci) >= nodes.size()) r.fail(fmt::format("node {} child {} is node {} of {}", i, c, ci, nodes.size()));
        const Node& ch = nodes[std::size_t(ci)];
        if (ch.parent != i) r.fail(fmt::format("node {} has parent {}, it is a child of node {}", ci, ch.parent, i));
        if (2 * ch.size != n.size || ch.corner != corner)
          r.fail(fmt::format("node {} does not fill octant {} of node {}", ci, c, i));
        if (node_seen[std::size_t(ci)]++) r.fail(fmt::format("node {} is referenced twice", ci));
        queue.push_back(ci);
      }
    }
  }
  for (std::size_t i = 0; i < nodes.size(); ++i)
    if (!node_seen[i]) r.fail(fmt::format("node {} is not in the tree", i));
  for (std::size_t i = 0; i < blocks.size(); ++i)
    if (!block_seen[i]) r.fail(fmt::format("block {} is not in the tree", i));
}

}  // namespace

std::uint32_t crc32(const void* data, std::size_t size) {
  const auto* p = static_cast<const unsigned char*>(data);
  std::uint32_t c = kCrcInit;
  for (std::size_t i = 0; i < size; ++i) c = kCrcTable[(c ^ p[i]) & 0xFFu] ^ (c >> 8);
  return c ^ kCrcInit;
}

void OccupancyMap::save(const fs::path& file) const {
  const Impl& m = *impl_;
  std::vector<std::uint8_t> node_live, block_live;
  markReachable(m, node_live, block_live);
  // Compact indices in pool order (the root stays 0).
  std::vector<std::int32_t> node_index(m.nodes.size(), -1), block_index(m.blocks.size(), -1);
  std::int32_t node_count = 0, block_count = 0;
  for (std::size_t i = 0; i < m.nodes.size(); ++i)
    if (node_live[i]) node_index[i] = node_count++;
  for (std::size_t i = 0; i < m.blocks.size(); ++i)
    if (block_live[i]) block_index[i] = block_count++;

  Writer w;
  for (char ch : kMagic) w.put(ch);
  w.put(kVersion);
  w.put(kByteOrderTag);
  w.put(std::uint64_t(0));  // file size, patched below
  w.put(std::uint32_t(0));  // header size, patched below
  w.put(std::uint32_t(node_count));
  w.put(std::uint32_t(block_count));
  putConfig(w, m.cfg);
  w.patch(kHeaderSizeOffset, std::uint32_t(w.size()));

  for (std::size_t i = 0; i < m.nodes.size(); ++i) {
    if (!node_live[i]) continue;
    const Node& n = m.nodes[i];
    for (int k = 0; k < 3; ++k) w.put(std::int32_t(n.corner[k]));
    w.put(n.size);
    w.put(n.parent < 0 ? std::int32_t(-1) : node_index[std::size_t(n.parent)]);
    for (int c = 0; c < 8; ++c) {
      const std::int32_t ci = n.child[std::size_t(c)];
      w.put(ci < 0 ? std::int32_t(-1) : (n.child_is_block & (1u << c)) ? block_index[std::size_t(ci)] : node_index[std::size_t(ci)]);
    }
    w.put(n.child_is_block);
    putCell(w, n.data);
    w.put(n.min_field);
    w.put(n.max_field);
    w.put(std::uint8_t(n.observed));
  }

  for (std::size_t i = 0; i < m.blocks.size(); ++i) {
    if (!block_live[i]) continue;
    const Block& b = m.blocks[i];
    const std::size_t cells = std::size_t(cellCount(b.scale)), pyramid = pyramidCells(b.scale);
    if (b.cells.size() != cells || b.pyr_max.size() != pyramid || b.pyr_min.size() != pyramid ||
        (!b.rgb.empty() && b.rgb.size() != 3 * cells) || (!b.ids.empty() && b.ids.size() != cells) ||
        (!b.votes.empty() && b.votes.size() != cells) || (!b.colour_w.empty() && b.colour_w.size() != cells))
      throw std::logic_error(fmt::format("OccupancyMap::save: block {} has arrays of the wrong size for scale {}", i, b.scale));
    for (int k = 0; k < 3; ++k) w.put(std::int32_t(b.coord[k]));
    w.put(node_index[std::size_t(b.parent)]);
    w.put(b.scale);
    w.put(std::uint8_t((b.rgb.empty() ? 0 : kHasRgb) | (b.ids.empty() ? 0 : kHasIds) | (b.votes.empty() ? 0 : kHasVotes) |
                        (b.colour_w.empty() ? 0 : kHasColourWeight)));
    w.put(std::uint8_t(b.observed));
    w.put(b.min_field);
    w.put(b.max_field);
    w.putArray(b.cells);
    w.putArray(b.pyr_max);
    w.putArray(b.pyr_min);
    w.putArray(b.rgb);
    w.putArray(b.ids);
    w.putArray(b.votes);
    w.putArray(b.colour_w);
  }

  w.patch(kFileSizeOffset, std::uint64_t(w.size() + kChecksumBytes));
  w.put(crc32(w.bytes().data(), w.size()));
  writeFileAtomic(file, w.bytes());
}

OccupancyMap OccupancyMap::load(const fs::path& file) {
  const std::vector<unsigned char> bytes = readFileBytes(file);
  const std::size_t size = bytes.size();

  // Identity, version and completeness first: later checks assume this format.
  // A file shorter than the magic but starting like it is a truncated map.
  if (size == 0 || std::memcmp(bytes.data(), kMagic.data(), std::min(size, kMagic.size())) != 0)
    throw InputError(file, "not a FindAnything map (bad magic)");
  if (size < kFixedHeaderBytes)
    throw InputError(file, fmt::format("truncated: expected at least {} bytes, got {}", kFixedHeaderBytes, size));
  auto field = [&](std::size_t offset, auto v) {
    std::memcpy(&v, bytes.data() + offset, sizeof(v));
    return v;
  };
  const auto tag = field(kByteOrderOffset, std::uint32_t());
  if (tag != kByteOrderTag) {
    if (tag == byteSwapped(kByteOrderTag))
      throw InputError(file, "written on a machine of the other byte order (not supported)");
    throw InputError(file, fmt::format("bad byte-order tag {:#010x} (corrupt file)", tag));
  }
  const auto version = field(kVersionOffset, std::uint32_t());
  if (version > kVersion)
    throw InputError(file, fmt::format("format version {} is newer than this build ({})", version, kVersion));
  if (version < 1) throw InputError(file, fmt::format("unknown format version {}", version));
  const auto expected = field(kFileSizeOffset, std::uint64_t());
  if (size < expected) throw InputError(file, fmt::format("truncated: expected {} bytes, got {}", expected, size));
  if (size > expected)
    throw InputError(file, fmt::format("{} bytes after the end of the map (expected {} bytes, got {})", size - expected,
                                       expected, size));
  if (field(size - kChecksumBytes, std::uint32_t()) != crc32(bytes.data(), size - kChecksumBytes))
    throw InputError(file, "checksum mismatch (corrupt file)");

  // The contents: the checksum held, so a failure below is a file written inconsistently.
  Reader r(file, bytes.data(), size - kChecksumBytes);
  for (std::size_t i = 0; i < kFixedHeaderBytes; ++i) r.get<std::uint8_t>();
  const auto header_bytes = field(kHeaderSizeOffset, std::uint32_t());
  const auto node_count = field(kNodeCountOffset, std::uint32_t());
  const auto block_count = field(kBlockCountOffset, std::uint32_t());
  const MapConfig cfg = getConfig(r);
  if (r.pos() != header_bytes) r.fail(fmt::format("header is {} bytes, its size field says {}", r.pos(), header_bytes));
  if (node_count < 1) r.fail("no root node");
  if (std::uint64_t(node_count) * kNodeRecordBytes + std::uint64_t(block_count) * kBlockRecordBytes > r.left())
    r.fail(fmt::format("{} nodes and {} blocks do not fit in {} bytes", node_count, block_count, r.left()));
  OccupancyMap map = [&] {
    try {
      return OccupancyMap(cfg);
    } catch (const std::invalid_argument& e) {
      throw InputError(file, std::string("invalid map configuration: ") + e.what());
    }
  }();

  std::vector<Node> nodes(node_count);
  for (std::uint32_t i = 0; i < node_count; ++i) {
    Node& n = nodes[i];
    for (int k = 0; k < 3; ++k) n.corner[k] = r.get<std::int32_t>();
    n.size = r.get<std::int32_t>();
    n.parent = r.get<std::int32_t>();
    for (auto& c : n.child) c = r.get<std::int32_t>();
    n.child_is_block = r.get<std::uint8_t>();
    n.data = getCell(r);
    n.min_field = r.get<float>();
    n.max_field = r.get<float>();
    n.observed = getBool(r, "node observed");
    n.alive = true;
  }

  std::vector<Block> blocks(block_count);
  for (std::uint32_t i = 0; i < block_count; ++i) {
    Block& b = blocks[i];
    for (int k = 0; k < 3; ++k) b.coord[k] = r.get<std::int32_t>();
    b.parent = r.get<std::int32_t>();
    b.scale = r.get<std::int8_t>();
    const auto flags = r.get<std::uint8_t>();
    b.observed = getBool(r, "block observed");
    b.min_field = r.get<float>();
    b.max_field = r.get<float>();
    if (b.scale < 0 || b.scale > kBlockMaxScale) r.fail(fmt::format("block {} has scale {}", i, b.scale));
    if (flags & ~(kHasRgb | kHasIds | kHasVotes | kHasColourWeight)) r.fail(fmt::format("block {} has attribute flags {:#x}", i, flags));
    const std::size_t cells = std::size_t(cellCount(b.scale)), pyramid = pyramidCells(b.scale);
    r.getArray(b.cells, cells);
    r.getArray(b.pyr_max, pyramid);
    r.getArray(b.pyr_min, pyramid);
    if (flags & kHasRgb) r.getArray(b.rgb, 3 * cells);
    if (flags & kHasIds) r.getArray(b.ids, cells);
    if (flags & kHasVotes) r.getArray(b.votes, cells);
    if (flags & kHasColourWeight) r.getArray(b.colour_w, cells);
    b.alive = true;
  }
  if (r.left() != 0) r.fail(fmt::format("{} bytes left after the last block", r.left()));
  checkTree(r, cfg, nodes, blocks);

  Impl& m = *map.impl_;
  m.nodes = std::move(nodes);
  m.blocks = std::move(blocks);
  m.free_nodes.clear();
  m.free_blocks.clear();
  m.block_of.clear();
  m.block_of.reserve(m.blocks.size());
  // The mean pyramid is derived data, not stored: rebuilt here (with the min / max summaries
  // it recomputes, which equal the stored ones for a consistent file).
  for (Block& b : m.blocks) m.summariseBlock(b);
  for (std::size_t i = 0; i < m.blocks.size(); ++i)
    if (!m.block_of.emplace(blockKey(m.blocks[i].coord), std::int32_t(i)).second)
      r.fail(fmt::format("two blocks at block coordinates ({}, {}, {})", m.blocks[i].coord.x(), m.blocks[i].coord.y(),
                         m.blocks[i].coord.z()));
  return map;
}

}  // namespace fa::map
