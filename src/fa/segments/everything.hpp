#pragma once
// EfficientSAM's "segment everything" mode without the network: the prompt grid, and the
// post-processing of the decoder's low-resolution mask logits into a MaskSet (per prompt the
// mask with the best predicted IoU; IoU and stability filters; upsampling of the survivors
// only; small holes and islands removed; duplicates suppressed). The upstream defaults are
// listed in ../shared/docs/models.md. efficientsam_segmenter.cpp runs the network and calls
// these; the tests feed them hand-made logits.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/segments/segmenter.hpp"

namespace fa::segments {

struct EfficientSamConfig {
  std::string models = "models";          ///< folder with the model (--models)
  std::string model = "efficientsam.pt";  ///< scripted EfficientSAM, in the models folder
  int grid = 6;                 ///< prompts per image side: grid x grid single positive points at cell centres
  int decode_size = 256;        ///< px, side of the low-resolution decoded masks
  float iou_threshold = 0.7f;   ///< keep a mask whose predicted IoU exceeds this
  float stability_threshold = 0.9f;  ///< keep a mask whose stability exceeds this
  float stability_offset = 1.f;      ///< stability = count(logit > +offset) / count(logit > -offset)
  int min_region_px = 100;      ///< px (of the image), holes and islands smaller than this are removed
  float nms_iou = 0.7f;         ///< suppress a mask overlapping a better one by more than this IoU
  bool half_resolution = false; ///< feed the network the image at half size (the paper's robot setting)
  int threads = 1;              ///< libtorch intra-op threads
  std::string device = "cpu";   ///< cpu, cuda or cuda:N (CUDA needs a CUDA build of libtorch)

  template <class V>
  void visit(V&& v) {
    v("models", models, "", "folder of the TorchScript models (fa models tiny DIR writes test ones)");
    v("model", model, "", "scripted EfficientSAM file, in the models folder");
    v("grid", grid, "points", "prompt grid per image side (grid^2 single-point prompts)");
    v("decode_size", decode_size, "px", "side of the low-resolution decoded masks");
    v("iou_threshold", iou_threshold, "", "minimum predicted IoU of a kept mask");
    v("stability_threshold", stability_threshold, "", "minimum stability score of a kept mask");
    v("stability_offset", stability_offset, "logit", "logit offset of the stability score");
    v("min_region_px", min_region_px, "px", "holes and islands below this area are removed");
    v("nms_iou", nms_iou, "", "IoU above which the lower-scored of two masks is dropped");
    v("half_resolution", half_resolution, "", "run the network on the half-size image");
    v("threads", threads, "threads", "libtorch intra-op threads");
    v("device", device, "", "cpu, cuda or cuda:N (cuda needs a CUDA build of libtorch)");
  }
  /// Throws std::invalid_argument naming the field that is out of range.
  void validate() const;
};

/// The prompt grid: n x n points at cell centres ((j + 0.5) / n W, (i + 0.5) / n H), row by
/// row, as (x, y) pixels of a width x height image.
std::vector<cv::Point2f> promptGrid(int n, int width, int height);

/// Stability score of one mask's logits: count(logit > +offset) / count(logit > -offset), 0
/// when no logit exceeds -offset.
float stabilityScore(const float* logits, std::size_t count, float offset);

/// Removes connected regions smaller than min_px from a binary CV_8UC1 mask: islands (4-
/// connected foreground components) and holes (background components that do not touch the
/// border). In place; returns whether anything changed.
bool removeSmallRegions(cv::Mat& mask, int min_px);

/// Post-processing of one image's decoder output. logits: Q prompts x 3 candidates x
/// (size x size) floats, row-major (Q, 3, size, size); iou: (Q, 3) predicted IoUs. The masks
/// are upsampled to width x height (bilinear on the logits, threshold 0), cleaned and
/// suppressed; out is cleared first. Each kept mask's score is its predicted IoU.
void selectEverythingMasks(const float* logits, const float* iou, int queries, int size, int width, int height,
                           const EfficientSamConfig& cfg, MaskSet& out);

}  // namespace fa::segments
