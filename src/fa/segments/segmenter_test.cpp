#include "fa/segments/segmenter.hpp"

#include <gtest/gtest.h>

#include <map>
#include <opencv2/imgproc.hpp>
#include <set>

#include "fa/dataset/dataset.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/segments/graph_segmenter.hpp"
#include "fa/segments/segmenters.hpp"
#include "fa/segments/sim_segmenter.hpp"

namespace fa::segments {
namespace {

using dataset::FrameLabels;
using dataset::GroundTruthTables;

// Classes of the hand-made scenes.
constexpr int kWall = 1, kChair = 2;

/// Tables where every instance below `instances` is a chair, except those listed as walls.
GroundTruthTables tables(int instances, const std::set<int>& walls = {}) {
  GroundTruthTables t;
  t.class_names = {"", "wall", "chair"};
  t.instance_class.assign(std::size_t(instances), kChair);
  t.instance_class[0] = 0;
  for (int w : walls) t.instance_class[std::size_t(w)] = kWall;
  t.part_names = {"", "a", "b"};
  t.part_class = {0, kChair, kChair};
  return t;
}

FrameLabels emptyLabels(int w, int h, bool parts = true) {
  FrameLabels l;
  l.instance = cv::Mat::zeros(h, w, CV_32SC1);
  if (parts) l.part = cv::Mat::zeros(h, w, CV_32SC1);
  return l;
}

void paint(FrameLabels& l, const cv::Rect& r, int instance, int part = 0) {
  l.instance(r).setTo(instance);
  if (!l.part.empty()) l.part(r).setTo(part);
}

/// A config with every random effect off: grid over every segment, no noise, no misses,
/// no merges, whole objects only.
SimSegmenterConfig exact() {
  SimSegmenterConfig c;
  c.grid_points = 0;
  c.part_probability = 0;
  c.part_redraw_probability = 0;
  c.prompt_flip_probability = 0;
  c.structure_split_probability = 0;
  c.merge_probability = 0;
  c.small_miss_probability = 0;
  c.miss_probability = 0;
  c.boundary_noise_px = 0;
  c.score_noise = 0;
  return c;
}

MaskSet run(Segmenter& s, const FrameLabels& l, std::size_t frame) {
  SegmenterInput in;
  in.labels = &l;
  in.frame_index = frame;
  MaskSet out;
  s.segment(in, out);
  return out;
}

/// Instances under a mask: instance id -> pixel count.
std::map<int, int> instancesUnder(const Mask& m, const cv::Mat& instance) {
  std::map<int, int> n;
  for (int y = 0; y < m.box.height; ++y)
    for (int x = 0; x < m.box.width; ++x)
      if (m.pixels.at<unsigned char>(y, x)) ++n[instance.at<int>(m.box.y + y, m.box.x + x)];
  return n;
}

/// Whether box `inner` lies in `outer`.
bool inside(const cv::Rect& inner, const cv::Rect& outer) { return (inner & outer) == inner; }

void expectSameMasks(const MaskSet& a, const MaskSet& b) {
  ASSERT_EQ(a.masks.size(), b.masks.size());
  for (std::size_t i = 0; i < a.masks.size(); ++i) {
    EXPECT_EQ(a.masks[i].box, b.masks[i].box);
    EXPECT_EQ(a.masks[i].area, b.masks[i].area);
    EXPECT_EQ(a.masks[i].score, b.masks[i].score);
    EXPECT_EQ(cv::countNonZero(a.masks[i].pixels != b.masks[i].pixels), 0);
  }
}

/// A busy 640x480 scene: a wall over the top third, 24 two-part chairs of varied sizes,
/// small touching neighbours and isolated specks. Instance ids 1..N.
FrameLabels busyScene(int* instances) {
  FrameLabels l = emptyLabels(640, 480);
  int id = 1;
  paint(l, {0, 0, 640, 160}, id++, 1);  // wall (id 1)
  for (int k = 0; k < 24; ++k) {
    const int col = k % 8, row = k / 8;
    const int size = 30 + 5 * k % 45;
    const cv::Rect r(10 + 78 * col, 170 + 100 * row, size, size + 10);
    paint(l, {r.x, r.y, r.width, r.height / 2}, id, 1);
    paint(l, {r.x, r.y + r.height / 2, r.width, r.height - r.height / 2}, id, 2);
    ++id;
  }
  for (int k = 0; k < 6; ++k) {  // touching small pairs on the wall's lower edge
    paint(l, {20 + 100 * k, 120, 18, 18}, id++, 1);
    paint(l, {38 + 100 * k, 120, 18, 18}, id++, 1);
  }
  *instances = id;
  return l;
}

// --- sim segmenter -------------------------------------------------------------------------

TEST(SimSegmenter, NeedsLabels) {
  SimSegmenter s(SimSegmenterConfig{}, tables(3));
  EXPECT_EQ(s.name(), "sim");
  EXPECT_TRUE(s.needsGroundTruth());
  SegmenterInput in;
  MaskSet out;
  EXPECT_THROW(s.segment(in, out), std::invalid_argument);
  FrameLabels bad;
  bad.instance = cv::Mat::zeros(10, 10, CV_8UC1);
  in.labels = &bad;
  EXPECT_THROW(s.segment(in, out), std::invalid_argument);
  FrameLabels huge = emptyLabels(10, 10, false);
  huge.instance.at<int>(5, 5) = 1 << 21;
  in.labels = &huge;
  EXPECT_THROW(s.segment(in, out), std::invalid_argument);
  SimSegmenterConfig c;
  c.part_probability = 1.5;
  EXPECT_THROW(SimSegmenter(c, tables(3)), std::invalid_argument);
}

TEST(SimSegmenter, DeterministicForSeedAndFrame) {
  int n = 0;
  const FrameLabels l = busyScene(&n);
  for (int grid : {6, 0}) {
    SimSegmenterConfig c;
    c.grid_points = grid;
    SimSegmenter a(c, tables(n, {1})), b(c, tables(n, {1}));
    run(b, l, 99);  // b's scratch now holds another frame's state
    bool some_frame_differs = false;
    const MaskSet first = run(a, l, 0);
    for (std::size_t f = 0; f < 12; ++f) {
      const MaskSet x = run(a, l, f), y = run(b, l, f);
      expectSameMasks(x, y);
      if (x.masks.size() != first.masks.size()) some_frame_differs = true;
      for (std::size_t i = 0; i < std::min(x.masks.size(), first.masks.size()) && !some_frame_differs; ++i)
        some_frame_differs = x.masks[i].area != first.masks[i].area;
    }
    EXPECT_TRUE(some_frame_differs) << "frames should draw their own noise";
    c.seed = 2;
    SimSegmenter other(c, tables(n, {1}));
    const MaskSet z = run(other, l, 0);
    bool differs = z.masks.size() != first.masks.size();
    for (std::size_t i = 0; i < z.masks.size() && !differs; ++i) differs = z.masks[i].area != first.masks[i].area;
    EXPECT_TRUE(differs) << "another seed should give other masks";
  }
}

TEST(SimSegmenter, MasksLieInTheirBoxes) {
  int n = 0;
  const FrameLabels l = busyScene(&n);
  for (int grid : {6, 0}) {
    SimSegmenterConfig c;
    c.grid_points = grid;
    c.merge_probability = 0.5;
    c.structure_split_probability = 0.5;
    SimSegmenter s(c, tables(n, {1}));
    std::size_t total = 0;
    for (std::size_t f = 0; f < 20; ++f) {
      const MaskSet out = run(s, l, f);
      EXPECT_EQ(out.width, 640);
      EXPECT_EQ(out.height, 480);
      if (grid) {
        EXPECT_LE(out.masks.size(), 36u);
      }
      total += out.masks.size();
      for (const auto& m : out.masks) {
        ASSERT_TRUE(inside(m.box, {0, 0, 640, 480})) << m.box;
        ASSERT_EQ(m.pixels.type(), CV_8UC1);
        ASSERT_EQ(m.pixels.size(), m.box.size());
        EXPECT_EQ(cv::countNonZero(m.pixels), m.area);
        EXPECT_GE(m.area, c.min_mask_area);
        EXPECT_EQ(cv::boundingRect(m.pixels), cv::Rect(0, 0, m.box.width, m.box.height)) << "box not tight";
        EXPECT_GE(m.score, float(c.score_min));
        EXPECT_LE(m.score, float(c.score_max));
      }
    }
    EXPECT_GT(total, 20 * (grid ? 8u : 20u));
  }
}

TEST(SimSegmenter, ExactConfigReturnsTheInstances) {
  FrameLabels l = emptyLabels(200, 100);
  paint(l, {0, 0, 100, 100}, 1, 1);
  paint(l, {120, 10, 50, 30}, 2, 1);
  paint(l, {120, 40, 50, 30}, 2, 2);
  SimSegmenter s(exact(), tables(3));
  const MaskSet out = run(s, l, 0);
  ASSERT_EQ(out.masks.size(), 2u);
  EXPECT_EQ(out.masks[0].box, cv::Rect(0, 0, 100, 100));  // larger area first at equal score
  EXPECT_EQ(out.masks[0].area, 10000);
  EXPECT_EQ(out.masks[1].box, cv::Rect(120, 10, 50, 60));
  EXPECT_EQ(out.masks[1].area, 3000);
  EXPECT_FLOAT_EQ(out.masks[1].score, 1.f);
}

// The run-length statistics against the obvious full-image computation: with every random
// effect off, each mask is exactly "instance == i" (whole) or "instance == i and part == p".
TEST(SimSegmenter, ExactMasksMatchBruteForce) {
  int n = 0;
  const FrameLabels l = busyScene(&n);
  for (double parts : {0.0, 1.0}) {
    SimSegmenterConfig c = exact();
    c.part_probability = parts;
    SimSegmenter s(c, tables(n));
    const MaskSet out = run(s, l, 3);
    std::size_t expected = 0;  // segments of at least min_mask_area px
    std::set<std::pair<int, int>> seen;
    for (int id = 1; id < n; ++id) {
      std::set<int> ps;
      for (int y = 0; y < l.instance.rows; ++y)
        for (int x = 0; x < l.instance.cols; ++x)
          if (l.instance.at<int>(y, x) == id) ps.insert(l.part.at<int>(y, x));
      if (parts == 0 || ps.size() < 2) ps = {-1};
      for (int p : ps) {
        cv::Mat full = l.instance == id;
        if (p >= 0) full &= l.part == p;
        expected += cv::countNonZero(full) >= c.min_mask_area;
      }
    }
    EXPECT_EQ(out.masks.size(), expected);
    for (const auto& m : out.masks) {
      std::vector<cv::Point> nz;
      cv::findNonZero(m.pixels, nz);
      ASSERT_FALSE(nz.empty());
      const cv::Point first = nz.front() + m.box.tl();
      const int id = l.instance.at<int>(first);
      cv::Mat full = l.instance == id;
      int p = -1;  // whole, unless parts are on and the instance has another part
      if (parts > 0 && cv::countNonZero(full & (l.part != l.part.at<int>(first))) > 0) {
        p = l.part.at<int>(first);
        full &= l.part == p;
      }
      EXPECT_TRUE(seen.insert({id, p}).second) << "duplicate mask of " << id << "/" << p;
      const cv::Rect box = cv::boundingRect(full);
      ASSERT_EQ(m.box, box) << id << "/" << p;
      EXPECT_EQ(cv::countNonZero(m.pixels != full(box)), 0);
      EXPECT_EQ(m.area, cv::countNonZero(full));
    }
  }
}

TEST(SimSegmenter, MaskIoUMatchesFullImageCount) {
  cv::RNG rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    Mask a, b;
    cv::Mat fa = cv::Mat::zeros(60, 80, CV_8UC1), fb = fa.clone();
    auto make = [&](Mask& m, cv::Mat& full) {
      m.box = cv::Rect(rng.uniform(0, 40), rng.uniform(0, 30), rng.uniform(1, 40), rng.uniform(1, 30));
      m.pixels = cv::Mat(m.box.size(), CV_8UC1);
      rng.fill(m.pixels, cv::RNG::UNIFORM, 0, 2);
      m.pixels *= 255;
      m.area = cv::countNonZero(m.pixels);
      m.pixels.copyTo(full(m.box));
    };
    make(a, fa);
    make(b, fb);
    const int inter = cv::countNonZero(fa & fb), uni = cv::countNonZero(fa | fb);
    EXPECT_NEAR(maskIoU(a, b), uni ? double(inter) / uni : 0.0, 1e-12);
  }
}

// Part-level masks come at part_probability over instances and frames, and an instance's
// choice persists from frame to frame far more than independent draws would.
TEST(SimSegmenter, PartLevelRateMatchesConfig) {
  FrameLabels l = emptyLabels(640, 330);
  int id = 1;
  std::vector<cv::Rect> blocks;
  for (int row = 0; row < 10; ++row)
    for (int col = 0; col < 20; ++col) {
      const cv::Rect r(col * 32, row * 33, 30, 30);
      paint(l, {r.x, r.y, 15, 30}, id, 1);
      paint(l, {r.x + 15, r.y, 15, 30}, id, 2);
      blocks.push_back(r);
      ++id;
    }
  SimSegmenterConfig c = exact();
  c.part_probability = 0.3;
  c.part_redraw_probability = 0.2;
  int parts = 0, whole = 0, agree = 0, pairs = 0;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    c.seed = seed;
    SimSegmenter s(c, tables(id));
    std::vector<int> previous;
    for (std::size_t f = 0; f < 20; ++f) {
      const MaskSet out = run(s, l, f);
      std::vector<int> count(blocks.size(), 0);
      for (const auto& m : out.masks) count[std::size_t(l.instance.at<int>(m.box.y, m.box.x) - 1)]++;
      for (std::size_t b = 0; b < blocks.size(); ++b) {
        ASSERT_TRUE(count[b] == 1 || count[b] == 2) << count[b];
        (count[b] == 2 ? parts : whole)++;
        if (!previous.empty()) {
          agree += previous[b] == count[b];
          ++pairs;
        }
      }
      previous = count;
    }
  }
  const double rate = double(parts) / (parts + whole);
  // 1000 persistent per-instance draws: standard error about 0.015.
  EXPECT_NEAR(rate, 0.3, 0.06);
  // Expected agreement 0.85 here; independent draws would agree 0.58 of the time.
  EXPECT_GT(double(agree) / pairs, 0.78);
}

