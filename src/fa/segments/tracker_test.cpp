#include "fa/segments/tracker.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "fa/map/occupancy_map.hpp"

namespace fa::segments {
namespace {

using map::kNoId;
using map::kNotMapped;

// ---------------------------------------------------------------------------------------------
// The slow, obviously correct reference: full-image masks, per-pixel std::map / std::set.

struct RefResult {
  std::vector<std::uint32_t> K;  // row-major, W x H
  TrackStats stats;
  std::uint32_t next_id = 0;
  bool overflow = false;
};

RefResult referenceTrack(const TrackerConfig& cfg, const MaskSet& ms, const cv::Mat& depth, const cv::Mat& ids,
                         std::uint32_t next_id) {
  const int W = ms.width, H = ms.height, N = W * H;
  auto idAt = [&](int p) { return std::uint32_t(ids.at<int>(p / W, p % W)); };
  auto valid = [&](int p) {
    const float d = depth.at<float>(p / W, p % W);
    return std::isfinite(d) && d > 0;
  };
  auto isSegment = [](std::uint32_t id) { return id != kNoId && id != kNotMapped; };

  RefResult res;
  res.K.assign(std::size_t(N), 0);
  res.stats.masks_in = int(ms.masks.size());

  // Masks as full-image pixel lists, minus invalid depth, filtered.
  const double min_px = std::floor(cfg.min_mask_fraction * double(N));
  std::vector<std::vector<int>> E(ms.masks.size());
  std::vector<int> kept;
  for (std::size_t i = 0; i < ms.masks.size(); ++i) {
    const Mask& m = ms.masks[i];
    std::vector<std::uint8_t> full(std::size_t(N), 0);
    for (int r = 0; r < m.box.height; ++r)
      for (int c = 0; c < m.box.width; ++c)
        if (m.pixels.at<std::uint8_t>(r, c)) full[std::size_t((m.box.y + r) * W + m.box.x + c)] = 1;
    int n = 0;
    for (int p = 0; p < N; ++p) {
      if (!full[std::size_t(p)]) continue;
      ++n;
      if (valid(p)) E[i].push_back(p);
    }
    const double k = double(E[i].size());
    const bool drop = k == 0 || k < min_px || (k < cfg.min_kept_fraction * n && k < cfg.small_mask_factor * min_px);
    if (!drop) kept.push_back(int(i));
  }
  res.stats.masks_kept = int(kept.size());
  std::stable_sort(kept.begin(), kept.end(), [&](int a, int b) {
    return cfg.prefer_smallest ? E[std::size_t(a)].size() < E[std::size_t(b)].size()
                               : E[std::size_t(a)].size() > E[std::size_t(b)].size();
  });

  // Map segments with |R| over the whole image, sorted smallest first (ties by id).
  std::map<std::uint32_t, int> R;
  for (int p = 0; p < N; ++p)
    if (isSegment(idAt(p))) ++R[idAt(p)];
  std::vector<std::pair<int, std::uint32_t>> by_size;
  for (auto [id, r] : R) by_size.emplace_back(r, id);
  std::sort(by_size.begin(), by_size.end());

  std::set<std::uint32_t> issued;
  for (int mi : kept) {
    const std::vector<int>& e = E[std::size_t(mi)];
    const double es = double(e.size());
    std::map<std::uint32_t, int> inter;
    for (int p : e)
      if (isSegment(idAt(p))) ++inter[idAt(p)];
    if (cfg.prefer_smallest) {
      for (auto [id, i] : inter) {
        const int r = R[id];
        if (double(r) < cfg.finer_size_ratio * es && double(i) > cfg.finer_overlap * double(r)) {
          ++res.stats.finer_kept;
          for (int p : e)
            if (idAt(p) == id && res.K[std::size_t(p)] == 0) res.K[std::size_t(p)] = id;
        }
      }
    }
    double best_iou = -1;
    std::uint32_t best = kNoId;
    for (auto [r, id] : by_size) {
      auto it = inter.find(id);
      if (it == inter.end()) continue;
      const double iou = double(it->second) / double(r + int(e.size()) - it->second);
      if (iou > best_iou) {
        best_iou = iou;
        best = id;
      }
    }
    std::uint32_t target = kNoId;
    if (best != kNoId && best_iou > cfg.iou_threshold) {
      target = best;
      ++res.stats.masks_matched;
    }
    for (int p : e) {
      if (res.K[std::size_t(p)] != 0) continue;
      if (target == kNoId) {
        if (next_id == kNotMapped) {
          res.overflow = true;
          res.next_id = next_id;
          return res;
        }
        target = next_id++;
        ++res.stats.new_ids;
      }
      res.K[std::size_t(p)] = target;
    }
  }
  res.next_id = next_id;
  return res;
}

// ---------------------------------------------------------------------------------------------
// Helpers.

/// A mask from a full-image binary image: its bounding box (grown by `margin` px of zeros,
/// clipped to the image).
Mask maskFrom(const cv::Mat& full, int margin = 0) {
  Mask m;
  std::vector<cv::Point> pts;
  cv::findNonZero(full, pts);
  if (pts.empty()) {
    m.box = cv::Rect(0, 0, 0, 0);
    return m;
  }
  cv::Rect b = cv::boundingRect(pts);
  b.x -= margin;
  b.y -= margin;
  b.width += 2 * margin;
  b.height += 2 * margin;
  m.box = b & cv::Rect(0, 0, full.cols, full.rows);
  m.pixels = (full(m.box) != 0) / 255;
  m.area = cv::countNonZero(m.pixels);
  return m;
}

Mask rectMask(const cv::Rect& r) {
  Mask m;
  m.box = r;
  m.pixels = cv::Mat(r.size(), CV_8UC1, cv::Scalar(1));
  m.area = r.area();
  return m;
}

cv::Mat idImage(int w, int h, std::uint32_t fill) { return cv::Mat(h, w, CV_32SC1, cv::Scalar(int(fill))); }
void paintId(cv::Mat& ids, const cv::Rect& r, std::uint32_t id) { ids(r).setTo(cv::Scalar(int(id))); }
std::uint32_t at(const cv::Mat& K, int x, int y) { return std::uint32_t(K.at<int>(y, x)); }

/// Distinct values of K inside r.
std::set<std::uint32_t> valuesIn(const cv::Mat& K, const cv::Rect& r) {
  std::set<std::uint32_t> s;
  for (int y = r.y; y < r.y + r.height; ++y)
    for (int x = r.x; x < r.x + r.width; ++x) s.insert(at(K, x, y));
  return s;
}

/// Compares the tracker with the reference; returns the reference's result.
RefResult expectSameAsReference(const TrackerConfig& cfg, SegmentTracker& tracker, const MaskSet& ms,
                                const cv::Mat& depth, const cv::Mat& ids, std::uint32_t next_id,
                                const std::string& label) {
  RefResult ref = referenceTrack(cfg, ms, depth, ids, next_id);
  SegmentIdAllocator fast_next(next_id);
  cv::Mat K;
  TrackStats st;
  bool overflow = false;
  try {
    st = tracker.track(ms, depth, ids, fast_next, K);
  } catch (const std::overflow_error&) {
    overflow = true;
  }
  EXPECT_EQ(overflow, ref.overflow) << label;
  EXPECT_EQ(fast_next.peek(), ref.next_id) << label;
  if (overflow || ref.overflow) return ref;
  EXPECT_EQ(K.type(), CV_32SC1) << label;
  EXPECT_EQ(K.size(), cv::Size(ms.width, ms.height)) << label;
  if (K.type() != CV_32SC1 || K.size() != cv::Size(ms.width, ms.height)) return ref;
  int mismatches = 0;
  for (int y = 0; y < ms.height; ++y)
    for (int x = 0; x < ms.width; ++x)
      if (at(K, x, y) != ref.K[std::size_t(y * ms.width + x)] && mismatches++ == 0)
        ADD_FAILURE() << label << ": first mismatch at (" << x << ", " << y << "): " << at(K, x, y) << " vs "
                      << ref.K[std::size_t(y * ms.width + x)];
  EXPECT_EQ(mismatches, 0) << label;
  EXPECT_EQ(st.masks_in, ref.stats.masks_in) << label;
  EXPECT_EQ(st.masks_kept, ref.stats.masks_kept) << label;
  EXPECT_EQ(st.masks_matched, ref.stats.masks_matched) << label;
  EXPECT_EQ(st.new_ids, ref.stats.new_ids) << label;
  EXPECT_EQ(st.finer_kept, ref.stats.finer_kept) << label;
  return ref;
}

// ---------------------------------------------------------------------------------------------
// Random cases against the reference.

struct RandomCase {
  MaskSet masks;
  cv::Mat depth, ids;
  std::uint32_t next_id = 1;
};

RandomCase randomCase(std::mt19937& rng) {
  auto uni = [&](int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); };
  auto chance = [&](double p) { return std::uniform_real_distribution<double>(0, 1)(rng) < p; };
  RandomCase c;
  const int W = uni(8, 140), H = uni(6, 110);
  auto rect = [&](int max_w, int max_h) {
    const int w = uni(1, std::min(W, max_w)), h = uni(1, std::min(H, max_h));
    return cv::Rect(uni(0, W - w), uni(0, H - h), w, h);
  };

