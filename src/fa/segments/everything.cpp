#include "fa/segments/everything.hpp"

#include <algorithm>
#include <stdexcept>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "fa/segments/segmenters.hpp"

namespace fa::segments {

void EfficientSamConfig::validate() const {
  auto bad = [](const char* field, const std::string& why) {
    throw std::invalid_argument(fmt::format("efficientsam.{} {}", field, why));
  };
  if (grid < 1 || grid > 64) bad("grid", "must be in [1, 64]");
  if (decode_size < 8 || decode_size > 1024) bad("decode_size", "must be in [8, 1024]");
  if (!(iou_threshold >= 0 && iou_threshold <= 1)) bad("iou_threshold", "must be in [0, 1]");
  if (!(stability_threshold >= 0 && stability_threshold <= 1)) bad("stability_threshold", "must be in [0, 1]");
  if (!(stability_offset >= 0)) bad("stability_offset", "must be >= 0");
  if (min_region_px < 0) bad("min_region_px", "must be >= 0");
  if (!(nms_iou > 0 && nms_iou <= 1)) bad("nms_iou", "must be in (0, 1]");
  if (threads < 1) bad("threads", "must be >= 1");
}

std::vector<cv::Point2f> promptGrid(int n, int width, int height) {
  std::vector<cv::Point2f> pts;
  pts.reserve(std::size_t(n) * std::size_t(n));
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) pts.emplace_back(float((j + 0.5) / n * width), float((i + 0.5) / n * height));
  return pts;
}

float stabilityScore(const float* logits, std::size_t count, float offset) {
  std::size_t strict = 0, loose = 0;
  for (std::size_t i = 0; i < count; ++i) strict += logits[i] > offset, loose += logits[i] > -offset;
  return loose > 0 ? float(strict) / float(loose) : 0.f;
}

namespace {
/// Sets the mask to `value` on the components whose flag is set; whether any flag was.
bool setFlagged(cv::Mat& mask, const cv::Mat& labels, const std::vector<std::uint8_t>& flagged, std::uint8_t value) {
  if (std::none_of(flagged.begin(), flagged.end(), [](std::uint8_t f) { return f != 0; })) return false;
  for (int y = 0; y < mask.rows; ++y) {
    const int* l = labels.ptr<int>(y);
    std::uint8_t* m = mask.ptr<std::uint8_t>(y);
    for (int x = 0; x < mask.cols; ++x)
      if (flagged[std::size_t(l[x])]) m[x] = value;
  }
  return true;
}
}  // namespace

bool removeSmallRegions(cv::Mat& mask, int min_px) {
  if (min_px <= 0) return false;
  bool changed = false;
  // Image-sized scratch kept between calls (one set per thread): called for every surviving
  // mask of every frame.
  thread_local cv::Mat labels, stats, centroids, inv;
  // Islands: small foreground components go.
  const int n_fg = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 4, CV_32S);
  std::vector<std::uint8_t> drop(std::size_t(n_fg), 0);
  for (int k = 1; k < n_fg; ++k) drop[std::size_t(k)] = stats.at<int>(k, cv::CC_STAT_AREA) < min_px;
  changed |= setFlagged(mask, labels, drop, 0);
  // Holes: small background components not touching the border are filled.
  cv::compare(mask, 0, inv, cv::CMP_EQ);
  const int n_bg = cv::connectedComponentsWithStats(inv, labels, stats, centroids, 4, CV_32S);
  std::vector<std::uint8_t> fill(std::size_t(n_bg), 0);
  for (int k = 1; k < n_bg; ++k) {
    const int x = stats.at<int>(k, cv::CC_STAT_LEFT), y = stats.at<int>(k, cv::CC_STAT_TOP);
    const int w = stats.at<int>(k, cv::CC_STAT_WIDTH), h = stats.at<int>(k, cv::CC_STAT_HEIGHT);
    const bool border = x == 0 || y == 0 || x + w == mask.cols || y + h == mask.rows;
    fill[std::size_t(k)] = !border && stats.at<int>(k, cv::CC_STAT_AREA) < min_px;
  }
  changed |= setFlagged(mask, labels, fill, 255);
  return changed;
}

void selectEverythingMasks(const float* logits, const float* iou, int queries, int size, int width, int height,
                           const EfficientSamConfig& cfg, MaskSet& out) {
  out.width = width, out.height = height;
  out.masks.clear();
  const std::size_t plane = std::size_t(size) * std::size_t(size);
  cv::Mat up, binary;  // reused across the survivors
  for (int q = 0; q < queries; ++q) {
    // The three candidates are not sorted: take the best predicted IoU.
    int best = 0;
    for (int k = 1; k < 3; ++k)
      if (iou[q * 3 + k] > iou[q * 3 + best]) best = k;
    const float score = iou[q * 3 + best];
    if (!(score > cfg.iou_threshold)) continue;
    const float* lg = logits + (std::size_t(q) * 3 + std::size_t(best)) * plane;
    if (!(stabilityScore(lg, plane, cfg.stability_offset) > cfg.stability_threshold)) continue;
    // Upsample the survivor's logits only, threshold at 0, clean.
    const cv::Mat low(size, size, CV_32FC1, const_cast<float*>(lg));
    cv::resize(low, up, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
    cv::compare(up, 0.f, binary, cv::CMP_GT);  // into the kept buffer
    removeSmallRegions(binary, cfg.min_region_px);
    const int area = cv::countNonZero(binary);
    if (area == 0) continue;
    Mask m;
    m.box = cv::boundingRect(binary);
    m.pixels = binary(m.box).clone();
    m.area = area;
    m.score = std::clamp(score, 0.f, 1.f);
    out.masks.push_back(std::move(m));
  }
  nonMaxSuppression(out.masks, cfg.nms_iou);
}

}  // namespace fa::segments