TEST(SimSegmenter, SmallSegmentsMissedAtConfiguredRate) {
  // 640x480: small_area 0.002 = 614 px. Small squares 12x12 = 144 px, large 28x28 = 784 px.
  FrameLabels l = emptyLabels(640, 480, false);
  int id = 1;
  std::set<int> small;
  for (int row = 0; row < 15; ++row)
    for (int col = 0; col < 20; ++col) {
      const bool is_small = (row + col) % 2 == 0;
      paint(l, {col * 32 + 2, row * 32 + 2, is_small ? 12 : 28, is_small ? 12 : 28}, id);
      if (is_small) small.insert(id);
      ++id;
    }
  SimSegmenterConfig c = exact();
  c.small_miss_probability = 0.3;
  c.miss_probability = 0.05;
  SimSegmenter s(c, tables(id));
  int small_seen = 0, large_seen = 0, frames = 10;
  for (std::size_t f = 0; f < std::size_t(frames); ++f)
    for (const auto& m : run(s, l, f).masks)
      (small.count(l.instance.at<int>(m.box.y, m.box.x)) ? small_seen : large_seen)++;
  const double small_missed = 1.0 - double(small_seen) / (150.0 * frames);
  const double large_missed = 1.0 - double(large_seen) / (150.0 * frames);
  EXPECT_NEAR(small_missed, 0.3, 0.05);  // 1500 draws: standard error 0.012
  EXPECT_NEAR(large_missed, 0.05, 0.025);
}

