#include "fa/query/query.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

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
  std::vector<float> out(table.size(), -1.f), f(std::size_t(table.dim()));
  for (std::size_t r = 0; r < table.size(); ++r) {
    table.feature(r, f.data());
    double dot = 0, n = 0;
    for (std::size_t i = 0; i < f.size(); ++i) dot += double(f[i]) * query[i], n += double(f[i]) * f[i];
    if (n > 0) out[r] = float(dot);
  }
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

map::Mesh activationMesh(const map::Mesh& mesh, const features::SegmentTable& table, const std::vector<float>& activation) {
  map::Mesh out = mesh;
  std::vector<float> valid;
  for (std::size_t r = 0; r < activation.size(); ++r)
    if (activation[r] > -1.f && table.segments()[r].voxels > 0) valid.push_back(activation[r]);
  if (valid.empty()) return out;
  std::sort(valid.begin(), valid.end());
  const float lo = valid[valid.size() / 2], hi = valid.back();
  cv::Mat lut(1, 256, CV_8UC1), colours;
  for (int i = 0; i < 256; ++i) lut.at<std::uint8_t>(0, i) = std::uint8_t(i);
  cv::applyColorMap(lut, colours, cv::COLORMAP_TURBO);
  for (std::size_t i = 0; i < out.vertices_K.size(); ++i) {
    const int r = table.row(out.segments[i]);
    if (r < 0 || activation[std::size_t(r)] <= -1.f) {
      out.colours[i] = {110, 110, 110};
      continue;
    }
    const float a = std::clamp((activation[std::size_t(r)] - lo) / std::max(1e-6f, hi - lo), 0.f, 1.f);
    const cv::Vec3b c = colours.at<cv::Vec3b>(0, int(std::lround(a * 255)));  // BGR
    out.colours[i] = {c[2], c[1], c[0]};
  }
  return out;
}

}  // namespace fa::query
