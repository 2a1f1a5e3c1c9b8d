#include "fa/segments/segmenters.hpp"

#include "fa/segments/efficientsam_segmenter.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <stdexcept>

namespace fa::segments {

const std::vector<std::string>& segmenterNames() {
  static const std::vector<std::string> names = {"sim", "graph", "efficientsam"};
  return names;
}

std::unique_ptr<Segmenter> makeSegmenter(const std::string& name, const SimSegmenterConfig& sim,
                                         const GraphSegmenterConfig& graph, const dataset::GroundTruthTables* gt,
                                         const EfficientSamConfig& efficientsam) {
  if (name == "sim") {
    if (!gt)
      throw std::invalid_argument(
          "segmenter 'sim' simulates masks from ground-truth labels, and this dataset has none; use 'graph' "
          "(or a dataset with instance labels: synthetic, replica-sem)");
    return std::make_unique<SimSegmenter>(sim, *gt);
  }
  if (name == "graph") return std::make_unique<GraphSegmenter>(graph);
  if (name == "efficientsam") return makeEfficientSamSegmenter(efficientsam);
  throw std::invalid_argument(
      fmt::format("unknown segmenter '{}' (valid: {})", name, fmt::join(segmenterNames(), ", ")));
}

double maskIoU(const Mask& a, const Mask& b) {
  const cv::Rect inter = a.box & b.box;
  if (inter.empty()) return 0;
  int both = 0;
  for (int y = inter.y; y < inter.br().y; ++y) {
    const unsigned char* pa = a.pixels.ptr<unsigned char>(y - a.box.y) + (inter.x - a.box.x);
    const unsigned char* pb = b.pixels.ptr<unsigned char>(y - b.box.y) + (inter.x - b.box.x);
    for (int x = 0; x < inter.width; ++x) both += (pa[x] != 0) & (pb[x] != 0);
  }
  const int uni = a.area + b.area - both;
  return uni > 0 ? double(both) / double(uni) : 0.0;
}

void nonMaxSuppression(std::vector<Mask>& masks, double iou_threshold) {
  std::sort(masks.begin(), masks.end(), [](const Mask& a, const Mask& b) {
    if (a.score != b.score) return a.score > b.score;
    if (a.area != b.area) return a.area > b.area;
    return std::make_pair(a.box.y, a.box.x) < std::make_pair(b.box.y, b.box.x);
  });
  std::size_t kept = 0;
  for (std::size_t i = 0; i < masks.size(); ++i) {
    bool suppressed = false;
    for (std::size_t j = 0; j < kept && !suppressed; ++j) {
      // IoU > t needs the smaller area to exceed t times the larger one: a cheap pre-test.
      const double lo = std::min(masks[i].area, masks[j].area), hi = std::max(masks[i].area, masks[j].area);
      if (lo <= iou_threshold * hi) continue;
      suppressed = maskIoU(masks[i], masks[j]) > iou_threshold;
    }
    if (suppressed) continue;
    if (kept != i) masks[kept] = std::move(masks[i]);
    ++kept;
  }
  masks.resize(kept);
}

}  // namespace fa::segments