TEST(SimSegmenter, MergesOnlySmallTouchingNeighbours) {
  // 640x480: merge_max_area 0.01 = 3072 px. Small squares 20x20 = 400 px, large 80x80.
  FrameLabels l = emptyLabels(640, 480, false);
  int id = 1;
  std::vector<std::pair<int, int>> small_pairs, other_pairs;
  for (int k = 0; k < 12; ++k) {  // touching small pairs
    paint(l, {10 + 50 * k, 10, 20, 20}, id);
    paint(l, {30 + 50 * k, 10, 20, 20}, id + 1);
    small_pairs.push_back({id, id + 1});
    id += 2;
  }
  for (int k = 0; k < 3; ++k) {  // touching large pairs, and small touching large
    paint(l, {10 + 200 * k, 100, 80, 80}, id);
    paint(l, {90 + 200 * k, 100, 80, 80}, id + 1);
    paint(l, {10 + 200 * k, 180, 20, 20}, id + 2);
    other_pairs.push_back({id, id + 1});
    other_pairs.push_back({id, id + 2});
    id += 3;
  }
  for (int k = 0; k < 12; ++k) paint(l, {10 + 50 * k, 300, 20, 20}, id++);  // isolated small
  SimSegmenterConfig c = exact();
  c.merge_probability = 1;
  {
    SimSegmenter s(c, tables(id));
    const MaskSet out = run(s, l, 0);
    EXPECT_EQ(out.masks.size(), 12u + 9u + 12u);
    int merged = 0;
    for (const auto& m : out.masks) {
      const auto under = instancesUnder(m, l.instance);
      if (under.size() == 1) continue;
      ASSERT_EQ(under.size(), 2u);
      const std::pair<int, int> pair{under.begin()->first, std::next(under.begin())->first};
      EXPECT_NE(std::find(small_pairs.begin(), small_pairs.end(), pair), small_pairs.end());
      EXPECT_EQ(m.area, 800);
      ++merged;
    }
    EXPECT_EQ(merged, 12);
  }
  c.merge_probability = 0.5;
  SimSegmenter s(c, tables(id));
  int merged = 0, frames = 40;
  for (std::size_t f = 0; f < std::size_t(frames); ++f)
    for (const auto& m : run(s, l, f).masks) {
      const auto under = instancesUnder(m, l.instance);
      if (under.size() == 1) continue;
      ++merged;
      for (const auto& [inst, count] : under) EXPECT_LT(inst, 25) << "only the small pairs (ids 1..24) merge";
    }
  EXPECT_NEAR(double(merged) / (12.0 * frames), 0.5, 0.1);  // 480 draws: standard error 0.023
}

