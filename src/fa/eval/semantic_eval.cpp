#include "fa/eval/semantic_eval.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include <fmt/format.h>
#include <nanoflann.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace fa::eval {

namespace {

// ---- nearest neighbours (nanoflann k-d tree over float points) ---------------------------

struct CloudAdaptor {
  const PointList* points;
  std::size_t kdtree_get_point_count() const { return points->size(); }
  float kdtree_get_pt(std::size_t i, std::size_t d) const { return (*points)[i][int(d)]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};

using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, CloudAdaptor, float, std::uint32_t>,
                                                   CloudAdaptor, 3, std::uint32_t>;

/// The k nearest points in the lexicographic order (squared distance, index): unlike
/// nanoflann's KNNResultSet, whose choice among equidistant points depends on the tree's
/// traversal, this one always keeps the lower indices among ties. That matters here: GT
/// voxels and predicted voxels lie on the same grid, so equal distances are common.
/// worstDist() is just above the current k-th distance so that nanoflann (which only offers
/// points with dist < worstDist()) still offers points tied with the k-th one.
class OrderedKnnResult {
 public:
  using DistanceType = float;
  using IndexType = std::uint32_t;

  explicit OrderedKnnResult(std::size_t k) : k_(k) {
    dist_.reserve(k + 1);
    index_.reserve(k + 1);
  }
  std::size_t size() const { return dist_.size(); }
  bool full() const { return dist_.size() == k_; }
  float worstDist() const {
    return full() ? std::nextafter(dist_.back(), std::numeric_limits<float>::infinity())
                  : std::numeric_limits<float>::infinity();
  }
  bool addPoint(float dist, std::uint32_t index) {
    if (full() && !before(dist, index, dist_.back(), index_.back())) return true;
    std::size_t i = dist_.size();
    while (i > 0 && before(dist, index, dist_[i - 1], index_[i - 1])) --i;
    dist_.insert(dist_.begin() + std::ptrdiff_t(i), dist);
    index_.insert(index_.begin() + std::ptrdiff_t(i), index);
    if (dist_.size() > k_) dist_.pop_back(), index_.pop_back();
    return true;
  }
  const std::vector<std::uint32_t>& indices() const { return index_; }

 private:
  static bool before(float d1, std::uint32_t i1, float d2, std::uint32_t i2) { return d1 < d2 || (d1 == d2 && i1 < i2); }
  std::size_t k_;
  std::vector<float> dist_;
  std::vector<std::uint32_t> index_;
};

/// For every query point, the indices of its k nearest points of `cloud` (fewer when the
/// cloud is smaller), in (distance, index) order. Queries run in parallel; the result does
/// not depend on the thread count.
std::vector<std::vector<std::uint32_t>> nearestNeighbours(const PointList& cloud, const PointList& queries,
                                                          std::size_t k, const std::vector<char>* query_mask = nullptr) {
  std::vector<std::vector<std::uint32_t>> out(queries.size());
  if (cloud.empty() || k == 0) return out;
  if (cloud.size() > std::numeric_limits<std::uint32_t>::max()) throw std::invalid_argument("too many points for the k-d tree");
  const CloudAdaptor adaptor{&cloud};
  KdTree tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, queries.size(), 1024), [&](const auto& range) {
    for (std::size_t q = range.begin(); q != range.end(); ++q) {
      if (query_mask && !(*query_mask)[q]) continue;
      OrderedKnnResult result(k);
      tree.findNeighbors(result, queries[q].data(), nanoflann::SearchParams());
      out[q] = result.indices();
    }
  });
  return out;
}

// ---- small helpers ---------------------------------------------------------------------