  // Map ids: a background, painted rectangles and ellipses from a small pool of ids (some above
  // 2^31, some repeated so that segments are not connected), kNoId / kNotMapped patches, salt noise.
  std::vector<std::uint32_t> pool;
  const int n_pool = uni(1, 14);
  for (int i = 0; i < n_pool; ++i)
    pool.push_back(chance(0.3) ? std::uint32_t(0x80000000u + std::uint32_t(uni(0, 1 << 30)))
                               : std::uint32_t(uni(1, 200)));
  cv::Mat ids = idImage(W, H, chance(0.5) ? kNotMapped : kNoId);
  const int n_paint = uni(0, 16);
  for (int i = 0; i < n_paint; ++i) {
    const std::uint32_t id = chance(0.15) ? (chance(0.5) ? kNoId : kNotMapped) : pool[std::size_t(uni(0, n_pool - 1))];
    if (chance(0.6)) {
      paintId(ids, rect(W, H), id);
    } else {
      cv::ellipse(ids, cv::Point(uni(0, W - 1), uni(0, H - 1)), cv::Size(uni(1, W / 2 + 1), uni(1, H / 2 + 1)),
                  uni(0, 180), 0, 360, cv::Scalar(int(id)), cv::FILLED);
    }
  }
  const double salt = chance(0.5) ? 0.03 : 0;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      if (chance(salt)) {
        const int k = uni(0, 2);
        ids.at<int>(y, x) = int(k == 0 ? kNoId : k == 1 ? kNotMapped : pool[std::size_t(uni(0, n_pool - 1))]);
      }