TEST(SimSegmenter, MasksCoverMostlyOneInstance) {
  int n = 0;
  const FrameLabels l = busyScene(&n);
  for (int noise : {0, 2}) {
    SimSegmenterConfig c;
    c.grid_points = 0;
    c.merge_probability = 0;
    c.boundary_noise_px = noise;
    SimSegmenter s(c, tables(n, {1}));
    double majority = 0, labelled = 0;
    for (std::size_t f = 0; f < 20; ++f)
      for (const auto& m : run(s, l, f).masks) {
        int best = 0, sum = 0;
        for (const auto& [inst, count] : instancesUnder(m, l.instance)) {
          if (inst == 0) continue;  // dilation over void is no impurity
          best = std::max(best, count);
          sum += count;
        }
        if (noise == 0) {
          EXPECT_EQ(best, sum) << "without noise a mask is one instance";
        }
        EXPECT_GT(best, sum / 2);
        majority += best;
        labelled += sum;
      }
    EXPECT_GT(majority / labelled, 0.9) << "noise " << noise;
  }
}

TEST(SimSegmenter, GridMissesUnpromptedSegments) {
  // 600x600 with a 6x6 grid: prompts at 50, 150, ..., 550 px.
  FrameLabels l = emptyLabels(600, 600, false);
  paint(l, {40, 40, 20, 20}, 1);      // under the prompt (50, 50)
  paint(l, {80, 80, 20, 20}, 2);      // between prompts
  paint(l, {100, 100, 100, 100}, 3);  // under (150, 150)
  SimSegmenterConfig c = exact();
  c.grid_points = 6;
  SimSegmenter s(c, tables(4));
  for (std::size_t f = 0; f < 5; ++f) {
    std::set<int> seen;
    for (const auto& m : run(s, l, f).masks) seen.insert(l.instance.at<int>(m.box.y, m.box.x));
    EXPECT_EQ(seen, (std::set<int>{1, 3}));
  }
}