std::string normalisedName(const std::string& s) {
  std::size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  std::string out = s.substr(a, b - a);
  for (char& c : out) c = char(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

/// Rows of `m` scaled to unit length (double precision); zero rows stay zero.
std::vector<std::vector<double>> normalisedRows(const FeatureMatrix& m, const std::vector<int>& rows) {
  std::vector<std::vector<double>> out;
  out.reserve(rows.size());
  for (int r : rows) {
    std::vector<double> v(std::size_t(m.cols()));
    double n2 = 0;
    for (Eigen::Index j = 0; j < m.cols(); ++j) v[std::size_t(j)] = m(r, j), n2 += v[std::size_t(j)] * v[std::size_t(j)];
    if (n2 > 0) {
      const double inv = 1 / std::sqrt(n2);
      for (double& x : v) x *= inv;
    }
    out.push_back(std::move(v));
  }
  return out;
}

bool isZero(const std::vector<double>& v) {
  return std::all_of(v.begin(), v.end(), [](double x) { return x == 0; });
}

/// Unit-length text rows of the candidate classes; a zero row is a caller error.
std::vector<std::vector<double>> candidateText(const FeatureMatrix& class_text, const std::vector<int>& candidates) {
  for (int c : candidates)
    if (c < 0 || c >= class_text.rows())
      throw std::invalid_argument(fmt::format("candidate class {} has no row in the class text matrix ({} rows)", c,
                                              class_text.rows()));
  auto text = normalisedRows(class_text, candidates);
  for (std::size_t j = 0; j < text.size(); ++j)
    if (isZero(text[j])) throw std::invalid_argument(fmt::format("class {} has an all-zero text embedding", candidates[j]));
  return text;
}

double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

void checkPoints(const SegmentedPoints& p, const FeatureMatrix& class_text) {
  if (p.segment.size() != p.xyz.size())
    throw std::invalid_argument(fmt::format("predicted points: {} points but {} segment ids", p.xyz.size(), p.segment.size()));
  for (auto s : p.segment)
    if (s >= p.segment_features.rows())
      throw std::invalid_argument(
          fmt::format("predicted points: segment {} out of range ({} segment features)", s, p.segment_features.rows()));
  if (p.segment_features.rows() > 0 && p.segment_features.cols() != class_text.cols())
    throw std::invalid_argument(fmt::format("segment features have {} dimensions, class text embeddings {}",
                                            p.segment_features.cols(), class_text.cols()));
}

void checkPoints(const LabelledPoints& gt, const FeatureMatrix& class_text) {
  if (gt.class_id.size() != gt.xyz.size())
    throw std::invalid_argument(fmt::format("ground truth: {} points but {} class ids", gt.xyz.size(), gt.class_id.size()));
  for (int c : gt.class_id)
    if (c < 0 || std::size_t(c) >= gt.class_names.size())
      throw std::invalid_argument(fmt::format("ground truth: class id {} outside the class table ({} names)", c,
                                              gt.class_names.size()));
  if (std::size_t(class_text.rows()) != gt.class_names.size())
    throw std::invalid_argument(fmt::format("class text matrix has {} rows, the ground truth {} classes", class_text.rows(),
                                            gt.class_names.size()));
}

std::vector<char> presentClasses(const LabelledPoints& gt) {
  std::vector<char> present(gt.class_names.size(), 0);
  for (int c : gt.class_id) present[std::size_t(c)] = 1;
  return present;
}

/// Class 0, unnamed classes and the listed names.
std::vector<char> excludedClasses(const std::vector<std::string>& names, const std::vector<std::string>& list) {
  std::vector<char> ex(names.size(), 0);
  for (std::size_t c = 0; c < names.size(); ++c) ex[c] = c == 0 || classNameIn(names[c], list);
  return ex;
}

}  // namespace

PointList toPointList(const std::vector<Eigen::Vector3d>& points) {
  PointList out;
  out.reserve(points.size());
  for (const auto& p : points) out.push_back(p.cast<float>());
  return out;
}

// ---- text side -------------------------------------------------------------------------

std::vector<std::string> imagenetTemplates() {
  // CLIP (Radford et al. 2021), notebooks/Prompt_Engineering_for_ImageNet.ipynb, the 80
  // templates in the notebook's order.
  return {
      "a bad photo of a {}.",
      "a photo of many {}.",
      "a sculpture of a {}.",
      "a photo of the hard to see {}.",
      "a low resolution photo of the {}.",
      "a rendering of a {}.",
      "graffiti of a {}.",
      "a bad photo of the {}.",
      "a cropped photo of the {}.",
      "a tattoo of a {}.",
      "the embroidered {}.",
      "a photo of a hard to see {}.",
      "a bright photo of a {}.",
      "a photo of a clean {}.",
      "a photo of a dirty {}.",
      "a dark photo of the {}.",
      "a drawing of a {}.",
      "a photo of my {}.",
      "the plastic {}.",
      "a photo of the cool {}.",
      "a close-up photo of a {}.",
      "a black and white photo of the {}.",
      "a painting of the {}.",
      "a painting of a {}.",
      "a pixelated photo of the {}.",
      "a sculpture of the {}.",
      "a bright photo of the {}.",
      "a cropped photo of a {}.",
      "a plastic {}.",
      "a photo of the dirty {}.",
      "a jpeg corrupted photo of a {}.",
      "a blurry photo of the {}.",
      "a photo of the {}.",
      "a good photo of the {}.",
      "a rendering of the {}.",
      "a {} in a video game.",
      "a photo of one {}.",
      "a doodle of a {}.",
      "a close-up photo of the {}.",
      "a photo of a {}.",
      "the origami {}.",
      "the {} in a video game.",
      "a sketch of a {}.",
      "a doodle of the {}.",
      "a origami {}.",
      "a low resolution photo of a {}.",
      "the toy {}.",
      "a rendition of the {}.",
      "a photo of the clean {}.",
      "a photo of a large {}.",
      "a rendition of a {}.",
      "a photo of a nice {}.",
      "a photo of a weird {}.",
      "a blurry photo of a {}.",
      "a cartoon {}.",
      "art of a {}.",
      "a sketch of the {}.",
      "a embroidered {}.",
      "a pixelated photo of a {}.",
      "itap of the {}.",
      "a jpeg corrupted photo of the {}.",
      "a good photo of a {}.",
      "a plushie {}.",
      "a photo of the nice {}.",
      "a photo of the small {}.",
      "a photo of the weird {}.",
      "the cartoon {}.",
      "art of the {}.",
      "a drawing of the {}.",
      "a photo of the large {}.",
      "a black and white photo of a {}.",
      "the plushie {}.",
      "a dark photo of a {}.",
      "itap of a {}.",
      "graffiti of the {}.",
      "a toy {}.",
      "itap of my {}.",
      "a photo of a cool {}.",
      "a photo of a small {}.",
      "a tattoo of the {}.",
  };
}

std::string fillTemplate(const std::string& tmpl, const std::string& name) {
  const auto at = tmpl.find("{}");
  if (at == std::string::npos) return tmpl;
  return tmpl.substr(0, at) + name + tmpl.substr(at + 2);
}

FeatureMatrix embedClasses(const std::vector<std::string>& names, const std::vector<std::string>& templates,
                           const std::function<std::vector<float>(const std::string&)>& embed) {
  if (templates.empty()) throw std::invalid_argument("embedClasses: no prompt templates");
  FeatureMatrix out;
  std::size_t dim = 0;
  for (std::size_t i = 0; i < names.size(); ++i) {
    std::vector<double> sum;
    for (const auto& t : templates) {
      const std::string prompt = fillTemplate(t, names[i]);
      const std::vector<float> e = embed(prompt);
      if (dim == 0) {
        if (e.empty()) throw std::invalid_argument("embedClasses: empty embedding for '" + prompt + "'");
        dim = e.size();
        out.setZero(Eigen::Index(names.size()), Eigen::Index(dim));
      }
      if (e.size() != dim)
        throw std::invalid_argument(fmt::format("embedClasses: '{}' embeds to {} values, expected {}", prompt, e.size(), dim));
      if (sum.empty()) sum.assign(dim, 0.0);
      // Each prompt embedding is normalised before averaging (CLIP's zero-shot recipe).
      double n2 = 0;
      for (float x : e) n2 += double(x) * x;
      if (n2 <= 0) throw std::invalid_argument("embedClasses: all-zero embedding for '" + prompt + "'");
      const double inv = 1 / std::sqrt(n2);
      for (std::size_t j = 0; j < dim; ++j) sum[j] += e[j] * inv;
    }
    double n2 = 0;
    for (double x : sum) n2 += x * x;
    if (n2 <= 0) throw std::invalid_argument("embedClasses: the prompt embeddings of '" + names[i] + "' cancel out");
    const double inv = 1 / std::sqrt(n2);
    for (std::size_t j = 0; j < dim; ++j) out(Eigen::Index(i), Eigen::Index(j)) = float(sum[j] * inv);
  }
  return out;
}

// ---- class lists -------------------------------------------------------------------------

std::vector<std::string> findAnythingExcludedClasses() { return {"other", "floor", "wall", "ceiling", "door", "window"}; }

std::vector<std::string> rayFrontsIgnoredClasses() {
  return {"wall", "floor", "ceiling", "door", "window", "background", "unlabelled", "unlabeled"};
}

bool classNameIn(const std::string& name, const std::vector<std::string>& list) {
  const std::string n = normalisedName(name);
  if (n.empty()) return true;
  return std::any_of(list.begin(), list.end(), [&](const std::string& s) { return normalisedName(s) == n; });
}

// ---- confusion and metrics ---------------------------------------------------------------

Confusion::Confusion(std::vector<std::string> names)
    : class_names(std::move(names)), counts(class_names.size() * (class_names.size() + 1), 0) {}

std::int64_t Confusion::row(int g) const {
  std::int64_t s = 0;
  for (int p = 0; p < classes(); ++p) s += at(g, p);
  return s + at(g, kNone);
}

std::int64_t Confusion::col(int p) const {
  std::int64_t s = 0;
  for (int g = 0; g < classes(); ++g) s += at(g, p);
  return s;
}

std::int64_t Confusion::total() const {
  std::int64_t s = 0;
  for (auto c : counts) s += c;
  return s;
}

Confusion Confusion::pooled(const std::vector<const Confusion*>& parts) {
  std::vector<std::string> names;
  std::map<std::string, int> index;
  for (const auto* part : parts)
    for (const auto& n : part->class_names)
      if (!n.empty() && index.emplace(n, int(names.size())).second) names.push_back(n);
  Confusion out(names);
  for (const auto* part : parts) {
    std::vector<int> map(part->class_names.size(), -2);
    for (std::size_t c = 0; c < part->class_names.size(); ++c)
      if (!part->class_names[c].empty()) map[c] = index.at(part->class_names[c]);
    for (int g = 0; g < part->classes(); ++g) {
      if (map[std::size_t(g)] < 0) continue;
      for (int p = Confusion::kNone; p < part->classes(); ++p) {
        const auto n = part->at(g, p);
        if (n == 0) continue;
        const int pp = p == kNone ? kNone : map[std::size_t(p)];
        if (pp == -2) continue;  // an unnamed predicted class: cannot happen, see excludedClasses
        out.add(map[std::size_t(g)], pp, n);
      }
    }
  }
  return out;
}

SemanticResult scoreConfusion(const Confusion& confusion, const std::string& protocol, const std::string& scene) {
  SemanticResult r;
  r.protocol = protocol;
  r.scene = scene;
  r.confusion = confusion;
  const std::int64_t total = confusion.total();
  r.units = total;
  double sum_recall = 0, sum_iou = 0, weighted_iou = 0;
  std::int64_t sum_tp = 0;
  for (int c = 0; c < confusion.classes(); ++c) {
    const std::int64_t row = confusion.row(c), col = confusion.col(c), tp = confusion.at(c, c);
    if (row == 0 && col == 0) continue;
    ClassScore s;
    s.class_id = c;
    s.name = confusion.class_names[std::size_t(c)];
    s.gt = row;
    s.pred = col;
    s.tp = tp;
    const double iou = double(tp) / double(std::max<std::int64_t>(1, row + col - tp));
    const double recall = double(tp) / double(std::max<std::int64_t>(1, row));
    s.iou = 100 * iou;
    s.recall = 100 * recall;
    r.per_class.push_back(s);
    if (row > 0) {  // kept: the class has ground truth among the counted units
      ++r.kept_classes;
      sum_recall += recall;
      sum_iou += iou;
      weighted_iou += iou * double(row);
      sum_tp += tp;
    }
  }
  if (r.kept_classes > 0) {
    r.mAcc = 100 * sum_recall / double(r.kept_classes);
    r.mIoU = 100 * sum_iou / double(r.kept_classes);
  }
  if (total > 0) {
    r.fmIoU = 100 * weighted_iou / double(total);
    r.acc = 100 * double(sum_tp) / double(total);
  }
  return r;
}

nlohmann::json SemanticResult::toJson(bool details) const {
  nlohmann::json classes = nlohmann::json::array();
  for (const auto& c : per_class)
    classes.push_back({{"name", c.name}, {"gt", c.gt}, {"pred", c.pred}, {"tp", c.tp}, {"iou", c.iou}, {"recall", c.recall}});
  nlohmann::json j = {{"mAcc", mAcc}, {"fmIoU", fmIoU}, {"mIoU", mIoU}, {"acc", acc}, {"protocol", protocol},
                      {"per_class", classes}};
  if (details) {
    j["scene"] = scene;
    j["units"] = units;
    j["dropped"] = dropped;
    j["kept_classes"] = kept_classes;
  }
  return j;
}

std::string SemanticResult::toMarkdownTable() const {
  const char* unit = protocol == "rayfronts" ? "GT voxels" : "predicted points";
  std::string s = fmt::format("**{}**{}: mAcc {:.2f}, f-mIoU {:.2f}, mIoU {:.2f}, acc {:.2f} ({} {}, {} dropped, {} classes)\n\n",
                              protocol, scene.empty() ? "" : " " + scene, mAcc, fmIoU, mIoU, acc, units, unit, dropped,
                              kept_classes);
  s += "| class | GT | pred | TP | IoU % | recall % |\n|---|---:|---:|---:|---:|---:|\n";
  for (const auto& c : per_class)
    s += fmt::format("| {} | {} | {} | {} | {:.2f} | {:.2f} |\n", c.name, c.gt, c.pred, c.tp, c.iou, c.recall);
  return s;
}

// ---- labelling -----------------------------------------------------------------------------

std::vector<int> labelSegmentsByCosine(const FeatureMatrix& segment_features, const FeatureMatrix& class_text,
                                       const std::vector<int>& candidates) {
  std::vector<int> labels(std::size_t(segment_features.rows()), -1);
  if (candidates.empty() || segment_features.rows() == 0) return labels;
  if (segment_features.cols() != class_text.cols())
    throw std::invalid_argument(fmt::format("segment features have {} dimensions, class text embeddings {}",
                                            segment_features.cols(), class_text.cols()));
  std::vector<int> sorted = candidates;
  std::sort(sorted.begin(), sorted.end());
  sorted.erase(std::unique(sorted.begin(), sorted.end()), sorted.end());
  const auto text = candidateText(class_text, sorted);
  std::vector<int> all(std::size_t(segment_features.rows()));
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = int(i);
  const auto seg = normalisedRows(segment_features, all);
  for (std::size_t i = 0; i < seg.size(); ++i) {
    if (isZero(seg[i])) continue;
    double best = -std::numeric_limits<double>::infinity();
    for (std::size_t j = 0; j < sorted.size(); ++j) {
      const double c = dot(seg[i], text[j]);
      if (c > best) best = c, labels[i] = sorted[j];  // strict: ties keep the lower class id
    }
  }
  return labels;
}

std::vector<int> labelVoxelsRayFronts(const SegmentedPoints& voxels, const FeatureMatrix& class_text,
                                      const std::vector<int>& candidates, const RayFrontsOptions& opt) {
  const std::size_t n = voxels.size();
  std::vector<int> labels(n, -1);
  if (voxels.segment.size() != n) throw std::invalid_argument("predicted voxels: segment ids and points differ in number");
  std::vector<int> cand = candidates;
  std::sort(cand.begin(), cand.end());
  cand.erase(std::unique(cand.begin(), cand.end()), cand.end());
  const std::size_t m = cand.size();
  if (m == 0 || n == 0 || voxels.segment_features.rows() == 0) return labels;
  if (voxels.segment_features.cols() != class_text.cols())
    throw std::invalid_argument(fmt::format("segment features have {} dimensions, class text embeddings {}",
                                            voxels.segment_features.cols(), class_text.cols()));
  const auto text = candidateText(class_text, cand);

  // Step 1: p = softmax over the candidate classes of logit_scale * cos, per segment (every
  // voxel of a segment has the segment's feature, so its p is the segment's).
  const auto nseg = std::size_t(voxels.segment_features.rows());
  std::vector<char> used(nseg, 0);
  for (auto s : voxels.segment)
    if (s >= 0) used[std::size_t(s)] = 1;
  std::vector<int> used_rows;
  for (std::size_t s = 0; s < nseg; ++s)
    if (used[s]) used_rows.push_back(int(s));
  const auto feats = normalisedRows(voxels.segment_features, used_rows);
  std::vector<std::vector<double>> prob(nseg);  // empty = no feature -> no label
  for (std::size_t u = 0; u < used_rows.size(); ++u) {
    if (isZero(feats[u])) continue;
    std::vector<double> z(m);
    double zmax = -std::numeric_limits<double>::infinity();
    for (std::size_t j = 0; j < m; ++j) z[j] = opt.logit_scale * dot(feats[u], text[j]), zmax = std::max(zmax, z[j]);
    double sum = 0;
    for (double& v : z) v = std::exp(v - zmax), sum += v;
    for (double& v : z) v /= sum;
    prob[std::size_t(used_rows[u])] = std::move(z);
  }

  // Steps 2-4 per chunk of consecutive voxels, as RayFronts' compute_semseg_preds does:
  // (2) a class whose highest p over the chunk's voxels is below denoise_threshold is removed
  //     for that chunk (its p set to -inf; the other p are NOT re-normalised);
  // (3) label = arg-max of the remaining p (ties: lower class id);
  // (4) if that p is below prediction_threshold, or every class was removed, no label.
  const std::size_t chunk = opt.chunk_size == 0 ? n : opt.chunk_size;
  std::vector<double> chunk_max(m);
  std::vector<char> keep(m);
  for (std::size_t c0 = 0; c0 < n; c0 += chunk) {
    const std::size_t c1 = std::min(n, c0 + chunk);
    std::fill(chunk_max.begin(), chunk_max.end(), -std::numeric_limits<double>::infinity());
    for (std::size_t i = c0; i < c1; ++i) {
      const auto s = voxels.segment[i];
      if (s < 0 || prob[std::size_t(s)].empty()) continue;
      const auto& p = prob[std::size_t(s)];
      for (std::size_t j = 0; j < m; ++j) chunk_max[j] = std::max(chunk_max[j], p[j]);
    }
    for (std::size_t j = 0; j < m; ++j) keep[j] = !(chunk_max[j] < opt.denoise_threshold);
    for (std::size_t i = c0; i < c1; ++i) {
      const auto s = voxels.segment[i];
      if (s < 0 || prob[std::size_t(s)].empty()) continue;
      const auto& p = prob[std::size_t(s)];
      double best = -std::numeric_limits<double>::infinity();
      int best_j = -1;
      for (std::size_t j = 0; j < m; ++j)
        if (keep[j] && p[j] > best) best = p[j], best_j = int(j);
      if (best_j >= 0 && !(best < opt.prediction_threshold)) labels[i] = cand[std::size_t(best_j)];
    }
  }
  return labels;
}

// ---- protocols -------------------------------------------------------------------------

SemanticResult evaluateFindAnything(const SegmentedPoints& predicted, const LabelledPoints& gt,
                                    const FeatureMatrix& class_text, const FindAnythingOptions& opt,
                                    const std::string& scene) {
  checkPoints(gt, class_text);
  checkPoints(predicted, class_text);
  const auto& names = gt.class_names;
  const auto excluded = excludedClasses(names, opt.excluded);
  const auto present = presentClasses(gt);

  // Segment labels: arg-max cosine over the classes present in this scene's GT, minus the
  // excluded ones; no softmax, no threshold (spec).
  std::vector<int> candidates;
  for (std::size_t c = 0; c < names.size(); ++c)
    if (present[c] && !excluded[c]) candidates.push_back(int(c));
  const auto segment_label = labelSegmentsByCosine(predicted.segment_features, class_text, candidates);

  // Matching: every predicted point takes the class of its single nearest GT point, over ALL
  // GT points (excluded and unlabelled ones too, so that they can drop the points on them).
  const auto nn = nearestNeighbours(gt.xyz, predicted.xyz, 1);
  Confusion conf(names);
  std::int64_t dropped = 0;
  for (std::size_t i = 0; i < predicted.size(); ++i) {
    if (nn[i].empty()) {  // no GT at all: nothing to match against
      ++dropped;
      continue;
    }
    const int g = gt.class_id[nn[i][0]];
    if (excluded[std::size_t(g)]) {
      ++dropped;
      continue;
    }
    // A point without segment, or whose segment has no feature, is counted as "no label":
    // it is a mapped surface the map cannot name.
    const auto s = predicted.segment[i];
    const int p = s < 0 ? -1 : segment_label[std::size_t(s)];
    conf.add(g, p < 0 ? Confusion::kNone : p);
  }
  auto r = scoreConfusion(conf, "findanything", scene);
  r.dropped = dropped;
  return r;
}

SemanticResult evaluateRayFronts(const SegmentedPoints& predicted, const LabelledPoints& gt_voxels,
                                 const FeatureMatrix& class_text, const RayFrontsOptions& opt, const std::string& scene) {
  checkPoints(gt_voxels, class_text);
  checkPoints(predicted, class_text);
  if (opt.k <= 0) throw std::invalid_argument("rayfronts: k must be positive");
  const auto& names = gt_voxels.class_names;
  const auto ignored = excludedClasses(names, opt.ignored);
  const auto present = presentClasses(gt_voxels);

  // Ignored classes are not prompts at all (RayFronts maps them to its ignore index before
  // building the text embeddings), so they take no part in the softmax.
  std::vector<int> candidates;
  for (std::size_t c = 0; c < names.size(); ++c)
    if (!ignored[c] && (!opt.present_classes_only || present[c])) candidates.push_back(int(c));
  const auto voxel_label = labelVoxelsRayFronts(predicted, class_text, candidates, opt);

  // Matching: each counted GT voxel takes the most common label of its k nearest predicted
  // voxels (misses vote too, as label "none"); ties go to the smallest label with "none"
  // smallest, which is what torch.mode returns on the CPU (RayFronts: 0 = no prediction,
  // then the classes in ascending id order).
  std::vector<char> counted(gt_voxels.size());
  std::int64_t dropped = 0;
  for (std::size_t i = 0; i < gt_voxels.size(); ++i) {
    counted[i] = !ignored[std::size_t(gt_voxels.class_id[i])];
    dropped += !counted[i];
  }
  const auto nn = nearestNeighbours(predicted.xyz, gt_voxels.xyz, std::size_t(opt.k), &counted);
  Confusion conf(names);
  std::vector<int> votes;
  for (std::size_t i = 0; i < gt_voxels.size(); ++i) {
    if (!counted[i]) continue;
    votes.clear();
    for (auto j : nn[i]) votes.push_back(voxel_label[j]);
    std::sort(votes.begin(), votes.end());
    int label = Confusion::kNone, best = 0;
    for (std::size_t a = 0; a < votes.size();) {
      std::size_t b = a;
      while (b < votes.size() && votes[b] == votes[a]) ++b;
      if (int(b - a) > best) best = int(b - a), label = votes[a];  // strict: the smallest label wins ties
      a = b;
    }
    conf.add(gt_voxels.class_id[i], label < 0 ? Confusion::kNone : label);
  }
  auto r = scoreConfusion(conf, "rayfronts", scene);
  r.dropped = dropped;
  return r;
}

// ---- aggregation ---------------------------------------------------------------------------

namespace {
void checkSameProtocol(const std::vector<SemanticResult>& scenes) {
  if (scenes.empty()) throw std::invalid_argument("aggregation over no scenes");
  for (const auto& s : scenes)
    if (s.protocol != scenes.front().protocol)
      throw std::invalid_argument("cannot aggregate protocols '" + s.protocol + "' and '" + scenes.front().protocol + "'");
}
}  // namespace

SemanticResult pooledResult(const std::vector<SemanticResult>& scenes) {
  checkSameProtocol(scenes);
  std::vector<const Confusion*> parts;
  std::int64_t dropped = 0;
  for (const auto& s : scenes) parts.push_back(&s.confusion), dropped += s.dropped;
  auto r = scoreConfusion(Confusion::pooled(parts), scenes.front().protocol, "all");
  r.dropped = dropped;
  return r;
}

SemanticResult meanResult(const std::vector<SemanticResult>& scenes) {
  checkSameProtocol(scenes);
  SemanticResult r;
  r.protocol = scenes.front().protocol;
  r.scene = "mean";
  struct Acc {
    ClassScore s;
    int scenes_with_gt = 0;
  };
  std::vector<Acc> classes;
  std::map<std::string, std::size_t> index;
  const double n = double(scenes.size());
  for (const auto& s : scenes) {
    r.mAcc += s.mAcc / n;
    r.fmIoU += s.fmIoU / n;
    r.mIoU += s.mIoU / n;
    r.acc += s.acc / n;
    r.units += s.units;
    r.dropped += s.dropped;
    for (const auto& c : s.per_class) {
      auto [it, fresh] = index.emplace(c.name, classes.size());
      if (fresh) classes.push_back({ClassScore{int(classes.size()), c.name}, 0});
      auto& a = classes[it->second];
      a.s.gt += c.gt, a.s.pred += c.pred, a.s.tp += c.tp;
      if (c.gt > 0) a.s.iou += c.iou, a.s.recall += c.recall, ++a.scenes_with_gt;
    }
  }
  for (auto& a : classes) {
    if (a.scenes_with_gt > 0) a.s.iou /= a.scenes_with_gt, a.s.recall /= a.scenes_with_gt, ++r.kept_classes;
    r.per_class.push_back(a.s);
  }
  return r;
}

}  // namespace fa::eval