  // Depth: valid almost everywhere, invalid rectangles, scattered zeros, a few NaN / inf.
  cv::Mat depth(H, W, CV_32FC1);
  cv::randu(depth, 0.5, 4.0);
  const int n_holes = uni(0, 4);
  for (int i = 0; i < n_holes; ++i) depth(rect(W / 2 + 1, H / 2 + 1)).setTo(0);
  const double hole = chance(0.5) ? 0.05 : 0;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      if (chance(hole)) depth.at<float>(y, x) = 0;
      if (chance(0.002)) depth.at<float>(y, x) = std::numeric_limits<float>::quiet_NaN();
      if (chance(0.002)) depth.at<float>(y, x) = std::numeric_limits<float>::infinity();
    }

  // Masks: rectangles, ellipses, map segments (optionally grown, shrunk or cut), noisy blobs,
  // empty boxes; tight boxes or boxes with a margin of zeros.
  c.masks.width = W;
  c.masks.height = H;
  const int n_masks = uni(0, 24);
  for (int i = 0; i < n_masks; ++i) {
    cv::Mat full = cv::Mat::zeros(H, W, CV_8UC1);
    const int kind = uni(0, 5);
    if (kind == 0) {
      full(rect(W, H)).setTo(1);
    } else if (kind == 1) {
      cv::ellipse(full, cv::Point(uni(0, W - 1), uni(0, H - 1)), cv::Size(uni(1, W / 2 + 1), uni(1, H / 2 + 1)),
                  uni(0, 180), 0, 360, cv::Scalar(1), cv::FILLED);
    } else if (kind == 2 || kind == 3) {
      const std::uint32_t id = pool[std::size_t(uni(0, n_pool - 1))];
      cv::Mat seg = ids == cv::Scalar(int(id));  // 255 inside
      const int op = uni(0, 4);
      const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * uni(1, 3) + 1, 2 * uni(1, 3) + 1));
      if (op == 1) cv::dilate(seg, seg, kernel);
      if (op == 2) cv::erode(seg, seg, kernel);
      if (op == 3) {
        cv::Mat cut = cv::Mat::zeros(H, W, CV_8UC1);
        cut(rect(W, H)).setTo(255);
        seg &= cut;
      }
      if (op == 4) seg(rect(W / 3 + 1, H / 3 + 1)).setTo(255);
      full = seg / 255;
    } else if (kind == 4) {
      const cv::Rect r = rect(W, H);
      for (int y = r.y; y < r.y + r.height; ++y)
        for (int x = r.x; x < r.x + r.width; ++x)
          if (chance(0.7)) full.at<std::uint8_t>(y, x) = std::uint8_t(uni(1, 255));
    } else {
      if (chance(0.5)) {
        Mask m;  // empty box
        m.box = cv::Rect(uni(0, W), uni(0, H), 0, 0);
        c.masks.masks.push_back(m);
        continue;
      }
      // all-zero pixels in a non-empty box
      Mask m;
      m.box = rect(W, H);
      m.pixels = cv::Mat::zeros(m.box.size(), CV_8UC1);
      c.masks.masks.push_back(m);
      continue;
    }
    Mask m = maskFrom(full, chance(0.3) ? uni(1, 4) : 0);
    if (m.box.area() == 0) continue;
    if (chance(0.2)) {  // a non-continuous pixel matrix (ROI of a larger one)
      cv::Mat big = cv::Mat::zeros(m.box.height + 2, m.box.width + 3, CV_8UC1);
      m.pixels.copyTo(big(cv::Rect(1, 1, m.box.width, m.box.height)));
      m.pixels = big(cv::Rect(1, 1, m.box.width, m.box.height));
    }
    c.masks.masks.push_back(m);
  }

  // Sometimes pass depth and ids as ROIs of larger images (non-continuous rows).
  if (chance(0.2)) {
    cv::Mat bd(H + 3, W + 5, CV_32FC1, cv::Scalar(1.f)), bi(H + 3, W + 5, CV_32SC1, cv::Scalar(7));
    depth.copyTo(bd(cv::Rect(2, 1, W, H)));
    ids.copyTo(bi(cv::Rect(2, 1, W, H)));
    depth = bd(cv::Rect(2, 1, W, H));
    ids = bi(cv::Rect(2, 1, W, H));
  }
  c.depth = depth;
  c.ids = ids;
  c.next_id = chance(0.1) ? kNotMapped - std::uint32_t(uni(0, 4)) : std::uint32_t(uni(1, 1000));
  return c;
}