TEST(SimSegmenter, LargeStructureComesWholeOrInPieces) {
  FrameLabels l = emptyLabels(400, 300, false);
  paint(l, {0, 0, 400, 150}, 1);  // a wall over the top half
  paint(l, {50, 200, 60, 60}, 2);
  SimSegmenterConfig c = exact();
  c.structure_split_probability = 1;
  c.structure_max_pieces = 3;
  SimSegmenter split(c, tables(3, {1}));
  for (std::size_t f = 0; f < 10; ++f) {
    const MaskSet out = run(split, l, f);
    int wall_masks = 0, wall_area = 0;
    cv::Mat cover = cv::Mat::zeros(300, 400, CV_8UC1);
    for (const auto& m : out.masks) {
      if (l.instance.at<int>(m.box.y, m.box.x) != 1) continue;
      ++wall_masks;
      wall_area += m.area;
      cover(m.box) += m.pixels / 255;
    }
    EXPECT_GE(wall_masks, 2);
    EXPECT_LE(wall_masks, 3);
    EXPECT_EQ(wall_area, 400 * 150);  // the pieces tile the wall
    double max_cover = 0;
    cv::minMaxLoc(cover, nullptr, &max_cover);
    EXPECT_EQ(max_cover, 1.0);
  }
  c.structure_split_probability = 0;
  SimSegmenter whole(c, tables(3, {1}));
  EXPECT_EQ(run(whole, l, 0).masks.size(), 2u);
}

