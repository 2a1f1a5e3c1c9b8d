#include "fa/features/none_encoder.hpp"

namespace fa::features {

void NoneImageEncoder::encode(const EncoderInput& in, PatchFeatures& out) {
  out.rows = out.cols = out.dim = 0;
  out.data.clear();
  const cv::Mat* image = in.colour ? in.colour : in.depth ? in.depth : in.labels ? &in.labels->instance : nullptr;
  out.image_width = image ? image->cols : 0;
  out.image_height = image ? image->rows : 0;
}

}  // namespace fa::features
