#pragma once
// A real, weight-free class-agnostic segmenter for data without ground truth and without
// network weights: Felzenszwalb-Huttenlocher graph segmentation (OpenCV contrib's
// cv::ximgproc::segmentation::GraphSegmentation) of the colour image, optionally with depth
// as a fourth channel, so that a depth step separates regions of the same colour.
//
// It stands in for EfficientSAM where no weights are available; its regions are a
// partition (no nested masks, no overlaps) and follow colour edges rather than objects.
//
// Per frame: downscale by an integer factor (`downscale`, or with 0 the smallest one that
// brings the width to process_width or less: 2 at 640 px, 3 at 1200 px; F-H's cost grows
// slightly faster than the pixel count), area averaging for colour and nearest for depth;
// k and min_size are scaled by 1/factor^2 so that they mean the same at any factor; build
// a float image B, G, R (0..255) and, with use_depth, depth_weight x depth in metres, with
// invalid depth filled from the nearest valid pixel to its left (else right) in the row so
// that holes do not become regions of their own; segment; upsample the labels (nearest);
// every region of at least min_mask_area px becomes a Mask with score 1 (graph segmentation
// has no confidence); the largest max_masks are kept, largest first.
// Not thread-safe: one object per thread.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/segments/segmenter.hpp"

namespace cv::ximgproc::segmentation {
class GraphSegmentation;  // opencv2/ximgproc/segmentation.hpp, kept out of this header
}

namespace fa::segments {

struct GraphSegmenterConfig {
  double sigma = 0.8;         ///< px at the processing resolution, Gaussian smoothing before the graph
  double k = 1600;            ///< merge threshold scale k/|C|, |C| in full-resolution px: larger, larger regions
  int min_size = 800;         ///< px at full resolution, smaller regions are merged into a neighbour
  bool use_depth = true;      ///< add depth as a fourth channel
  double depth_weight = 60;   ///< colour levels per metre of depth in that channel
  int downscale = 0;          ///< process at 1/downscale of the image size (speed); 0 = auto
  int process_width = 400;    ///< px, with downscale 0: the smallest factor giving at most this width
  int min_mask_area = 400;    ///< px at full resolution, smaller regions make no mask
  int max_masks = 64;         ///< most masks per frame, the largest kept

  template <class V>
  void visit(V&& v) {
    v("sigma", sigma, "px", "Gaussian smoothing at the processing resolution");
    v("k", k, "", "merge threshold scale k/|C|, |C| in full-resolution px (larger: larger regions)");
    v("min_size", min_size, "px", "full-resolution size below which regions are merged into a neighbour");
    v("use_depth", use_depth, "", "use depth as a fourth channel");
    v("depth_weight", depth_weight, "levels/m", "colour levels per metre of depth in the depth channel");
    v("downscale", downscale, "", "process at 1/downscale of the image size (0 = auto from process_width)");
    v("process_width", process_width, "px", "with downscale 0: smallest integer factor giving at most this width");
    v("min_mask_area", min_mask_area, "px", "full-resolution regions smaller than this make no mask");
    v("max_masks", max_masks, "", "most masks per frame (the largest are kept)");
  }
};

class GraphSegmenter final : public Segmenter {
 public:
  /// Throws std::invalid_argument for a config out of range (sigma or k negative,
  /// downscale < 0, process_width < 16 with downscale 0, max_masks < 1).
  explicit GraphSegmenter(const GraphSegmenterConfig& cfg);

  std::string name() const override { return "graph"; }
  /// Needs in.colour (CV_8UC3); in.depth (CV_32FC1 of the same size) is used when present
  /// and use_depth is set. Throws std::invalid_argument on a missing or ill-typed input.
  void segment(const SegmenterInput& in, MaskSet& out) override;

  const GraphSegmenterConfig& config() const { return cfg_; }

 private:
  struct Region {
    int area = 0;
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // inclusive
  };

  GraphSegmenterConfig cfg_;
  cv::Ptr<cv::ximgproc::segmentation::GraphSegmentation> graph_;
  int graph_factor_ = 0;  // the downscale factor graph_'s min_size was set for
  // Scratch kept across frames.
  cv::Mat small_colour_, small_depth_, stack_, small_labels_, labels_;
  std::vector<Region> regions_;
  std::vector<int> order_;
};

}  // namespace fa::segments
