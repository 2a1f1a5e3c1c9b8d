#pragma once
// Step 5 of the pipeline, the encoders: a dense vision-language image encoder (CLIP made
// dense the MaskCLIP way in the paper) gives one feature per cell of a coarse patch grid,
// and its text side embeds queries into the same space.
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/dataset/ground_truth.hpp"

namespace fa::features {

/// Dense features on a rows x cols patch grid over an image of image_width x image_height
/// pixels: cell (r, c) covers the pixels with floor(v * rows / image_height) = r and
/// floor(u * cols / image_width) = c (nearest cell), and its centre is the sample point
/// for bilinear weights. Each cell holds `dim` floats, L2-normalised. Reused across frames.
struct PatchFeatures {
  int rows = 0, cols = 0, dim = 0;
  int image_width = 0, image_height = 0;
  std::vector<float> data;  ///< rows * cols * dim, cell (r, c) at (r * cols + c) * dim

  const float* cell(int r, int c) const { return data.data() + (std::size_t(r) * cols + c) * dim; }
  float* cell(int r, int c) { return data.data() + (std::size_t(r) * cols + c) * dim; }
  bool empty() const { return rows == 0 || cols == 0 || dim == 0; }
};

/// What an image encoder may read (see SegmenterInput for the conventions).
struct EncoderInput {
  const cv::Mat* colour = nullptr;
  const cv::Mat* depth = nullptr;
  const dataset::FrameLabels* labels = nullptr;
  std::size_t frame_index = 0;
};

class ImageEncoder {
 public:
  virtual ~ImageEncoder() = default;
  virtual std::string name() const = 0;
  /// Feature dimension; 0 for the "none" encoder (geometry only, no features).
  virtual int dim() const = 0;
  virtual bool needsGroundTruth() const { return false; }
  /// Encodes one frame into `out`, reusing its buffer.
  virtual void encode(const EncoderInput& in, PatchFeatures& out) = 0;
};

class TextEncoder {
 public:
  virtual ~TextEncoder() = default;
  virtual int dim() const = 0;
  /// L2-normalised embedding of one text (a full prompt such as "a photo of a chair.").
  virtual std::vector<float> embed(const std::string& text) = 0;
};

}  // namespace fa::features
