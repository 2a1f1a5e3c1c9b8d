#pragma once
// Depth from a rectified stereo pair, the SLAM's stereo input (issue 6): OpenCV's semi-global
// block matching (cv::StereoSGBM, Hirschmueller 2008) on the grey images, then
// depth = fx * baseline / disparity. The right camera sits at +baseline along the left
// camera's x axis (fa sim's convention), both with the same intrinsics. Pixels without a
// reliable disparity (occluded, textureless, failing the uniqueness or left-right checks)
// get depth 0, which the frontend skips.
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"

namespace fa::slam {

struct StereoDepthConfig {
  int num_disparities = 96;  ///< px, disparity search range (a multiple of 16)
  int block_size = 5;        ///< px, odd matching window
  int uniqueness = 10;       ///< percent margin of the best match over the second best
  int speckle_window = 100;  ///< px, largest blob of disparity speckle removed (0 = off)
  int speckle_range = 2;     ///< px, disparity variation inside a speckle blob
  int max_lr_diff = 1;       ///< px, left-right consistency tolerance (-1 = off)

  template <class V>
  void visit(V&& v) {
    v("num_disparities", num_disparities, "px", "stereo disparity search range (multiple of 16)");
    v("block_size", block_size, "px", "stereo matching window (odd)");
    v("uniqueness", uniqueness, "%", "stereo uniqueness margin");
    v("speckle_window", speckle_window, "px", "stereo speckle filter window (0 = off)");
    v("speckle_range", speckle_range, "px", "stereo speckle disparity range");
    v("max_lr_diff", max_lr_diff, "px", "stereo left-right check tolerance (-1 = off)");
  }
  void validate() const;
};

class StereoDepth {
 public:
  StereoDepth(const StereoDepthConfig& cfg, const PinholeCamera& cam, double baseline_m);
  /// left, right CV_8UC3 (BGR) of the camera's size; depth becomes CV_32FC1 metres (0 = none).
  void compute(const cv::Mat& left, const cv::Mat& right, cv::Mat& depth);

 private:
  StereoDepthConfig cfg_;
  PinholeCamera cam_;
  double baseline_;
  cv::Ptr<cv::StereoSGBM> sgbm_;
  cv::Mat grey_l_, grey_r_, disparity_;  // kept between frames
};

}  // namespace fa::slam
