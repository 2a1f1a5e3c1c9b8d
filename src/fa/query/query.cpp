#include "fa/query/query.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <utility>

#include <opencv2/imgproc.hpp>

namespace fa::query {

std::vector<float> embedQuery(features::TextEncoder& text, const std::string& query, const std::vector<std::string>& templates) {
  if (templates.empty()) throw std::invalid_argument("embedQuery: no prompt templates");
  std::vector<double> sum(std::size_t(text.dim()), 0.0);
  for (const auto& t : templates) {
    std::string prompt = t;
    const auto at = prompt.find("{}");
    if (at != std::string::npos) prompt.replace(at, 2, query);
    auto e = text.embed(prompt);
    double n = 0;
    for (float x : e) n += double(x) * x;
    n = std::sqrt(n);
    if (n <= 0) continue;
    for (std::size_t i = 0; i < e.size(); ++i) sum[i] += e[i] / n;
  }
  double n = 0;
  for (double x : sum) n += x * x;
  n = std::sqrt(n);
  std::vector<float> out(sum.size());
  for (std::size_t i = 0; i < sum.size(); ++i) out[i] = n > 0 ? float(sum[i] / n) : 0.f;
  return out;
}

std::vector<float> activations(const features::SegmentTable& table, const std::vector<float>& query) {
  if (int(query.size()) != table.dim())
    throw std::invalid_argument("the query's dimension differs from the map's features (was the map built with --encoder none?)");
  std::vector<float> out(table.size(), -1.f);
  table.cosines(query.data(), out.data());
  return out;
}

std::vector<Hit> topK(const features::SegmentTable& table, const std::vector<float>& activation, std::size_t k,
                      std::uint32_t min_voxels) {
  std::vector<Hit> hits;
  for (std::size_t r = 0; r < table.size(); ++r) {
    const auto& s = table.segments()[r];
    if (s.voxels < min_voxels || activation[r] <= -1.f) continue;
    hits.push_back({r, activation[r], s});
  }
  std::sort(hits.begin(), hits.end(), [](const Hit& a, const Hit& b) {
    return a.score > b.score || (a.score == b.score && a.segment.id < b.segment.id);
  });
  if (hits.size() > k) hits.resize(k);
  return hits;
}

namespace {

/// The heat-map range: from the median activation of the segments with voxels (dark) to the
/// best one (red), from the lowest where the median is the best; nullopt when no segment has
/// an activation.
std::optional<std::pair<float, float>> heatRange(const std::vector<const features::SegmentTable*>& tables,
                                                 const std::vector<const std::vector<float>*>& acts) {
  std::vector<float> valid;
  for (std::size_t t = 0; t < tables.size(); ++t)
    for (std::size_t r = 0; r < acts[t]->size(); ++r)
      if ((*acts[t])[r] > -1.f && tables[t]->segments()[r].voxels > 0) valid.push_back((*acts[t])[r]);
  if (valid.empty()) return std::nullopt;
  std::sort(valid.begin(), valid.end());
  // With half the segments or more at the best value the median range is empty: use the lowest.
  const float median = valid[valid.size() / 2];
  return std::make_pair(valid.back() - median > 1e-6f ? median : valid.front(), valid.back());
}

/// Colours the mesh's vertices by their segment's activation within range (grey: no segment).
void colourByActivation(map::Mesh& mesh, const features::SegmentTable& table, const std::vector<float>& activation,
                        std::pair<float, float> range) {
  const auto [lo, hi] = range;
  cv::Mat lut(1, 256, CV_8UC1), colours;
  for (int i = 0; i < 256; ++i) lut.at<std::uint8_t>(0, i) = std::uint8_t(i);
  cv::applyColorMap(lut, colours, cv::COLORMAP_TURBO);
  for (std::size_t i = 0; i < mesh.vertices_K.size(); ++i) {
    const int r = table.row(mesh.segments[i]);
    if (r < 0 || activation[std::size_t(r)] <= -1.f) {
      mesh.colours[i] = {110, 110, 110};
      continue;
    }
    const float a = std::clamp((activation[std::size_t(r)] - lo) / std::max(1e-6f, hi - lo), 0.f, 1.f);
    const cv::Vec3b c = colours.at<cv::Vec3b>(0, int(std::lround(a * 255)));  // BGR
    mesh.colours[i] = {c[2], c[1], c[0]};
  }
}

Eigen::AlignedBox3d transformBox(const Eigen::AlignedBox3d& box_K, const Transform& T_WK, double pad) {
  Eigen::AlignedBox3d out;
  if (box_K.isEmpty()) return out;
  Eigen::AlignedBox3d padded(box_K.min() - Vec3::Constant(pad), box_K.max() + Vec3::Constant(pad));
  for (int c = 0; c < 8; ++c) out.extend(T_WK * padded.corner(Eigen::AlignedBox3d::CornerType(c)));
  return out;
}

/// Volume of the intersection over the volume of the smaller box, and the smaller box's
/// volume over the larger one's.
std::pair<double, double> overlapOfSmaller(const Eigen::AlignedBox3d& a, const Eigen::AlignedBox3d& b) {
  if (a.isEmpty() || b.isEmpty()) return {0, 0};
  const Eigen::AlignedBox3d i = a.intersection(b);
  if (i.isEmpty()) return {0, 0};
  const double smaller = std::min(a.volume(), b.volume()), larger = std::max(a.volume(), b.volume());
  if (!(smaller > 0)) return {0, 0};
  return {i.volume() / smaller, smaller / larger};
}

}  // namespace

map::Mesh activationMesh(const map::Mesh& mesh, const features::SegmentTable& table, const std::vector<float>& activation) {
  map::Mesh out = mesh;
  if (const auto range = heatRange({&table}, {&activation})) colourByActivation(out, table, activation, *range);
  return out;
}

void QueryConfig::validate() const {
  if (!(merge_overlap > 0 && merge_overlap <= 1)) throw std::invalid_argument("query.merge_overlap must be in (0, 1]");
  if (!(merge_volume_ratio >= 0 && merge_volume_ratio <= 1)) throw std::invalid_argument("query.merge_volume_ratio must be in [0, 1]");
  if (!(merge_score_gap >= 0)) throw std::invalid_argument("query.merge_score_gap must be >= 0");
  if (min_voxels < 1) throw std::invalid_argument("query.min_voxels must be >= 1");
}

std::vector<std::vector<float>> activations(const submap::SubmapManager& submaps, const std::vector<float>& query) {
  std::vector<std::vector<float>> out;
  for (std::size_t i = 0; i < submaps.size(); ++i) out.push_back(activations(submaps.submap(i).segments, query));
  return out;
}

// Greedy 3-D non-maximum suppression (the paper's planner does a 3-D NMS over segment cubes,
// "since objects can be either over-segmented or represented in several submaps"): segments
// best first; one whose box (in W) overlaps an accepted hit by at least merge_overlap of the
// smaller box's volume is merged into it, from whichever submap, when the two are alike in
// size (the smaller box holds at least merge_volume_ratio of the larger one's volume) or in
// score (within merge_score_gap). The smaller box, not the union: a part of an object (the
// oversegmentation), or a partial view of it from another submap, lies mostly inside the
// object's box and scores like it; a small object on a large segment (a book on the floor)
// differs in size and in score, and stays a hit of its own. So the list shows places, each
// once.
std::vector<SubmapHit> searchSubmaps(const submap::SubmapManager& submaps, const std::vector<std::vector<float>>& act,
                                     std::size_t k, const QueryConfig& cfg) {
  cfg.validate();
  if (act.size() != submaps.size()) throw std::invalid_argument("searchSubmaps: one activation list per submap needed");
  for (std::size_t i = 0; i < act.size(); ++i)
    if (act[i].size() != submaps.submap(i).segments.size())
      throw std::invalid_argument("searchSubmaps: an activation list differs in length from its submap's table");
  const double pad = 0.5 * submaps.mapConfig().voxel_size;  // boxes bound voxel centres: pad them to voxel faces
  std::vector<SubmapHit> candidates;
  for (std::size_t i = 0; i < submaps.size(); ++i) {
    const auto& s = submaps.submap(i);
    for (const Hit& h : topK(s.segments, act[i], s.segments.size(), std::uint32_t(cfg.min_voxels))) {
      SubmapHit c;
      c.submap = i;
      c.hit = h;
      c.centroid_W = s.T_WK * h.segment.centroid_K;
      c.box_W = transformBox(h.segment.box_K, s.T_WK, pad);
      candidates.push_back(std::move(c));
    }
  }
  std::stable_sort(candidates.begin(), candidates.end(), [](const SubmapHit& a, const SubmapHit& b) {
    return a.hit.score > b.hit.score || (a.hit.score == b.hit.score && a.submap < b.submap);
  });
  std::vector<SubmapHit> out;
  for (auto& c : candidates) {
    bool merged = false;
    for (auto& h : out) {
      const auto [overlap, ratio] = overlapOfSmaller(h.box_W, c.box_W);
      if (overlap < cfg.merge_overlap) continue;
      if (ratio < cfg.merge_volume_ratio && h.hit.score - c.hit.score > cfg.merge_score_gap) continue;
      h.merged.emplace_back(c.submap, c.hit.segment.id);
      merged = true;
      break;
    }
    if (!merged) {
      if (out.size() == k) continue;  // further candidates may still merge into an accepted hit
      out.push_back(std::move(c));
    }
  }
  return out;
}

map::Mesh activationMesh(const submap::SubmapManager& submaps, const std::vector<std::vector<float>>& act) {
  if (act.size() != submaps.size()) throw std::invalid_argument("activationMesh: one activation list per submap needed");
  std::vector<const features::SegmentTable*> tables;
  std::vector<const std::vector<float>*> acts;
  for (std::size_t i = 0; i < submaps.size(); ++i) tables.push_back(&submaps.submap(i).segments), acts.push_back(&act[i]);
  const auto range = heatRange(tables, acts);
  return submaps.mesh([&](std::size_t i, map::Mesh& m) {
    if (range) colourByActivation(m, submaps.submap(i).segments, act[i], *range);
  });
}

nlohmann::json hitJson(const SubmapHit& h, const submap::SubmapManager& submaps) {
  const auto& seg = h.hit.segment;
  nlohmann::json j;
  j["segment"] = seg.id;
  j["score"] = h.hit.score;
  j["voxels"] = seg.voxels;
  j["centroid"] = {h.centroid_W.x(), h.centroid_W.y(), h.centroid_W.z()};  // W
  if (!h.box_W.isEmpty()) {
    j["bbox_min"] = {h.box_W.min().x(), h.box_W.min().y(), h.box_W.min().z()};
    j["bbox_max"] = {h.box_W.max().x(), h.box_W.max().y(), h.box_W.max().z()};
  }
  j["pixels"] = seg.pixels;
  j["submap"] = h.submap;
  j["keyframe_id"] = submaps.submap(h.submap).keyframe_id;
  nlohmann::json merged = nlohmann::json::array();
  for (const auto& [sm, id] : h.merged) merged.push_back({{"submap", sm}, {"segment", id}});
  j["merged"] = merged;
  return j;
}

}  // namespace fa::query
