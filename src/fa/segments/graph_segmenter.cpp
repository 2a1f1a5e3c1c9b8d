#include "fa/segments/graph_segmenter.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <opencv2/ximgproc/segmentation.hpp>
#include <stdexcept>

namespace fa::segments {

namespace {

/// Replaces invalid depth (not > 0) by the nearest valid value to its left in the row, or
/// to its right at the start of a row; a row without valid depth stays 0.
void fillDepthHoles(cv::Mat& depth) {
  for (int y = 0; y < depth.rows; ++y) {
    float* row = depth.ptr<float>(y);
    int first = 0;
    while (first < depth.cols && !(row[first] > 0)) ++first;
    if (first == depth.cols) {
      std::fill(row, row + depth.cols, 0.f);
      continue;
    }
    std::fill(row, row + first, row[first]);
    for (int x = first + 1; x < depth.cols; ++x)
      if (!(row[x] > 0)) row[x] = row[x - 1];
  }
}

}  // namespace

GraphSegmenter::GraphSegmenter(const GraphSegmenterConfig& cfg) : cfg_(cfg) {
  if (!(cfg.sigma >= 0) || !(cfg.k >= 0))
    throw std::invalid_argument(
        fmt::format("graph segmenter: sigma = {} and k = {} must not be negative", cfg.sigma, cfg.k));
  if (cfg.downscale < 0 || cfg.downscale > 16)
    throw std::invalid_argument(fmt::format("graph segmenter: downscale = {} is not in [0, 16]", cfg.downscale));
  if (cfg.downscale == 0 && cfg.process_width < 16)
    throw std::invalid_argument(
        fmt::format("graph segmenter: process_width = {} is below 16 px (with downscale 0)", cfg.process_width));
  if (cfg.max_masks < 1)
    throw std::invalid_argument(fmt::format("graph segmenter: max_masks = {} must be at least 1", cfg.max_masks));
  if (cfg.min_size < 0 || cfg.min_mask_area < 0)
    throw std::invalid_argument("graph segmenter: min_size and min_mask_area must not be negative");
  graph_ = cv::ximgproc::segmentation::createGraphSegmentation(cfg.sigma, float(cfg.k), std::max(1, cfg.min_size));
}

void GraphSegmenter::segment(const SegmenterInput& in, MaskSet& out) {
  if (!in.colour || in.colour->empty() || in.colour->type() != CV_8UC3)
    throw std::invalid_argument("graph segmenter: needs a CV_8UC3 colour image");
  const cv::Mat& colour = *in.colour;
  const bool use_depth = cfg_.use_depth && in.depth && !in.depth->empty();
  if (use_depth && (in.depth->type() != CV_32FC1 || in.depth->size() != colour.size()))
    throw std::invalid_argument("graph segmenter: depth must be CV_32FC1 of the colour image's size");

  const int w = colour.cols, h = colour.rows;
  const int s = cfg_.downscale > 0 ? cfg_.downscale : std::max(1, (w + cfg_.process_width - 1) / cfg_.process_width);
  if (s != graph_factor_) {
    // F-H counts component sizes in pixels of the image it sees: k / |C| and min_size are
    // given for full-resolution pixels, so that the regions do not depend on the factor.
    graph_->setK(float(cfg_.k / (s * s)));
    graph_->setMinSize(std::max(1, int(std::lround(double(cfg_.min_size) / (s * s)))));
    graph_factor_ = s;
  }
  const cv::Size small(std::max(1, w / s), std::max(1, h / s));
  if (small == colour.size())
    small_colour_ = colour;
  else
    cv::resize(colour, small_colour_, small, 0, 0, cv::INTER_AREA);

  // The image F-H sees: float B, G, R in colour levels, plus weighted depth.
  if (use_depth) {
    if (small == colour.size())
      in.depth->copyTo(small_depth_);
    else
      cv::resize(*in.depth, small_depth_, small, 0, 0, cv::INTER_NEAREST);  // no blending across steps
    fillDepthHoles(small_depth_);
    stack_.create(small, CV_32FC4);
    const float weight = float(cfg_.depth_weight);
    for (int y = 0; y < small.height; ++y) {
      const cv::Vec3b* c = small_colour_.ptr<cv::Vec3b>(y);
      const float* d = small_depth_.ptr<float>(y);
      cv::Vec4f* o = stack_.ptr<cv::Vec4f>(y);
      for (int x = 0; x < small.width; ++x) o[x] = cv::Vec4f(c[x][0], c[x][1], c[x][2], weight * d[x]);
    }
  } else {
    small_colour_.convertTo(stack_, CV_32FC3);
  }
  graph_->processImage(stack_, small_labels_);
  if (small == colour.size())
    labels_ = small_labels_;
  else
    cv::resize(small_labels_, labels_, colour.size(), 0, 0, cv::INTER_NEAREST);

  // One pass for every region's area and box; labels are 0..n-1.
  double max_label = 0;
  cv::minMaxLoc(small_labels_, nullptr, &max_label);
  const std::size_t n = std::size_t(max_label) + 1;
  regions_.assign(n, Region{0, std::numeric_limits<int>::max(), std::numeric_limits<int>::max(), -1, -1});
  for (int y = 0; y < h; ++y) {
    const int* row = labels_.ptr<int>(y);
    int run_start = 0;
    for (int x = 1; x <= w; ++x) {
      if (x < w && row[x] == row[run_start]) continue;
      Region& r = regions_[std::size_t(row[run_start])];
      r.area += x - run_start;
      r.x0 = std::min(r.x0, run_start);
      r.x1 = std::max(r.x1, x - 1);
      r.y0 = std::min(r.y0, y);
      r.y1 = y;
      run_start = x;
    }
  }
  order_.clear();
  for (std::size_t i = 0; i < n; ++i)
    if (regions_[i].area >= std::max(1, cfg_.min_mask_area)) order_.push_back(int(i));
  std::sort(order_.begin(), order_.end(), [&](int a, int b) {
    return regions_[std::size_t(a)].area != regions_[std::size_t(b)].area
               ? regions_[std::size_t(a)].area > regions_[std::size_t(b)].area
               : a < b;
  });
  if (order_.size() > std::size_t(cfg_.max_masks)) order_.resize(std::size_t(cfg_.max_masks));

  out.width = w;
  out.height = h;
  out.masks.clear();
  out.masks.reserve(order_.size());
  for (int label : order_) {
    const Region& r = regions_[std::size_t(label)];
    Mask m;
    m.box = cv::Rect(r.x0, r.y0, r.x1 - r.x0 + 1, r.y1 - r.y0 + 1);
    cv::compare(labels_(m.box), cv::Scalar(label), m.pixels, cv::CMP_EQ);
    m.area = r.area;
    m.score = 1.f;
    out.masks.push_back(std::move(m));
  }
}

}  // namespace fa::segments
