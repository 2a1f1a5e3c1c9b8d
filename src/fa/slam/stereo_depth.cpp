#include "fa/slam/stereo_depth.hpp"

#include <stdexcept>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

namespace fa::slam {

void StereoDepthConfig::validate() const {
  if (num_disparities < 16 || num_disparities % 16 != 0)
    throw std::invalid_argument("stereo.num_disparities must be a positive multiple of 16");
  if (block_size < 1 || block_size % 2 == 0) throw std::invalid_argument("stereo.block_size must be odd and positive");
  if (uniqueness < 0 || uniqueness > 100) throw std::invalid_argument("stereo.uniqueness must be in [0, 100]");
  if (speckle_window < 0 || speckle_range < 0) throw std::invalid_argument("stereo.speckle_* must not be negative");
}

StereoDepth::StereoDepth(const StereoDepthConfig& cfg, const PinholeCamera& cam, double baseline_m)
    : cfg_(cfg), cam_(cam), baseline_(baseline_m) {
  cfg_.validate();
  if (!(baseline_m > 0)) throw std::invalid_argument("StereoDepth: the stereo baseline must be positive");
  const int channels = 1, area = cfg_.block_size * cfg_.block_size * channels;
  // The smoothness penalties OpenCV's documentation suggests: 8 and 32 times the window area.
  sgbm_ = cv::StereoSGBM::create(0, cfg_.num_disparities, cfg_.block_size, 8 * area, 32 * area, cfg_.max_lr_diff, 0,
                                 cfg_.uniqueness, cfg_.speckle_window, cfg_.speckle_range, cv::StereoSGBM::MODE_SGBM);
}

void StereoDepth::compute(const cv::Mat& left, const cv::Mat& right, cv::Mat& depth) {
  if (left.type() != CV_8UC3 || right.type() != CV_8UC3 || left.size() != right.size() || left.cols != cam_.width ||
      left.rows != cam_.height)
    throw std::invalid_argument(fmt::format("StereoDepth: needs two CV_8UC3 images of the camera's size {}x{}", cam_.width,
                                            cam_.height));
  cv::cvtColor(left, grey_l_, cv::COLOR_BGR2GRAY);
  cv::cvtColor(right, grey_r_, cv::COLOR_BGR2GRAY);
  sgbm_->compute(grey_l_, grey_r_, disparity_);  // CV_16S, 4 fractional bits
  depth.create(disparity_.size(), CV_32FC1);
  const float fb = float(cam_.fx * baseline_ * 16.0);
  for (int v = 0; v < disparity_.rows; ++v) {
    const auto* d = disparity_.ptr<std::int16_t>(v);
    float* z = depth.ptr<float>(v);
    for (int u = 0; u < disparity_.cols; ++u) z[u] = d[u] > 0 ? fb / float(d[u]) : 0.f;
  }
}

}  // namespace fa::slam