TEST(SimSegmenter, NmsRemovesDuplicates) {
  auto square = [](int x, int y, int side, float score) {
    Mask m;
    m.box = {x, y, side, side};
    m.pixels = cv::Mat(side, side, CV_8UC1, cv::Scalar(255));
    m.area = side * side;
    m.score = score;
    return m;
  };
  std::vector<Mask> masks = {square(0, 0, 40, 0.8f), square(0, 0, 40, 0.9f), square(1, 1, 40, 0.85f),
                             square(100, 0, 40, 0.7f), square(10, 10, 10, 0.75f)};
  EXPECT_DOUBLE_EQ(maskIoU(masks[0], masks[1]), 1.0);
  EXPECT_NEAR(maskIoU(masks[0], masks[2]), 39.0 * 39 / (2 * 1600 - 39 * 39), 1e-12);
  EXPECT_DOUBLE_EQ(maskIoU(masks[0], masks[3]), 0.0);
  nonMaxSuppression(masks, 0.7);
  ASSERT_EQ(masks.size(), 3u);
  EXPECT_FLOAT_EQ(masks[0].score, 0.9f);              // the best duplicate survives
  EXPECT_EQ(masks[1].box, cv::Rect(10, 10, 10, 10));  // nested, IoU 1/16: kept
  EXPECT_EQ(masks[2].box, cv::Rect(100, 0, 40, 40));  // disjoint: kept

  // In the simulation, flipped prompts give a whole object and its dominant part: NMS
  // keeps no pair above the threshold, which without NMS does occur.
  FrameLabels l = emptyLabels(600, 600);
  int id = 1;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 3; ++j) {  // two prompts land on the big part of each object
      paint(l, {j * 200 + 5, i * 100 + 10, 190, 80}, id, 1);
      paint(l, {j * 200 + 5, i * 100 + 90, 190, 8}, id, 2);
      ++id;
    }
  SimSegmenterConfig c = exact();
  c.grid_points = 6;
  c.part_probability = 0.5;
  c.prompt_flip_probability = 0.5;
  for (double nms : {0.7, 1.0}) {
    c.nms_iou = nms;
    SimSegmenter s(c, tables(id));
    int overlapping = 0;
    for (std::size_t f = 0; f < 5; ++f) {
      const MaskSet out = run(s, l, f);
      for (std::size_t i = 0; i < out.masks.size(); ++i)
        for (std::size_t j = i + 1; j < out.masks.size(); ++j) overlapping += maskIoU(out.masks[i], out.masks[j]) > 0.7;
    }
    if (nms < 1) {
      EXPECT_EQ(overlapping, 0);
    } else {
      EXPECT_GT(overlapping, 0);
    }
  }
}

TEST(SimSegmenter, ReplicaOffice0) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "replica-office0-sem");
  const auto ds = dataset::openDataset(dir);
  const auto gt = dataset::openGroundTruth(*ds);
  ASSERT_TRUE(gt);
  SimSegmenter s(SimSegmenterConfig{}, gt->tables());
  FrameLabels l;
  std::size_t masks = 0;
  for (std::size_t f = 0; f < ds->size(); f += 10) {
    gt->load(f, l);
    const MaskSet out = run(s, l, f);
    EXPECT_GT(out.masks.size(), 3u);
    EXPECT_LE(out.masks.size(), 36u);
    masks += out.masks.size();
  }
  EXPECT_GT(masks, 9u * 8u);
}

// --- graph segmenter -----------------------------------------------------------------------