TEST(SegmentTrackerTest, MatchesReferenceOnRandomCases) {
  std::mt19937 rng(20240611);
  // What the cases exercised, so that the comparison means something.
  long masks = 0, kept = 0, matched = 0, new_ids = 0, finer = 0, overflows = 0, pixels = 0, labelled = 0;
  auto pick = [&](std::initializer_list<double> v) {
    return *(v.begin() + std::uniform_int_distribution<int>(0, int(v.size()) - 1)(rng));
  };
  for (int config = 0; config < 12; ++config) {
    TrackerConfig cfg;
    if (config > 0) {
      cfg.min_mask_fraction = pick({0.00049, 0.002, 0.01, 0.03});
      cfg.min_kept_fraction = pick({0.9, 0.5, 1.0});
      cfg.small_mask_factor = pick({10, 3});
      cfg.finer_size_ratio = pick({1.2, 0.8, 2.0});
      cfg.finer_overlap = pick({0.8, 0.5, 0.95});
      cfg.iou_threshold = pick({0.25, 0.1, 0.5});
      cfg.prefer_smallest = config % 3 != 0;
    }
    SegmentTracker tracker(cfg);  // reused across cases of different sizes
    for (int i = 0; i < 50; ++i) {
      const RandomCase c = randomCase(rng);
      const RefResult ref = expectSameAsReference(cfg, tracker, c.masks, c.depth, c.ids, c.next_id,
                                                  "config " + std::to_string(config) + " case " + std::to_string(i));
      if (HasFailure()) return;
      masks += ref.stats.masks_in;
      kept += ref.stats.masks_kept;
      matched += ref.stats.masks_matched;
      new_ids += ref.stats.new_ids;
      finer += ref.stats.finer_kept;
      overflows += ref.overflow;
      pixels += long(ref.K.size());
      labelled += long(std::count_if(ref.K.begin(), ref.K.end(), [](std::uint32_t k) { return k != 0; }));
    }
  }
  std::printf("[ tracker  ] 600 random cases: %ld masks, %ld kept, %ld matched, %ld new ids, %ld finer, "
              "%ld overflows, %.1f %% of pixels labelled\n",
              masks, kept, matched, new_ids, finer, overflows, 100.0 * double(labelled) / double(pixels));
  EXPECT_GT(masks - kept, masks / 20);
  EXPECT_GT(matched, masks / 20);
  EXPECT_GT(new_ids, masks / 20);
  EXPECT_GT(finer, masks / 20);
  EXPECT_GT(overflows, 5);
}

// ---------------------------------------------------------------------------------------------
// Hand-made cases (100 x 80: the minimum mask size is floor(0.00049 x 8000) = 3 px).

constexpr int kW = 100, kH = 80;

struct Scene {
  MaskSet masks;
  cv::Mat depth = cv::Mat(kH, kW, CV_32FC1, cv::Scalar(2.f));
  cv::Mat ids = idImage(kW, kH, kNoId);
  Scene() {
    masks.width = kW;
    masks.height = kH;
  }
};

TEST(SegmentTrackerTest, FinerMapSegmentKeepsItsIdInsideALargerMask) {
  Scene s;
  paintId(s.ids, cv::Rect(10, 10, 10, 10), 7);          // 100 px, well inside the mask
  paintId(s.ids, cv::Rect(30, 10, 10, 10), 8);          // 100 px, only half inside: not finer
  s.masks.masks.push_back(rectMask({5, 5, 30, 30}));    // 900 px
  SegmentTracker tracker;
  SegmentIdAllocator next(50);
  cv::Mat K;
  const TrackStats st = tracker.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(valuesIn(K, {10, 10, 10, 10}), std::set<std::uint32_t>{7});
  // The rest (IoU with 7 = 100 / 900 < 0.25) takes one new id, the half of 8 inside included.
  EXPECT_EQ(valuesIn(K, {30, 10, 5, 10}), std::set<std::uint32_t>{50});
  EXPECT_EQ(valuesIn(K, {5, 5, 30, 5}), std::set<std::uint32_t>{50});
  EXPECT_EQ(next.peek(), 51u);
  EXPECT_EQ(st.finer_kept, 1);
  EXPECT_EQ(st.new_ids, 1);
  EXPECT_EQ(st.masks_matched, 0);
  EXPECT_EQ(st.masks_kept, 1);

  // Same scene in the ablation: no finer rule, the whole mask is one new id.
  TrackerConfig abl;
  abl.prefer_smallest = false;
  SegmentTracker ablation(abl);
  const TrackStats sa = ablation.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(valuesIn(K, {5, 5, 30, 30}), std::set<std::uint32_t>{51});
  EXPECT_EQ(sa.finer_kept, 0);
}

