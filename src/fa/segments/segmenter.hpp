#pragma once
// Step 4 of the pipeline, first half: a class-agnostic segmenter proposes binary masks E_t
// for the colour image (EfficientSAM "segment everything" in the paper). Masks may overlap
// and need not cover the image; tracking (tracker.hpp) turns them into the id image K_t.
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/dataset/ground_truth.hpp"

namespace fa::segments {

/// One mask, stored inside its bounding box.
struct Mask {
  cv::Rect box;       ///< bounding box in image pixels
  cv::Mat pixels;     ///< CV_8UC1 of box.size(), nonzero = inside
  float score = 1.f;  ///< the segmenter's confidence (predicted IoU for EfficientSAM), in [0, 1]
  int area = 0;       ///< number of nonzero pixels
};

/// The masks of one frame. Reused across frames: segment() clears it and refills it.
struct MaskSet {
  int width = 0, height = 0;  ///< image size the masks refer to
  std::vector<Mask> masks;
};

/// What a segmenter may read. Colour is CV_8UC3 BGR; depth CV_32FC1 metres (0 = invalid),
/// registered to the colour; labels are the frame's ground truth, for the simulation backend
/// only (nullptr when the dataset has none).
struct SegmenterInput {
  const cv::Mat* colour = nullptr;
  const cv::Mat* depth = nullptr;
  const dataset::FrameLabels* labels = nullptr;
  std::size_t frame_index = 0;  ///< seeds per-frame randomness (with the configured seed)
};

class Segmenter {
 public:
  virtual ~Segmenter() = default;
  virtual std::string name() const = 0;
  /// Whether segment() needs SegmenterInput::labels.
  virtual bool needsGroundTruth() const { return false; }
  /// Proposes the masks of one frame into `out` (cleared first). Deterministic for a given
  /// input, frame index and seed.
  virtual void segment(const SegmenterInput& in, MaskSet& out) = 0;
};

}  // namespace fa::segments