TEST(GraphSegmenter, SeparatesTwoFlatColourRegions) {
  cv::Mat colour(100, 200, CV_8UC3, cv::Scalar(30, 40, 200));
  colour(cv::Rect(100, 0, 100, 100)).setTo(cv::Scalar(200, 60, 20));
  GraphSegmenter g(GraphSegmenterConfig{});
  EXPECT_EQ(g.name(), "graph");
  EXPECT_FALSE(g.needsGroundTruth());
  SegmenterInput in;
  in.colour = &colour;
  MaskSet out;
  g.segment(in, out);
  ASSERT_EQ(out.masks.size(), 2u);
  std::set<int> xs;
  for (const auto& m : out.masks) {
    EXPECT_EQ(m.area, 100 * 100);
    EXPECT_EQ(m.box.size(), cv::Size(100, 100));
    xs.insert(m.box.x);
  }
  EXPECT_EQ(xs, (std::set<int>{0, 100}));

  // Same colour everywhere, a depth step in the middle: depth separates them.
  cv::Mat grey(100, 200, CV_8UC3, cv::Scalar(128, 128, 128));
  cv::Mat depth(100, 200, CV_32FC1, cv::Scalar(1.0f));
  depth(cv::Rect(0, 50, 200, 50)).setTo(3.0f);
  depth(cv::Rect(20, 20, 5, 5)).setTo(0.f);  // a hole must not make a region
  in.colour = &grey;
  in.depth = &depth;
  g.segment(in, out);
  ASSERT_EQ(out.masks.size(), 2u);
  for (const auto& m : out.masks) EXPECT_EQ(m.area, 200 * 50);
  GraphSegmenterConfig no_depth;
  no_depth.use_depth = false;
  GraphSegmenter colour_only(no_depth);
  colour_only.segment(in, out);
  EXPECT_EQ(out.masks.size(), 1u);
}

TEST(GraphSegmenter, RejectsBadInput) {
  GraphSegmenter g(GraphSegmenterConfig{});
  SegmenterInput in;
  MaskSet out;
  EXPECT_THROW(g.segment(in, out), std::invalid_argument);
  cv::Mat grey(10, 10, CV_8UC1, cv::Scalar(0));
  in.colour = &grey;
  EXPECT_THROW(g.segment(in, out), std::invalid_argument);
  GraphSegmenterConfig c;
  c.downscale = -1;
  EXPECT_THROW(GraphSegmenter{c}, std::invalid_argument);
  c.downscale = 0;
  c.process_width = 0;
  EXPECT_THROW(GraphSegmenter{c}, std::invalid_argument);
}

TEST(GraphSegmenter, ReplicaOffice0) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "replica-office0-sem");
  const auto ds = dataset::openDataset(dir);
  const RgbdFrame frame = ds->load(0);
  GraphSegmenter g(GraphSegmenterConfig{});
  SegmenterInput in;
  in.colour = &frame.colour;
  in.depth = &frame.depth;
  MaskSet out;
  g.segment(in, out);
  EXPECT_GE(out.masks.size(), 5u);
  EXPECT_LE(out.masks.size(), std::size_t(g.config().max_masks));
  cv::Mat cover = cv::Mat::zeros(frame.colour.size(), CV_8UC1);
  long area = 0;
  for (const auto& m : out.masks) {
    ASSERT_EQ(m.pixels.size(), m.box.size());
    EXPECT_EQ(cv::countNonZero(m.pixels), m.area);
    EXPECT_GE(m.area, g.config().min_mask_area);
    cover(m.box) |= m.pixels;
    area += m.area;
  }
  const int covered = cv::countNonZero(cover);
  EXPECT_EQ(covered, area) << "graph regions are disjoint";
  EXPECT_GT(double(covered) / double(cover.total()), 0.8);
}

// --- factory -------------------------------------------------------------------------------

TEST(SimSegmenter, FactoryByName) {
  const GroundTruthTables t = tables(3);
  EXPECT_EQ(makeSegmenter("sim", {}, {}, &t)->name(), "sim");
  EXPECT_EQ(makeSegmenter("graph", {}, {}, nullptr)->name(), "graph");
  EXPECT_FALSE(makeSegmenter("graph", {}, {}, &t)->needsGroundTruth());
  try {
    makeSegmenter("sam", {}, {}, &t);
    FAIL() << "unknown name accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'sam'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("sim, graph"), std::string::npos) << e.what();
  }
  try {
    makeSegmenter("sim", {}, {}, nullptr);
    FAIL() << "sim without ground truth accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("ground-truth"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace fa::segments