TEST(SegmentTrackerTest, MatchingMaskTakesTheMapIdAndANewMaskANewId) {
  Scene s;
  const std::uint32_t big_id = 0xF0000000u;  // above 2^31: stored as a negative int
  paintId(s.ids, cv::Rect(0, 0, 30, 30), 42);        // 900 px
  paintId(s.ids, cv::Rect(50, 0, 40, 40), big_id);   // 1600 px
  s.ids(cv::Rect(0, 60, 100, 20)).setTo(cv::Scalar(int(kNotMapped)));
  s.masks.masks.push_back(rectMask({0, 0, 30, 32}));   // 0: exceeds segment 42 by a sliver
  s.masks.masks.push_back(rectMask({50, 0, 20, 21}));  // 1: 420 px in big_id: IoU 0.2625 > 0.25
  s.masks.masks.push_back(rectMask({70, 20, 20, 20})); // 2: 400 px in big_id: IoU exactly 0.25, not above
  s.masks.masks.push_back(rectMask({35, 40, 10, 10})); // 3: kNoId only
  s.masks.masks.push_back(rectMask({10, 65, 10, 10})); // 4: kNotMapped only
  SegmentTracker tracker;
  SegmentIdAllocator next(1000);
  cv::Mat K;
  const TrackStats st = tracker.track(s.masks, s.depth, s.ids, next, K);
  // The sliver of mask 0 joins 42 (finer rule for the 900 px, best IoU 900/960 for the rest).
  EXPECT_EQ(valuesIn(K, {0, 0, 30, 32}), std::set<std::uint32_t>{42});
  EXPECT_EQ(valuesIn(K, {50, 0, 20, 21}), std::set<std::uint32_t>{big_id});
  // New ids in processing order, smallest first, ties by index: 3 (100 px) -> 1000,
  // 4 (100 px) -> 1001, 2 (400 px) -> 1002.
  EXPECT_EQ(valuesIn(K, {35, 40, 10, 10}), std::set<std::uint32_t>{1000});
  EXPECT_EQ(valuesIn(K, {10, 65, 10, 10}), std::set<std::uint32_t>{1001});
  EXPECT_EQ(valuesIn(K, {70, 20, 20, 20}), std::set<std::uint32_t>{1002});
  EXPECT_EQ(next.peek(), 1003u);
  EXPECT_EQ(st.masks_matched, 2);
  EXPECT_EQ(st.new_ids, 3);
  EXPECT_EQ(st.finer_kept, 1);
  EXPECT_EQ(st.masks_kept, 5);
  EXPECT_EQ(st.masks_in, 5);
}

TEST(SegmentTrackerTest, IouTiesGoToTheSmallerSegmentThenTheSmallerId) {
  // E = 100 px. Segment 10: 100 px, 50 inside E; segment 20: 60 px, 40 inside E: both IoU 1/3,
  // neither finer (overlaps 0.5 and 0.67).
  Scene s;
  paintId(s.ids, cv::Rect(0, 0, 10, 5), 10);
  paintId(s.ids, cv::Rect(20, 0, 10, 5), 10);
  paintId(s.ids, cv::Rect(0, 5, 10, 4), 20);
  paintId(s.ids, cv::Rect(40, 0, 10, 2), 20);
  // Equal sizes and IoU inside the second mask: segments 31 and 30 (60 px, 40 inside each).
  paintId(s.ids, cv::Rect(60, 0, 10, 4), 31);
  paintId(s.ids, cv::Rect(60, 20, 10, 2), 31);
  paintId(s.ids, cv::Rect(60, 4, 10, 4), 30);
  paintId(s.ids, cv::Rect(60, 30, 10, 2), 30);
  s.masks.masks.push_back(rectMask({0, 0, 10, 10}));
  s.masks.masks.push_back(rectMask({60, 0, 10, 10}));
  SegmentTracker tracker;
  SegmentIdAllocator next(100);
  cv::Mat K;
  const TrackStats st = tracker.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(valuesIn(K, {0, 0, 10, 10}), std::set<std::uint32_t>{20});
  EXPECT_EQ(valuesIn(K, {60, 0, 10, 10}), std::set<std::uint32_t>{30});
  EXPECT_EQ(st.masks_matched, 2);
  EXPECT_EQ(st.finer_kept, 0);
  EXPECT_EQ(next.peek(), 100u);
}

TEST(SegmentTrackerTest, SmallerMasksWinOverlaps) {
  Scene s;
  s.masks.masks.push_back(rectMask({0, 0, 40, 40}));    // 0: large
  s.masks.masks.push_back(rectMask({10, 10, 10, 10}));  // 1: small, inside 0
  s.masks.masks.push_back(rectMask({50, 0, 10, 10}));   // 2: same size as 3, overlapping it
  s.masks.masks.push_back(rectMask({55, 5, 10, 10}));   // 3
  SegmentTracker tracker;
  SegmentIdAllocator next(1);
  cv::Mat K;
  tracker.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(valuesIn(K, {10, 10, 10, 10}), std::set<std::uint32_t>{1});  // mask 1
  EXPECT_EQ(valuesIn(K, {50, 0, 10, 10}), std::set<std::uint32_t>{2});   // mask 2: lower index of a tie
  EXPECT_EQ(valuesIn(K, {60, 10, 5, 5}), std::set<std::uint32_t>{3});    // the rest of mask 3
  EXPECT_EQ(valuesIn(K, {0, 0, 40, 10}), std::set<std::uint32_t>{4});    // the rest of mask 0
  EXPECT_EQ(next.peek(), 5u);
}

