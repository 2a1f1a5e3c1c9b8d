#include "fa/segments/sim_segmenter.hpp"

#include <chrono>
#include <thread>

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string_view>
#include <unordered_set>

#include "fa/segments/segmenters.hpp"

namespace fa::segments {

namespace {

// Instance ids index dense per-frame tables (about 60 bytes per id up to the largest seen);
// the ground-truth tables are indexed the same way, so real ids are small (Replica office0:
// < 70, the demo scene: < 140). This bound guards against a garbage label image.
constexpr int kMaxInstanceId = 1 << 20;

// Salts keep the random streams of different decisions independent.
enum Salt : std::uint64_t {
  kPartBase = 1,
  kPartRedraw,
  kPartFresh,
  kSplit,
  kPieces,
  kCut,
  kMerge,
  kFlip,
  kMiss,
  kNoise,
  kScore
};

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

template <class... T>
std::uint64_t hashOf(T... parts) {
  std::uint64_t h = 0;
  ((h = splitmix(h ^ std::uint64_t(parts))), ...);
  return h;
}

/// Uniform in [0, 1) from a hash.
double unit(std::uint64_t h) { return double(h >> 11) * 0x1.0p-53; }

/// Standard normal from a hash (Box-Muller on two derived uniforms).
double gaussian(std::uint64_t h) {
  const double u1 = 1.0 - unit(splitmix(h ^ 0x1234));  // (0, 1]
  const double u2 = unit(splitmix(h ^ 0x5678));
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}

void checkProbability(double p, const char* key) {
  if (!(p >= 0 && p <= 1)) throw std::invalid_argument(fmt::format("sim segmenter: {} = {} is not in [0, 1]", key, p));
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

cv::Rect inclusiveRect(int x0, int y0, int x1, int y1) { return {x0, y0, x1 - x0 + 1, y1 - y0 + 1}; }

}  // namespace

SimSegmenter::SimSegmenter(const SimSegmenterConfig& cfg, const dataset::GroundTruthTables& tables) : cfg_(cfg) {
  checkProbability(cfg.part_probability, "part_probability");
  checkProbability(cfg.part_redraw_probability, "part_redraw_probability");
  checkProbability(cfg.prompt_flip_probability, "prompt_flip_probability");
  checkProbability(cfg.structure_split_probability, "structure_split_probability");
  checkProbability(cfg.merge_probability, "merge_probability");
  checkProbability(cfg.small_miss_probability, "small_miss_probability");
  checkProbability(cfg.miss_probability, "miss_probability");
  if (cfg.grid_points < 0 || cfg.grid_points > 256)
    throw std::invalid_argument(fmt::format("sim segmenter: grid_points = {} is not in [0, 256]", cfg.grid_points));
  if (cfg.structure_max_pieces < 2 || cfg.structure_max_pieces > 64)
    throw std::invalid_argument(
        fmt::format("sim segmenter: structure_max_pieces = {} is not in [2, 64]", cfg.structure_max_pieces));
  if (cfg.boundary_noise_px < 0 || cfg.boundary_noise_px > 32)
    throw std::invalid_argument(
        fmt::format("sim segmenter: boundary_noise_px = {} is not in [0, 32]", cfg.boundary_noise_px));
  if (cfg.min_mask_area < 0 || cfg.structure_split_min_area < 0 || cfg.merge_max_area < 0 || cfg.small_area < 0 ||
      cfg.score_noise < 0)
    throw std::invalid_argument("sim segmenter: areas and score_noise must not be negative");
  if (!(cfg.score_min <= cfg.score_max))
    throw std::invalid_argument(
        fmt::format("sim segmenter: score_min = {} exceeds score_max = {}", cfg.score_min, cfg.score_max));

  std::unordered_set<std::string> structure;
  std::string_view list = cfg.structure_classes;
  while (!list.empty()) {
    const auto comma = list.find(',');
    const auto name = trim(list.substr(0, comma));
    if (!name.empty()) structure.emplace(name);
    list = comma == std::string_view::npos ? std::string_view() : list.substr(comma + 1);
  }
  is_structure_.assign(tables.instance_class.size(), 0);
  for (std::size_t k = 1; k < tables.instance_class.size(); ++k)
    is_structure_[k] = structure.count(tables.className(tables.classOf(int(k)))) ? 1 : 0;
}

SimSegmenter::InstanceStat& SimSegmenter::stat(int id) {
  if (std::size_t(id) >= stats_.size()) {
    if (id > kMaxInstanceId)
      throw std::invalid_argument(fmt::format("sim segmenter: instance id {} exceeds {}", id, kMaxInstanceId));
    stats_.resize(std::max(std::size_t(id) + 1, 2 * stats_.size()));
  }
  InstanceStat& s = stats_[std::size_t(id)];
  if (s.generation != generation_) {
    s = InstanceStat();
    s.generation = generation_;
    s.parent = id;
    s.x0 = s.y0 = std::numeric_limits<int>::max();
    s.x1 = s.y1 = -1;
    visible_.push_back(id);
  }
  return s;
}

void SimSegmenter::addTouchingPair(int a, int b) {
  const std::uint64_t key = (std::uint64_t(std::min(a, b)) << 32) | std::uint64_t(std::max(a, b));
  if (key == last_pair_) return;  // boundaries repeat the same pair along their length
  last_pair_ = key;
  if (2 * (pair_slots_.size() + 1) > pair_table_.size()) {
    // Grow (rare: the table keeps its size across frames) and re-insert the used slots.
    std::vector<std::uint64_t> keys;
    keys.reserve(pair_slots_.size());
    for (auto slot : pair_slots_) keys.push_back(pair_table_[slot]);
    pair_table_.assign(std::max<std::size_t>(1024, 2 * pair_table_.size()), 0);
    pair_slots_.clear();
    for (auto k : keys) {
      std::size_t m = pair_table_.size() - 1, slot = splitmix(k) & m;
      while (pair_table_[slot] != 0) slot = (slot + 1) & m;
      pair_table_[slot] = k;
      pair_slots_.push_back(std::uint32_t(slot));
    }
  }
  const std::size_t m = pair_table_.size() - 1;
  std::size_t slot = splitmix(key) & m;
  while (pair_table_[slot] != 0) {
    if (pair_table_[slot] == key) return;
    slot = (slot + 1) & m;
  }
  pair_table_[slot] = key;
  pair_slots_.push_back(std::uint32_t(slot));
}

void SimSegmenter::gatherStats(const cv::Mat& instance, const cv::Mat& part) {
  if (++generation_ == 0) {  // wrapped: every stale entry must read as stale again
    for (auto& s : stats_) s.generation = 0;
    generation_ = 1;
  }
  visible_.clear();
  parts_.clear();
  pieces_.clear();
  for (auto slot : pair_slots_) pair_table_[slot] = 0;
  pair_slots_.clear();
  last_pair_ = 0;

  const bool has_part = !part.empty();
  const int w = instance.cols, h = instance.rows;
  // A run is a horizontal stretch of one (instance, part): label images are piecewise
  // constant, so per-run bookkeeping costs little beyond the scan itself.
  auto flush = [&](int id, int pid, int x0, int x1, int y) {
    if (id <= 0) return;
    InstanceStat& s = stat(id);
    s.area += x1 - x0;
    s.x0 = std::min(s.x0, x0);
    s.x1 = std::max(s.x1, x1 - 1);
    s.y0 = std::min(s.y0, y);
    s.y1 = y;
    if (!has_part) return;
    int k = s.first_part;
    while (k >= 0 && parts_[std::size_t(k)].part != pid) k = parts_[std::size_t(k)].next;
    if (k < 0) {
      PartStat p;
      p.part = pid;
      p.x0 = x0;
      p.y0 = y;
      p.x1 = x1 - 1;
      p.next = s.first_part;
      k = int(parts_.size());
      parts_.push_back(p);
      s.first_part = k;
      ++s.part_count;
    }
    PartStat& p = parts_[std::size_t(k)];
    p.area += x1 - x0;
    p.x0 = std::min(p.x0, x0);
    p.x1 = std::max(p.x1, x1 - 1);
    p.y1 = y;
  };
  for (int y = 0; y < h; ++y) {
    const int* ir = instance.ptr<int>(y);
    const int* pr = has_part ? part.ptr<int>(y) : nullptr;
    int run_start = 0, ci = ir[0], cp = pr ? pr[0] : 0;
    for (int x = 1; x < w; ++x) {
      const int i = ir[x], p = pr ? pr[x] : 0;
      if (i == ci && p == cp) continue;
      flush(ci, cp, run_start, x, y);
      if (i != ci && i > 0 && ci > 0) addTouchingPair(i, ci);
      run_start = x;
      ci = i;
      cp = p;
    }
    flush(ci, cp, run_start, w, y);
    if (y == 0) continue;
    const int* up = instance.ptr<int>(y - 1);
    for (int x = 0; x < w; ++x)
      if (ir[x] != up[x] && ir[x] > 0 && up[x] > 0) addTouchingPair(ir[x], up[x]);
  }
}

int SimSegmenter::findRoot(int id) {
  int r = id;
  while (stats_[std::size_t(r)].parent != r) r = stats_[std::size_t(r)].parent;
  while (stats_[std::size_t(id)].parent != r) {  // path compression
    const int next = stats_[std::size_t(id)].parent;
    stats_[std::size_t(id)].parent = r;
    id = next;
  }
  return r;
}

void SimSegmenter::decide(std::size_t frame, int image_area) {
  const std::uint64_t seed = cfg_.seed;
  const double split_min = cfg_.structure_split_min_area * image_area;
  for (int id : visible_) {
    InstanceStat& s = stats_[std::size_t(id)];
    const bool structure = std::size_t(id) < is_structure_.size() && is_structure_[std::size_t(id)];
    if (structure) {
      if (s.area < split_min) continue;
      s.split = unit(hashOf(seed, frame, id, kSplit)) < cfg_.structure_split_probability;
      // Cut positions exist for every large structure instance, so that a flipped prompt
      // can return a piece even when the instance comes whole this frame.
      const int n = 2 + int(unit(hashOf(seed, frame, id, kPieces)) * (cfg_.structure_max_pieces - 1));
      const cv::Rect box = inclusiveRect(s.x0, s.y0, s.x1, s.y1);
      const bool along_x = box.width >= box.height;
      const int length = along_x ? box.width : box.height;
      s.first_piece = int(pieces_.size());
      s.piece_count = n;
      int prev = 0;
      for (int k = 1; k <= n; ++k) {
        // Equal stripes with each inner cut jittered by up to a quarter stripe.
        const double jitter = k < n ? 0.5 * (unit(hashOf(seed, frame, id, k, kCut)) - 0.5) : 0.0;
        const int cut = k < n ? std::clamp(int(std::lround(length * (k + jitter) / n)), prev, length) : length;
        Piece p;
        p.rect = along_x ? cv::Rect(box.x + prev, box.y, cut - prev, box.height)
                         : cv::Rect(box.x, box.y + prev, box.width, cut - prev);
        pieces_.push_back(p);
        prev = cut;
      }
      continue;
    }
    if (s.part_count >= 2) {
      const bool persistent = unit(hashOf(seed, id, kPartBase)) < cfg_.part_probability;
      s.parts_level = unit(hashOf(seed, frame, id, kPartRedraw)) < cfg_.part_redraw_probability
                          ? unit(hashOf(seed, frame, id, kPartFresh)) < cfg_.part_probability
                          : persistent;
    }
  }
  // Merges: union-find over touching small object pairs; the smaller id is the root, so the
  // groups do not depend on the order the pairs are visited in.
  if (cfg_.merge_probability <= 0) return;
  const double merge_max = cfg_.merge_max_area * image_area;
  auto mergeable = [&](int id) {
    const bool structure = std::size_t(id) < is_structure_.size() && is_structure_[std::size_t(id)];
    return !structure && stats_[std::size_t(id)].area < merge_max;
  };
  for (auto slot : pair_slots_) {
    const std::uint64_t key = pair_table_[slot];
    const int a = int(key >> 32), b = int(key & 0xffffffffULL);
    if (!mergeable(a) || !mergeable(b)) continue;
    if (unit(hashOf(seed, frame, a, b, kMerge)) >= cfg_.merge_probability) continue;
    const int ra = findRoot(a), rb = findRoot(b);
    if (ra == rb) continue;
    const int root = std::min(ra, rb), child = std::max(ra, rb);
    stats_[std::size_t(child)].parent = root;
    stats_[std::size_t(root)].group_size += stats_[std::size_t(child)].group_size;
  }
}

int SimSegmenter::partIndexOf(const InstanceStat& s, int part) const {
  for (int k = s.first_part; k >= 0; k = parts_[std::size_t(k)].next)
    if (parts_[std::size_t(k)].part == part) return k;
  return -1;
}

void SimSegmenter::addCandidate(const Candidate& c) {
  if (std::find(candidates_.begin(), candidates_.end(), c) == candidates_.end()) candidates_.push_back(c);
}

void SimSegmenter::promptCandidates(const cv::Mat& instance, const cv::Mat& part, std::size_t frame) {
  const int n = cfg_.grid_points, w = instance.cols, h = instance.rows;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      // Cell centres, as eSAM's everything mode places its grid.
      const int x = std::min(w - 1, int((j + 0.5) * w / n));
      const int y = std::min(h - 1, int((i + 0.5) * h / n));
      const int id = instance.at<int>(y, x);
      if (id <= 0) continue;
      const int root = findRoot(id);
      if (stats_[std::size_t(root)].group_size >= 2) {
        addCandidate({Kind::Group, root, 0});
        continue;
      }
      const InstanceStat& s = stats_[std::size_t(id)];
      const bool pieces = s.piece_count > 0, parts = !pieces && s.part_count >= 2;
      bool fine = pieces ? s.split : parts && s.parts_level;
      if ((pieces || parts) && unit(hashOf(cfg_.seed, frame, i * n + j, kFlip)) < cfg_.prompt_flip_probability)
        fine = !fine;
      if (!fine) {
        addCandidate({Kind::Whole, id, 0});
      } else if (pieces) {
        for (int k = 0; k < s.piece_count; ++k)
          if (pieces_[std::size_t(s.first_piece + k)].rect.contains({x, y}))
            addCandidate({Kind::Piece, id, s.first_piece + k});
      } else {
        const int k = partIndexOf(s, part.at<int>(y, x));
        if (k >= 0) addCandidate({Kind::Part, id, k});
      }
    }
  }
}

