#include "fa/features/segment_table.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/map/map_io.hpp"
#include "fa/map/occupancy_map.hpp"

namespace fa::features {

SegmentTable::SegmentTable(int dim, const FusionConfig& cfg) : dim_(dim), cfg_(cfg) {
  if (dim < 0) throw std::invalid_argument("segment table: negative feature dimension");
  if (cfg.storage != "fp16" && cfg.storage != "fp32")
    throw std::invalid_argument("fusion.storage must be fp16 or fp32, got '" + cfg.storage + "'");
  if (cfg.sampling != "nearest" && cfg.sampling != "bilinear")
    throw std::invalid_argument("fusion.sampling must be nearest or bilinear, got '" + cfg.sampling + "'");
  fp16_ = cfg.storage == "fp16";
  bilinear_ = cfg.sampling == "bilinear";
  sum_.resize(std::size_t(dim));
  mean_.resize(std::size_t(dim));
}

int SegmentTable::row(std::uint32_t id) const {
  const auto it = row_of_.find(id);
  return it == row_of_.end() ? -1 : int(it->second);
}

std::size_t SegmentTable::addSegment(std::uint32_t id, int frame) {
  const std::size_t r = info_.size();
  SegmentInfo s;
  s.id = id;
  s.first_frame = s.last_frame = frame;
  info_.push_back(s);
  row_of_.emplace(id, std::uint32_t(r));
  if (fp16_) mean16_.resize(mean16_.size() + std::size_t(dim_), Eigen::half(0.f));
  else mean32_.resize(mean32_.size() + std::size_t(dim_), 0.f);
  frame_slot_.push_back(-1);
  if (id >= next_id_) next_id_ = id + 1;
  return r;
}

void SegmentTable::readMean(std::size_t r, float* out) const {
  const std::size_t o = r * std::size_t(dim_);
  if (fp16_) for (int i = 0; i < dim_; ++i) out[i] = float(mean16_[o + std::size_t(i)]);
  else std::memcpy(out, &mean32_[o], sizeof(float) * std::size_t(dim_));
}

void SegmentTable::writeMean(std::size_t r, const float* in) {
  const std::size_t o = r * std::size_t(dim_);
  if (fp16_) for (int i = 0; i < dim_; ++i) mean16_[o + std::size_t(i)] = Eigen::half(in[i]);
  else std::memcpy(&mean32_[o], in, sizeof(float) * std::size_t(dim_));
}

FusionStats SegmentTable::fuse(const cv::Mat& K, const PatchFeatures& F, int frame) {
  if (K.type() != CV_32SC1) throw std::invalid_argument("fuse: the id image must be CV_32SC1");
  const bool features = dim_ > 0 && !F.empty();
  if (features) {
    if (F.dim != dim_) throw std::invalid_argument(fmt::format("fuse: features have dimension {}, the table {}", F.dim, dim_));
    if (F.image_width != K.cols || F.image_height != K.rows)
      throw std::invalid_argument(fmt::format("fuse: features cover {}x{} pixels, the id image is {}x{}", F.image_width,
                                              F.image_height, K.cols, K.rows));
  }
  FusionStats st;
  const int W = K.cols, H = K.rows;
  const int cols = features ? F.cols : 1, rows = features ? F.rows : 1, cells = cols * rows;
  // Patch cell of every pixel column and row (nearest), or the two bilinear neighbours.
  std::vector<float>& wx = wx_;  // bilinear weight of the first neighbour, per column / row
  std::vector<float>& wy = wy_;
  col_cell_.resize(std::size_t(W));
  row_cell_.resize(std::size_t(H));
  if (bilinear_ && features) {
    wx.resize(std::size_t(W)), wy.resize(std::size_t(H));
    // Cell centres sit at (c + 0.5) W / cols; a pixel centre between two centres splits
    // its unit weight between them; beyond the outer centres it goes to the outer cell.
    auto setup = [](int n, int cells_n, std::vector<int>& first, std::vector<float>& w) {
      for (int i = 0; i < n; ++i) {
        const double g = (i + 0.5) * cells_n / n - 0.5;
        int c0 = int(std::floor(g));
        double f = g - c0;
        if (c0 < 0) c0 = 0, f = 0;
        if (c0 >= cells_n - 1) c0 = std::max(0, cells_n - 2), f = cells_n > 1 ? 1 : 0;
        first[std::size_t(i)] = c0;
        w[std::size_t(i)] = float(1 - f);
      }
    };
    setup(W, cols, col_cell_, wx);
    setup(H, rows, row_cell_, wy);
  } else {
    for (int u = 0; u < W; ++u) col_cell_[std::size_t(u)] = int(std::int64_t(u) * cols / W);
    for (int v = 0; v < H; ++v) row_cell_[std::size_t(v)] = int(std::int64_t(v) * rows / H);
  }
  // Histograms of this frame's segments over the patch cells.
  slot_rows_.clear();
  auto slotOf = [&](std::uint32_t id) {
    const auto it = row_of_.find(id);
    std::size_t r;
    if (it == row_of_.end()) {
      r = addSegment(id, frame);
      ++st.new_segments;
    } else {
      r = it->second;
    }
    if (frame_slot_[r] < 0) {
      frame_slot_[r] = std::int32_t(slot_rows_.size());
      slot_rows_.push_back(std::uint32_t(r));
      if (hist_.size() < slot_rows_.size() * std::size_t(cells)) hist_.resize(slot_rows_.size() * std::size_t(cells), 0.f);
    }
    return std::size_t(frame_slot_[r]);
  };
  std::uint32_t last_id = 0;
  std::size_t last_slot = 0;
  for (int v = 0; v < H; ++v) {
    const auto* ids = reinterpret_cast<const std::uint32_t*>(K.ptr<std::int32_t>(v));
    const int cr = row_cell_[std::size_t(v)];
    for (int u = 0; u < W; ++u) {
      const std::uint32_t id = ids[u];
      if (id == 0 || id == 0xFFFFFFFFu) continue;
      if (id != last_id) last_id = id, last_slot = slotOf(id);
      float* h = &hist_[last_slot * std::size_t(cells)];
      const int cc = col_cell_[std::size_t(u)];
      if (bilinear_ && features) {
        const float ax = wx[std::size_t(u)], ay = wy[std::size_t(v)];
        const int c1 = std::min(cc + 1, cols - 1), r1 = std::min(cr + 1, rows - 1);
        h[cr * cols + cc] += ax * ay;
        h[cr * cols + c1] += (1 - ax) * ay;
        h[r1 * cols + cc] += ax * (1 - ay);
        h[r1 * cols + c1] += (1 - ax) * (1 - ay);
      } else {
        h[cr * cols + cc] += 1.f;
      }
    }
  }
  // Equation (1) per segment: the pixel sum is the histogram-weighted sum of patch features.
  using VecMap = Eigen::Map<Eigen::VectorXf>;
  using CVecMap = Eigen::Map<const Eigen::VectorXf>;
  for (std::size_t slot = 0; slot < slot_rows_.size(); ++slot) {
    const std::size_t r = slot_rows_[slot];
    float* h = &hist_[slot * std::size_t(cells)];
    double n = 0;
    VecMap sum(sum_.data(), dim_);
    if (features) sum.setZero();
    for (int c = 0; c < cells; ++c) {
      if (h[c] == 0.f) continue;
      n += h[c];
      if (features) sum += h[c] * CVecMap(F.data.data() + std::size_t(c) * std::size_t(dim_), dim_);
      h[c] = 0.f;
    }
    frame_slot_[r] = -1;
    SegmentInfo& s = info_[r];
    s.last_frame = frame;
    if (n <= 0) continue;  // nothing to fuse (never divides by zero)
    ++st.segments;
    if (features && (cfg_.fuse || s.pixels == 0)) {
      VecMap mean(mean_.data(), dim_);
      readMean(r, mean_.data());
      mean = (float(s.pixels) * mean + sum) / float(s.pixels + n);
      writeMean(r, mean_.data());
    }
    s.pixels += n;
  }
  return st;
}

void SegmentTable::updateGeometry(const map::OccupancyMap& map) {
  std::vector<Vec3> sums(info_.size(), Vec3::Zero());
  for (auto& s : info_) s.voxels = 0, s.box_K.setEmpty();
  map.forEachOccupiedCell([&](const Vec3& lo, double edge, const map::VoxelData& d) {
    if (d.segment == map::kNoId || d.segment == map::kNotMapped) return;
    const int r = row(d.segment);
    if (r < 0) return;
    const int e = 1 << d.scale;
    const double count = double(e) * e * e;  // finest voxels in the cell
    SegmentInfo& s = info_[std::size_t(r)];
    s.voxels += std::uint32_t(count);
    sums[std::size_t(r)] += count * (lo + Vec3::Constant(0.5 * edge));
    s.box_K.extend(lo);
    s.box_K.extend(lo + Vec3::Constant(edge));
  });
  for (std::size_t r = 0; r < info_.size(); ++r)
    info_[r].centroid_K = info_[r].voxels ? Vec3(sums[r] / double(info_[r].voxels)) : Vec3::Zero();
}

void SegmentTable::feature(std::size_t r, float* out) const {
  if (dim_ == 0) return;
  readMean(r, out);
  double n2 = 0;
  for (int i = 0; i < dim_; ++i) n2 += double(out[i]) * out[i];
  if (n2 <= 0) return;
  const float inv = float(1.0 / std::sqrt(n2));
  for (int i = 0; i < dim_; ++i) out[i] *= inv;
}

namespace {
/// Every fp16 bit pattern as a float (256 KiB, built once): Eigen::half's conversion in
/// software, without F16C, is the cost of a query over thousands of segments otherwise.
const float* halfToFloat() {
  static const std::vector<float> table = [] {
    std::vector<float> t(65536);
    for (std::uint32_t b = 0; b < 65536; ++b) {
      const std::uint16_t bits = std::uint16_t(b);
      Eigen::half h;
      static_assert(sizeof h == sizeof bits);
      std::memcpy(&h, &bits, sizeof bits);
      t[b] = float(h);
    }
    return t;
  }();
  return table.data();
}
}  // namespace

void SegmentTable::cosines(const float* q, float* out) const {
  const std::size_t n = info_.size(), d = std::size_t(dim_);
  const float* lut = fp16_ ? halfToFloat() : nullptr;
  for (std::size_t r = 0; r < n; ++r) {
    // Eight partial sums each, so the compiler keeps them in vector registers.
    float dot[8] = {0, 0, 0, 0, 0, 0, 0, 0}, nn[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    std::size_t i = 0;
    if (fp16_) {
      const auto* row = reinterpret_cast<const std::uint16_t*>(mean16_.data() + r * d);
      for (; i + 8 <= d; i += 8)
        for (int k = 0; k < 8; ++k) {
          const float f = lut[row[i + std::size_t(k)]];
          dot[k] += f * q[i + std::size_t(k)], nn[k] += f * f;
        }
      for (; i < d; ++i) {
        const float f = lut[row[i]];
        dot[0] += f * q[i], nn[0] += f * f;
      }
    } else {
      const float* row = mean32_.data() + r * d;
      for (; i + 8 <= d; i += 8)
        for (int k = 0; k < 8; ++k) dot[k] += row[i + std::size_t(k)] * q[i + std::size_t(k)], nn[k] += row[i + std::size_t(k)] * row[i + std::size_t(k)];
      for (; i < d; ++i) dot[0] += row[i] * q[i], nn[0] += row[i] * row[i];
    }
    float sd = 0, sn = 0;
    for (int k = 0; k < 8; ++k) sd += dot[k], sn += nn[k];
    out[r] = sn > 0 ? sd / std::sqrt(sn) : -1.f;
  }
}

Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> SegmentTable::featureMatrix() const {
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> M(Eigen::Index(info_.size()), dim_);
  for (std::size_t r = 0; r < info_.size(); ++r) feature(r, M.row(Eigen::Index(r)).data());
  return M;
}

std::size_t SegmentTable::featureBytes() const {
  return mean16_.capacity() * sizeof(Eigen::half) + mean32_.capacity() * sizeof(float);
}

std::size_t SegmentTable::memoryBytes() const {
  return featureBytes() + info_.capacity() * sizeof(SegmentInfo) +
         row_of_.bucket_count() * (sizeof(std::uint32_t) * 2 + 8);
}

}  // namespace fa::features

// ---- persistence -----------------------------------------------------------------------
namespace fa::features {
namespace {

constexpr char kMagic[8] = {'F', 'A', 'S', 'E', 'G', 'S', '\0', '\0'};
constexpr std::uint32_t kVersion = 1;

template <class T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

struct Reader {
  const std::vector<unsigned char>& bytes;
  std::size_t pos = 0;
  std::filesystem::path file;
  [[noreturn]] void fail(const std::string& what) const { throw InputError(file, what); }
  template <class T>
  T get() {
    if (pos + sizeof(T) > bytes.size()) fail(fmt::format("truncated: needs {} more bytes at offset {}", sizeof(T), pos));
    T v;
    std::memcpy(&v, bytes.data() + pos, sizeof(T));
    pos += sizeof(T);
    return v;
  }
};

}  // namespace

void SegmentTable::save(const std::filesystem::path& file) const {
  std::string out(kMagic, sizeof(kMagic));
  put(out, kVersion);
  put(out, std::uint32_t(dim_));
  put(out, std::uint8_t(fp16_));
  put(out, std::uint8_t(bilinear_));
  put(out, std::uint8_t(cfg_.fuse));
  put(out, std::int32_t(cfg_.geometry_every));
  put(out, next_id_);
  put(out, std::uint32_t(info_.size()));
  for (const auto& s : info_) {
    put(out, s.id);
    put(out, s.pixels);
    put(out, s.voxels);
    for (int a = 0; a < 3; ++a) put(out, s.centroid_K[a]);
    const bool empty = s.box_K.isEmpty();
    for (int a = 0; a < 3; ++a) put(out, empty ? 0.0 : s.box_K.min()[a]);
    for (int a = 0; a < 3; ++a) put(out, empty ? 0.0 : s.box_K.max()[a]);
    put(out, std::uint8_t(empty));
    put(out, s.first_frame);
    put(out, s.last_frame);
  }
  if (fp16_) out.append(reinterpret_cast<const char*>(mean16_.data()), mean16_.size() * sizeof(Eigen::half));
  else out.append(reinterpret_cast<const char*>(mean32_.data()), mean32_.size() * sizeof(float));
  put(out, map::crc32(out.data(), out.size()));
  writeFileAtomic(file, out);
}

SegmentTable SegmentTable::load(const std::filesystem::path& file) {
  const auto bytes = readFileBytes(file);
  Reader r{bytes, 0, file};
  if (bytes.size() < sizeof(kMagic) + 4 || std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0)
    r.fail("not a FindAnything segment table (bad magic)");
  if (bytes.size() < 4 + sizeof(kMagic)) r.fail("truncated");
  std::uint32_t stored_crc;
  std::memcpy(&stored_crc, bytes.data() + bytes.size() - 4, 4);
  r.pos = sizeof(kMagic);
  const auto version = r.get<std::uint32_t>();
  if (version != kVersion) r.fail(fmt::format("format version {} (this build reads version {})", version, kVersion));
  const auto dim = r.get<std::uint32_t>();
  FusionConfig cfg;
  cfg.storage = r.get<std::uint8_t>() ? "fp16" : "fp32";
  cfg.sampling = r.get<std::uint8_t>() ? "bilinear" : "nearest";
  cfg.fuse = r.get<std::uint8_t>() != 0;
  cfg.geometry_every = r.get<std::int32_t>();
  if (dim > 65536) r.fail(fmt::format("implausible feature dimension {}", dim));
  const auto next_id = r.get<std::uint32_t>();
  const auto count = r.get<std::uint32_t>();
  const std::size_t record = 4 + 8 + 4 + 9 * 8 + 1 + 8;
  const std::size_t feature_bytes = std::size_t(count) * dim * (cfg.storage == "fp16" ? 2 : 4);
  if (r.pos + std::size_t(count) * record + feature_bytes + 4 != bytes.size())
    r.fail(fmt::format("size {} bytes does not match {} segments of dimension {} (truncated or corrupt)", bytes.size(), count, dim));
  if (map::crc32(bytes.data(), bytes.size() - 4) != stored_crc) r.fail("checksum mismatch (corrupt file)");
  SegmentTable t(int(dim), cfg);
  for (std::uint32_t i = 0; i < count; ++i) {
    SegmentInfo s;
    s.id = r.get<std::uint32_t>();
    s.pixels = r.get<double>();
    s.voxels = r.get<std::uint32_t>();
    for (int a = 0; a < 3; ++a) s.centroid_K[a] = r.get<double>();
    Vec3 lo, hi;
    for (int a = 0; a < 3; ++a) lo[a] = r.get<double>();
    for (int a = 0; a < 3; ++a) hi[a] = r.get<double>();
    const bool empty = r.get<std::uint8_t>() != 0;
    if (empty) s.box_K.setEmpty();
    else s.box_K = Eigen::AlignedBox3d(lo, hi);
    s.first_frame = r.get<std::int32_t>();
    s.last_frame = r.get<std::int32_t>();
    if (s.id == 0 || t.row_of_.count(s.id)) r.fail(fmt::format("segment {} has an invalid or repeated id {}", i, s.id));
    t.addSegment(s.id, s.first_frame);
    t.info_.back() = s;
  }
  // No features (dim 0 or no segment): the vector may have no storage, and memcpy's pointers
  // must not be null even for zero bytes.
  if (feature_bytes > 0) {
    if (t.fp16_) std::memcpy(t.mean16_.data(), bytes.data() + r.pos, feature_bytes);
    else std::memcpy(t.mean32_.data(), bytes.data() + r.pos, feature_bytes);
  }
  t.next_id_ = std::max(next_id, t.next_id_);
  return t;
}

}  // namespace fa::features