TEST(SegmentTrackerTest, NoOversegmentationAblationTakesLargestFirst) {
  Scene s;
  s.masks.masks.push_back(rectMask({10, 10, 10, 10}));  // 0: small, inside 1
  s.masks.masks.push_back(rectMask({0, 0, 40, 40}));    // 1: large
  s.masks.masks.push_back(rectMask({50, 0, 20, 20}));   // 2: disjoint, middle size
  TrackerConfig cfg;
  cfg.prefer_smallest = false;
  SegmentTracker tracker(cfg);
  SegmentIdAllocator next(1);
  cv::Mat K;
  const TrackStats st = tracker.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(valuesIn(K, {0, 0, 40, 40}), std::set<std::uint32_t>{1});  // the large mask, small one included
  EXPECT_EQ(valuesIn(K, {50, 0, 20, 20}), std::set<std::uint32_t>{2});
  EXPECT_EQ(next.peek(), 3u);  // the small mask had nothing left: no id taken
  EXPECT_EQ(st.new_ids, 2);
  EXPECT_EQ(st.masks_kept, 3);
}

TEST(SegmentTrackerTest, UncoveredAndInvalidDepthPixelsStayZero) {
  Scene s;
  paintId(s.ids, cv::Rect(0, 0, kW, kH), 5);  // the map has an id everywhere
  s.depth(cv::Rect(12, 12, 3, 3)).setTo(0);
  s.depth.at<float>(16, 16) = std::numeric_limits<float>::quiet_NaN();
  s.masks.masks.push_back(rectMask({10, 10, 20, 20}));
  SegmentTracker tracker;
  SegmentIdAllocator next(9);
  cv::Mat K;
  tracker.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(valuesIn(K, {12, 12, 3, 3}), std::set<std::uint32_t>{0});
  EXPECT_EQ(at(K, 16, 16), 0u);
  EXPECT_EQ(at(K, 20, 20), 9u);  // IoU with the 8000 px segment 5 is tiny: a new id
  EXPECT_EQ(cv::countNonZero(K), 400 - 9 - 1);
  EXPECT_EQ(valuesIn(K, {30, 0, 70, 80}), std::set<std::uint32_t>{0});

  // No masks at all: K is all zero (and the previous frame's K is cleared).
  s.masks.masks.clear();
  const TrackStats st = tracker.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(cv::countNonZero(K), 0);
  EXPECT_EQ(st.masks_in, 0);
  EXPECT_EQ(next.peek(), 10u);
}

TEST(SegmentTrackerTest, DropsSmallAndMostlyInvalidMasksAtTheExactThresholds) {
  // 1200 x 680: the minimum is floor(0.00049 x 816000) = floor(399.84) = 399 px, the small-mask
  // limit 10 x 399 = 3990 px.
  const int W = 1200, H = 680;
  MaskSet ms;
  ms.width = W;
  ms.height = H;
  cv::Mat depth(H, W, CV_32FC1, cv::Scalar(1.5f));
  const cv::Mat ids = idImage(W, H, kNotMapped);
  struct Expect { cv::Rect box; int invalid; bool kept; };
  const std::vector<Expect> cases = {
      {{0, 0, 399, 1}, 0, true},         // exactly the minimum
      {{0, 10, 398, 1}, 0, false},       // one below
      {{0, 20, 400, 2}, 401, false},     // 800 px, 399 valid: the minimum, but 49.9 % kept and < 3990
      {{0, 30, 100, 10}, 100, true},     // 1000 px, 900 valid = exactly 90 %
      {{0, 50, 100, 10}, 101, false},    // 899 valid < 90 %, < 3990
      {{0, 70, 100, 50}, 1010, true},    // 5000 px, 3990 valid (79.8 %), not below 3990
      {{0, 130, 100, 50}, 1011, false},  // 3989 valid
      {{0, 200, 100, 100}, 6000, true},  // 10000 px, 4000 valid (40 %) but large
      {{600, 0, 20, 20}, 400, false},    // all invalid
  };
  std::vector<bool> expected_kept;
  for (const Expect& e : cases) {
    ms.masks.push_back(rectMask(e.box));
    // invalidate the first `invalid` pixels of the box, row-major
    for (int i = 0; i < e.invalid; ++i) depth.at<float>(e.box.y + i / e.box.width, e.box.x + i % e.box.width) = 0;
    expected_kept.push_back(e.kept);
  }
  SegmentTracker tracker;
  SegmentIdAllocator next(1);
  cv::Mat K;
  const TrackStats st = tracker.track(ms, depth, ids, next, K);
  int n_kept = 0;
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const cv::Rect& b = cases[i].box;
    const bool has_ids = cv::countNonZero(K(b)) > 0;
    EXPECT_EQ(has_ids, bool(expected_kept[i])) << "case " << i;
    n_kept += expected_kept[i] ? 1 : 0;
  }
  EXPECT_EQ(st.masks_kept, n_kept);
  EXPECT_EQ(st.new_ids, n_kept);
}