void SimSegmenter::everySegmentCandidates() {
  for (int id : visible_) {
    const int root = findRoot(id);
    if (stats_[std::size_t(root)].group_size >= 2) {
      if (root == id) addCandidate({Kind::Group, root, 0});
      continue;
    }
    const InstanceStat& s = stats_[std::size_t(id)];
    if (s.piece_count > 0 && s.split) {
      for (int k = 0; k < s.piece_count; ++k) candidates_.push_back({Kind::Piece, id, s.first_piece + k});
    } else if (s.piece_count == 0 && s.part_count >= 2 && s.parts_level) {
      for (int k = s.first_part; k >= 0; k = parts_[std::size_t(k)].next) candidates_.push_back({Kind::Part, id, k});
    } else {
      candidates_.push_back({Kind::Whole, id, 0});
    }
  }
}

void SimSegmenter::produce(const Candidate& c, const cv::Mat& instance, const cv::Mat& part, std::size_t frame,
                           int image_area, MaskSet& out) {
  const InstanceStat& s = stats_[std::size_t(c.instance)];
  // The segment's box, its area when known from the scan, and a key that names it the same
  // way in every frame (part id, piece number), for its random draws.
  cv::Rect box;
  int area = -1;
  std::uint64_t key = 0;
  switch (c.kind) {
    case Kind::Whole:
      box = inclusiveRect(s.x0, s.y0, s.x1, s.y1);
      area = s.area;
      key = hashOf(1, c.instance);
      break;
    case Kind::Part: {
      const PartStat& p = parts_[std::size_t(c.index)];
      box = inclusiveRect(p.x0, p.y0, p.x1, p.y1);
      area = p.area;
      key = hashOf(2, c.instance, p.part);
      break;
    }
    case Kind::Piece:
      box = pieces_[std::size_t(c.index)].rect;
      key = hashOf(3, c.instance, c.index - s.first_piece);
      break;
    case Kind::Group: {
      int x0 = s.x0, y0 = s.y0, x1 = s.x1, y1 = s.y1;
      area = 0;
      for (int id : visible_) {
        if (findRoot(id) != c.instance) continue;
        const InstanceStat& m = stats_[std::size_t(id)];
        x0 = std::min(x0, m.x0), y0 = std::min(y0, m.y0), x1 = std::max(x1, m.x1), y1 = std::max(y1, m.y1);
        area += m.area;
      }
      box = inclusiveRect(x0, y0, x1, y1);
      key = hashOf(4, c.instance);
      break;
    }
  }
  const double small = cfg_.small_area * image_area;
  auto missed = [&](int a) {
    return unit(hashOf(cfg_.seed, frame, key, kMiss)) <
           (a < small ? cfg_.small_miss_probability : cfg_.miss_probability);
  };
  if (area >= 0 && missed(area)) return;

  const int noise_range = cfg_.boundary_noise_px;
  const int r = int(unit(hashOf(cfg_.seed, frame, key, kNoise)) * (2 * noise_range + 1)) - noise_range;
  const int margin = std::abs(r);
  const cv::Rect image(0, 0, instance.cols, instance.rows);
  const cv::Rect ebox =
      cv::Rect(box.x - margin, box.y - margin, box.width + 2 * margin, box.height + 2 * margin) & image;

  // Work in standalone headers over member buffers: no allocation per mask, and the
  // morphology sees only this box (a ROI would let it read the neighbours' pixels).
  const std::size_t need = std::size_t(ebox.area());
  if (buf_a_.size() < need) buf_a_.resize(std::max(need, std::size_t(image.area())));
  if (buf_b_.size() < need) buf_b_.resize(std::max(need, std::size_t(image.area())));
  cv::Mat a(ebox.height, ebox.width, CV_8UC1, buf_a_.data());
  cv::Mat b(ebox.height, ebox.width, CV_8UC1, buf_b_.data());
  const cv::Mat ids = instance(ebox);
  switch (c.kind) {
    case Kind::Whole:
      cv::compare(ids, cv::Scalar(c.instance), a, cv::CMP_EQ);
      break;
    case Kind::Part:
      cv::compare(ids, cv::Scalar(c.instance), a, cv::CMP_EQ);
      cv::compare(part(ebox), cv::Scalar(parts_[std::size_t(c.index)].part), b, cv::CMP_EQ);
      cv::bitwise_and(a, b, a);
      break;
    case Kind::Piece: {
      cv::compare(ids, cv::Scalar(c.instance), a, cv::CMP_EQ);
      // Clear what lies outside the stripe (the margin may reach the next stripe).
      const cv::Rect keep = (box & ebox) - ebox.tl();
      if (keep.x > 0) a(cv::Rect(0, 0, keep.x, a.rows)).setTo(0);
      if (keep.br().x < a.cols) a(cv::Rect(keep.br().x, 0, a.cols - keep.br().x, a.rows)).setTo(0);
      if (keep.y > 0) a(cv::Rect(0, 0, a.cols, keep.y)).setTo(0);
      if (keep.br().y < a.rows) a(cv::Rect(0, keep.br().y, a.cols, a.rows - keep.br().y)).setTo(0);
      area = cv::countNonZero(a);
      if (area == 0 || missed(area)) return;
      break;
    }
    case Kind::Group:
      a.setTo(0);
      for (int id : visible_) {
        if (findRoot(id) != c.instance) continue;
        cv::compare(ids, cv::Scalar(id), b, cv::CMP_EQ);
        cv::bitwise_or(a, b, a);
      }
      break;
  }
  if (r != 0) {
    const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * margin + 1, 2 * margin + 1));
    // Image borders neither erode nor grow the mask (the segment goes on out of view).
    if (r > 0)
      cv::dilate(a, b, kernel);
    else
      cv::erode(a, b, kernel);
    std::swap(a, b);
  }
  const int noisy_area = cv::countNonZero(a);
  if (noisy_area < std::max(1, cfg_.min_mask_area)) return;
  const cv::Rect tight = cv::boundingRect(a);

  Mask m;
  m.box = tight + ebox.tl();
  m.pixels = a(tight).clone();
  m.area = noisy_area;
  // Erosion and dilation nest the mask in its segment (or the segment in the mask), so the
  // true IoU is the ratio of the areas.
  const double iou = double(std::min(area, noisy_area)) / double(std::max(area, noisy_area));
  m.score = float(std::clamp(iou + cfg_.score_noise * gaussian(hashOf(cfg_.seed, frame, key, kScore)), cfg_.score_min,
                             cfg_.score_max));
  out.masks.push_back(std::move(m));
}

