#include "fa/segments/tracker.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstring>
#include <string>

#include "fa/map/occupancy_map.hpp"

namespace fa::segments {
namespace {

using map::kNoId;
using map::kNotMapped;

[[noreturn]] void invalid(const std::string& what) { throw std::invalid_argument("SegmentTracker: " + what); }

/// Valid depth: finite and positive (NaN fails both tests).
inline bool validDepth(float d) { return d > 0.f && d <= FLT_MAX; }

/// Whether the 8 bytes at p are all zero.
inline bool zero8(const std::uint8_t* p) {
  std::uint64_t v;
  std::memcpy(&v, p, sizeof v);
  return v == 0;
}

/// seg_index_ values below 0: valid depth without a map segment, and invalid depth.
constexpr int kNoSegment = -1, kInvalidDepth = -2;

}  // namespace

SegmentTracker::SegmentTracker(const TrackerConfig& cfg) : cfg_(cfg) {
  auto nonneg = [](double v) { return v >= 0 && std::isfinite(v); };
  if (!nonneg(cfg.min_mask_fraction) || cfg.min_mask_fraction > 1) invalid("min_mask_fraction must be in [0, 1]");
  if (!nonneg(cfg.min_kept_fraction) || cfg.min_kept_fraction > 1) invalid("min_kept_fraction must be in [0, 1]");
  if (!nonneg(cfg.small_mask_factor)) invalid("small_mask_factor must be >= 0");
  if (!nonneg(cfg.finer_size_ratio)) invalid("finer_size_ratio must be >= 0");
  if (!nonneg(cfg.finer_overlap) || cfg.finer_overlap > 1) invalid("finer_overlap must be in [0, 1]");
  if (!nonneg(cfg.iou_threshold) || cfg.iou_threshold > 1) invalid("iou_threshold must be in [0, 1]");
}

TrackStats SegmentTracker::track(const MaskSet& masks, const cv::Mat& depth, const cv::Mat& map_ids,
                                 SegmentIdAllocator& ids, cv::Mat& K) {
  const int W = masks.width, H = masks.height;
  if (W < 0 || H < 0) invalid("negative mask set size");
  if (depth.cols != W || depth.rows != H || depth.dims > 2)
    invalid("depth size differs from the mask set's");
  if (map_ids.cols != W || map_ids.rows != H || map_ids.dims > 2)
    invalid("map id image size differs from the mask set's");
  if (depth.type() != CV_32FC1) invalid("depth must be CV_32FC1");
  if (map_ids.type() != CV_32SC1) invalid("map ids must be CV_32SC1");
  const cv::Rect image(0, 0, W, H);
  for (const Mask& m : masks.masks) {
    if (m.box.width < 0 || m.box.height < 0) invalid("mask box with a negative size");
    if (m.box.area() > 0 && (m.box & image) != m.box) invalid("mask box outside the image");
    if (m.box.area() > 0 && (m.pixels.type() != CV_8UC1 || m.pixels.size() != m.box.size()))
      invalid("mask pixels must be CV_8UC1 of the box's size");
  }

  TrackStats stats;
  stats.masks_in = int(masks.masks.size());
  K.create(H, W, CV_32SC1);
  K.setTo(0);
  if (W == 0 || H == 0) return stats;

  // 1. |R| per map segment (all pixels, whatever their depth) and the dense per-pixel segment index,
  //    kInvalidDepth where the depth is invalid (runs of equal ids share one hash lookup).
  id_index_.clear();
  seg_id_.clear();
  seg_size_.clear();
  seg_index_.create(H, W, CV_32SC1);
  for (int y = 0; y < H; ++y) {
    const auto* ids = map_ids.ptr<std::uint32_t>(y);
    const float* d = depth.ptr<float>(y);
    int* out = seg_index_.ptr<int>(y);
    std::uint32_t run_id = kNoId;
    int run_index = kNoSegment, run_len = 0;
    for (int x = 0; x < W; ++x) {
      const std::uint32_t id = ids[x];
      if (id != run_id) {
        if (run_index >= 0) seg_size_[std::size_t(run_index)] += run_len;
        run_id = id;
        run_len = 0;
        if (id == kNoId || id == kNotMapped) {
          run_index = kNoSegment;
        } else {
          auto [it, inserted] = id_index_.try_emplace(id, int(seg_id_.size()));
          if (inserted) {
            seg_id_.push_back(id);
            seg_size_.push_back(0);
          }
          run_index = it->second;
        }
      }
      out[x] = validDepth(d[x]) ? run_index : kInvalidDepth;
      ++run_len;
    }
    if (run_index >= 0) seg_size_[std::size_t(run_index)] += run_len;
  }
  const std::size_t n_seg = seg_id_.size();
  count_.assign(n_seg, 0);
  finer_.assign(n_seg, 0);

  // 2. Filter each mask and tally the map segments under its valid-depth pixels.
  const double min_px = std::floor(cfg_.min_mask_fraction * double(W) * double(H));
  kept_.clear();
  tallies_.clear();
  for (int mi = 0; mi < int(masks.masks.size()); ++mi) {
    const Mask& m = masks.masks[std::size_t(mi)];
    if (m.box.area() == 0) continue;
    int n = 0, k = 0;
    touched_.clear();
    // Equal segment indices come in runs: count a run locally, add it to count_ when it ends
    // (an increment of count_ per pixel would chain store-to-load latencies).
    int run_s = kNoSegment, run_len = 0;
    auto flush = [&] {
      if (run_s >= 0 && run_len > 0) {
        if (count_[std::size_t(run_s)] == 0) touched_.push_back(run_s);
        count_[std::size_t(run_s)] += run_len;
      }
      run_len = 0;
    };
    for (int r = 0; r < m.box.height; ++r) {
      const std::uint8_t* mp = m.pixels.ptr<std::uint8_t>(r);
      const int* sp = seg_index_.ptr<int>(m.box.y + r) + m.box.x;
      for (int c = 0; c < m.box.width; ++c) {
        if (c + 8 <= m.box.width && zero8(mp + c)) {  // skip empty stretches of the box 8 px at a time
          c += 7;
          continue;
        }
        if (!mp[c]) continue;
        ++n;
        const int s = sp[c];
        if (s == kInvalidDepth) continue;
        ++k;
        if (s != run_s) {
          flush();
          run_s = s;
        }
        ++run_len;
      }
    }
    flush();
    const bool drop = double(k) < min_px ||
                      (double(k) < cfg_.min_kept_fraction * double(n) && double(k) < cfg_.small_mask_factor * min_px);
    MaskInfo info;
    info.index = mi;
    info.kept = k;
    info.tally_begin = int(tallies_.size());
    for (int s : touched_) {
      if (!drop) tallies_.emplace_back(s, count_[std::size_t(s)]);
      count_[std::size_t(s)] = 0;
    }
    info.tally_end = int(tallies_.size());
    if (!drop && k > 0) kept_.push_back(info);
  }
  stats.masks_kept = int(kept_.size());

  // 3. Smallest first (largest first for the ablation), ties by mask index.
  if (cfg_.prefer_smallest)
    std::sort(kept_.begin(), kept_.end(), [](const MaskInfo& a, const MaskInfo& b) {
      return a.kept != b.kept ? a.kept < b.kept : a.index < b.index;
    });
  else
    std::sort(kept_.begin(), kept_.end(), [](const MaskInfo& a, const MaskInfo& b) {
      return a.kept != b.kept ? a.kept > b.kept : a.index < b.index;
    });

  const std::uint32_t start_id = ids.peek();
  for (const MaskInfo& info : kept_) {
    const Mask& m = masks.masks[std::size_t(info.index)];
    const double e = double(info.kept);
    // Finer segments (rule a) and the best-IoU segment (rule b) from the tallies.
    int best = -1;
    std::int64_t best_inter = 0, best_union = 1;
    for (int t = info.tally_begin; t < info.tally_end; ++t) {
      const auto [s, inter] = tallies_[std::size_t(t)];
      const int r = seg_size_[std::size_t(s)];
      if (cfg_.prefer_smallest && double(r) < cfg_.finer_size_ratio * e &&
          double(inter) > cfg_.finer_overlap * double(r)) {
        finer_[std::size_t(s)] = 1;
        ++stats.finer_kept;
      }
      // Exact comparison of inter / union against the best so far; ties: smaller |R|, then smaller id.
      const std::int64_t uni = std::int64_t(r) + info.kept - inter;
      bool better;
      if (best < 0) {
        better = true;
      } else {
        const std::int64_t lhs = std::int64_t(inter) * best_union, rhs = best_inter * uni;
        if (lhs != rhs) {
          better = lhs > rhs;
        } else {
          const int br = seg_size_[std::size_t(best)];
          better = r != br ? r < br : seg_id_[std::size_t(s)] < seg_id_[std::size_t(best)];
        }
      }
      if (better) {
        best = s;
        best_inter = inter;
        best_union = uni;
      }
    }
    std::uint32_t target = kNoId;  // kNoId: a new id, taken at the first pixel that needs it
    if (best >= 0 && double(best_inter) / double(best_union) > cfg_.iou_threshold) {
      target = seg_id_[std::size_t(best)];
      ++stats.masks_matched;
    }

    // Write the mask's unclaimed valid-depth pixels.
    for (int r = 0; r < m.box.height; ++r) {
      const std::uint8_t* mp = m.pixels.ptr<std::uint8_t>(r);
      const int* sp = seg_index_.ptr<int>(m.box.y + r) + m.box.x;
      auto* kp = K.ptr<std::uint32_t>(m.box.y + r) + m.box.x;
      for (int c = 0; c < m.box.width; ++c) {
        if (c + 8 <= m.box.width && zero8(mp + c)) {
          c += 7;
          continue;
        }
        if (!mp[c] || kp[c] != kNoId) continue;
        const int s = sp[c];
        if (s == kInvalidDepth) continue;
        if (s >= 0 && finer_[std::size_t(s)]) {
          kp[c] = seg_id_[std::size_t(s)];
        } else {
          if (target == kNoId) {
            target = ids.allocate();
          }
          kp[c] = target;
        }
      }
    }
    for (int t = info.tally_begin; t < info.tally_end; ++t) finer_[std::size_t(tallies_[std::size_t(t)].first)] = 0;
  }
  stats.new_ids = int(ids.peek() - start_id);
  return stats;
}

}  // namespace fa::segments