TEST(SegmentTrackerTest, NextIdIncrementsAndOverflowThrows) {
  Scene s;
  s.masks.masks.push_back(rectMask({0, 0, 10, 10}));
  s.masks.masks.push_back(rectMask({20, 0, 5, 5}));
  s.masks.masks.push_back(rectMask({40, 0, 20, 20}));
  SegmentTracker tracker;
  cv::Mat K;
  SegmentIdAllocator next(77);
  TrackStats st = tracker.track(s.masks, s.depth, s.ids, next, K);
  EXPECT_EQ(next.peek(), 80u);
  EXPECT_EQ(st.new_ids, 3);
  EXPECT_EQ(at(K, 20, 0), 77u);  // smallest first
  EXPECT_EQ(at(K, 0, 0), 78u);
  EXPECT_EQ(at(K, 40, 0), 79u);

  // The last ids: 0xFFFFFFFE is handed out, the next one would be kNotMapped.
  next = SegmentIdAllocator(kNotMapped - 1);
  EXPECT_THROW(tracker.track(s.masks, s.depth, s.ids, next, K), std::overflow_error);
  EXPECT_EQ(next.peek(), kNotMapped);
  // Exhausted, but a frame needing no new id still works.
  paintId(s.ids, cv::Rect(0, 0, 10, 10), 3);
  MaskSet one = s.masks;
  one.masks.resize(1);
  st = tracker.track(one, s.depth, s.ids, next, K);
  EXPECT_EQ(at(K, 0, 0), 3u);
  EXPECT_EQ(st.new_ids, 0);
  EXPECT_THROW(tracker.track(s.masks, s.depth, s.ids, next, K), std::overflow_error);
  // 0 is never an id.
  EXPECT_THROW(SegmentIdAllocator{0}, std::invalid_argument);
}

TEST(SegmentTrackerTest, SizeAndTypeMismatchesThrow) {
  Scene s;
  s.masks.masks.push_back(rectMask({0, 0, 10, 10}));
  SegmentTracker tracker;
  cv::Mat K;
  SegmentIdAllocator next(1);
  const cv::Mat small_depth(kH - 1, kW, CV_32FC1, cv::Scalar(1.f));
  const cv::Mat small_ids = idImage(kW + 1, kH, kNoId);
  EXPECT_THROW(tracker.track(s.masks, small_depth, s.ids, next, K), std::invalid_argument);
  EXPECT_THROW(tracker.track(s.masks, s.depth, small_ids, next, K), std::invalid_argument);
  cv::Mat depth64;
  s.depth.convertTo(depth64, CV_64F);
  EXPECT_THROW(tracker.track(s.masks, depth64, s.ids, next, K), std::invalid_argument);
  cv::Mat ids16(kH, kW, CV_16UC1, cv::Scalar(0));
  EXPECT_THROW(tracker.track(s.masks, s.depth, ids16, next, K), std::invalid_argument);
  MaskSet bad = s.masks;
  bad.masks[0].box = cv::Rect(95, 0, 10, 10);  // outside the image
  bad.masks[0].pixels = cv::Mat(10, 10, CV_8UC1, cv::Scalar(1));
  EXPECT_THROW(tracker.track(bad, s.depth, s.ids, next, K), std::invalid_argument);
  bad = s.masks;
  bad.masks[0].pixels = cv::Mat(9, 10, CV_8UC1, cv::Scalar(1));  // not the box's size
  EXPECT_THROW(tracker.track(bad, s.depth, s.ids, next, K), std::invalid_argument);
  bad = s.masks;
  bad.width = kW / 2;  // the mask set's size differs from the images'
  EXPECT_THROW(tracker.track(bad, s.depth, s.ids, next, K), std::invalid_argument);
  EXPECT_EQ(next.peek(), 1u);

  TrackerConfig cfg;
  cfg.iou_threshold = -0.1;
  EXPECT_THROW(SegmentTracker{cfg}, std::invalid_argument);
  cfg = {};
  cfg.finer_overlap = 1.5;
  EXPECT_THROW(SegmentTracker{cfg}, std::invalid_argument);
}

TEST(SegmentTrackerTest, ConfigVisitsEveryField) {
  TrackerConfig cfg;
  std::vector<std::string> keys;
  cfg.visit([&](const char* key, auto& field, const char* unit, const char* help) {
    keys.push_back(key);
    EXPECT_NE(std::string(help), "");
  });
  EXPECT_EQ(keys, (std::vector<std::string>{"min_mask_fraction", "min_kept_fraction", "small_mask_factor",
                                            "finer_size_ratio", "finer_overlap", "iou_threshold",
                                            "prefer_smallest"}));
}