void SimSegmenter::segment(const SegmenterInput& in, MaskSet& out) {
  if (cfg_.latency_ms > 0) std::this_thread::sleep_for(std::chrono::duration<double, std::milli>(cfg_.latency_ms));
  if (!in.labels)
    throw std::invalid_argument(
        "sim segmenter: no ground-truth labels for this frame (the sim backend needs a dataset with instance "
        "images; use the graph segmenter for data without ground truth)");
  const cv::Mat& instance = in.labels->instance;
  const cv::Mat& part = in.labels->part;
  if (instance.empty() || instance.type() != CV_32SC1)
    throw std::invalid_argument("sim segmenter: the instance label image is empty or not CV_32SC1");
  if (!part.empty() && (part.type() != CV_32SC1 || part.size() != instance.size()))
    throw std::invalid_argument("sim segmenter: the part label image is not CV_32SC1 of the instance image's size");

  out.width = instance.cols;
  out.height = instance.rows;
  out.masks.clear();
  const int image_area = instance.cols * instance.rows;

  gatherStats(instance, part);
  decide(in.frame_index, image_area);
  candidates_.clear();
  if (cfg_.grid_points > 0)
    promptCandidates(instance, part, in.frame_index);
  else
    everySegmentCandidates();
  for (const auto& c : candidates_) produce(c, instance, part, in.frame_index, image_area, out);
  nonMaxSuppression(out.masks, cfg_.nms_iou);
}

}  // namespace fa::segments