// ---------------------------------------------------------------------------------------------
// A realistic frame, 640 x 480 with 40 masks: map segments are the cells of a Voronoi tiling
// (a few left unmapped or without id), masks are the cells shifted by a few pixels, parts of
// cells and unions of neighbouring cells (wholes), over depth with holes. Reports the time per
// frame (no assertion on it) and checks the result against the reference once.

TEST(SegmentTrackerTest, TimingOnARealisticFrame) {
  const int W = 640, H = 480;
  std::mt19937 rng(7);
  auto uni = [&](int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); };
  const int n_cells = 30;
  std::vector<cv::Point> seeds;
  for (int i = 0; i < n_cells; ++i) seeds.emplace_back(uni(0, W - 1), uni(0, H - 1));
  cv::Mat cell(H, W, CV_32SC1);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      int best = 0;
      double bd = 1e18;
      for (int i = 0; i < n_cells; ++i) {
        const double d = std::hypot(x - seeds[std::size_t(i)].x, y - seeds[std::size_t(i)].y);
        if (d < bd) bd = d, best = i;
      }
      cell.at<int>(y, x) = best;
    }
  cv::Mat ids(H, W, CV_32SC1);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int c = cell.at<int>(y, x);
      ids.at<int>(y, x) = c < 3 ? int(kNotMapped) : c < 5 ? int(kNoId) : 100 + c;
    }
  cv::Mat depth(H, W, CV_32FC1);
  cv::randu(depth, 0.5, 4.0);
  for (int i = 0; i < 6; ++i) depth(cv::Rect(uni(0, W - 40), uni(0, H - 30), uni(5, 40), uni(5, 30))).setTo(0);

  MaskSet ms;
  ms.width = W;
  ms.height = H;
  auto cellMask = [&](int c) { return cell == c; };
  for (int c = 0; c < 25; ++c) {  // shifted cells
    cv::Mat m = cellMask(c), shifted = cv::Mat::zeros(H, W, CV_8UC1);
    const int dx = uni(-4, 4), dy = uni(-4, 4);
    const cv::Mat M = (cv::Mat_<double>(2, 3) << 1, 0, dx, 0, 1, dy);
    cv::warpAffine(m, shifted, M, m.size(), cv::INTER_NEAREST);
    ms.masks.push_back(maskFrom(shifted));
  }
  for (int p = 0; p < 10; ++p) {  // parts: a cell cut by a rectangle
    cv::Mat m = cellMask(uni(0, n_cells - 1));
    const cv::Rect b = maskFrom(m).box;
    cv::Mat cut = cv::Mat::zeros(H, W, CV_8UC1);
    cut(cv::Rect(b.x, b.y, std::max(1, b.width / 2), std::max(1, b.height / 2))).setTo(255);
    ms.masks.push_back(maskFrom(m & cut));
  }
  for (int w = 0; w < 5; ++w) {  // wholes: unions of a cell with its nearest neighbours
    const int c = uni(0, n_cells - 1);
    std::vector<std::pair<double, int>> by_dist;
    for (int i = 0; i < n_cells; ++i)
      by_dist.emplace_back(std::hypot(seeds[std::size_t(i)].x - seeds[std::size_t(c)].x,
                                      seeds[std::size_t(i)].y - seeds[std::size_t(c)].y), i);
    std::sort(by_dist.begin(), by_dist.end());
    cv::Mat m = cv::Mat::zeros(H, W, CV_8UC1);
    for (int k = 0; k < 4; ++k) m |= cellMask(by_dist[std::size_t(k)].second);
    ms.masks.push_back(maskFrom(m));
  }
  std::shuffle(ms.masks.begin(), ms.masks.end(), rng);
  long box_area = 0;
  for (const Mask& m : ms.masks) box_area += m.box.area();

  TrackerConfig cfg;
  SegmentTracker tracker(cfg);
  expectSameAsReference(cfg, tracker, ms, depth, ids, 1000, "realistic frame");

  cv::Mat K;
  std::vector<double> ms_per_frame;
  TrackStats st;
  for (int rep = 0; rep < 200; ++rep) {
    SegmentIdAllocator next(1000);
    const auto t0 = std::chrono::steady_clock::now();
    st = tracker.track(ms, depth, ids, next, K);
    const auto t1 = std::chrono::steady_clock::now();
    ms_per_frame.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
  }
  std::sort(ms_per_frame.begin(), ms_per_frame.end());
  const double median = ms_per_frame[ms_per_frame.size() / 2];
  std::printf("[ tracker  ] 640x480, %zu masks (boxes %.2f x image), kept %d, matched %d, new %d, finer %d: "
              "median %.3f ms/frame, min %.3f, max %.3f (200 reps)\n",
              ms.masks.size(), double(box_area) / (W * H), st.masks_kept, st.masks_matched, st.new_ids,
              st.finer_kept, median, ms_per_frame.front(), ms_per_frame.back());
  RecordProperty("median_ms_per_frame", std::to_string(median));
}

}  // namespace
}  // namespace fa::segments
