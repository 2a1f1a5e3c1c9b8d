#pragma once
// Min / max depth mipmap of one depth image, built once per frame into reused buffers, for
// volume carving: the depth range under any pixel rectangle in O(1) cells.
#include <vector>

#include <opencv2/core.hpp>

namespace fa::map {

class DepthPyramid {
 public:
  struct Range {
    float min = 0, max = 0;  ///< over valid pixels
    bool any_invalid = false;
    bool any_valid = false;
  };
  /// Builds the levels from `depth` (CV_32FC1 metres); values outside [near, far] count as
  /// invalid. Level 0 is the image itself (kept by pointer: it must outlive the queries);
  /// level k cells cover 2^k x 2^k pixels.
  void build(const cv::Mat& depth, float near, float far);
  /// Range over the pixel rectangle [u0, u1] x [v0, v1] (inclusive, clamped to the image),
  /// conservative: it may include up to one cell of neighbouring pixels per side.
  Range query(int u0, int v0, int u1, int v1) const;
  int width() const { return width_; }
  int height() const { return height_; }

 private:
  struct Level {
    int w = 0, h = 0;
    std::vector<float> min, max;
    std::vector<std::uint8_t> flags;  ///< bit 0: some valid, bit 1: some invalid
  };
  std::vector<Level> levels_;  ///< levels_[0] stays empty: level 0 is the image itself
  const cv::Mat* depth0_ = nullptr;
  float near_ = 0, far_ = 0;
  int width_ = 0, height_ = 0;
};

}  // namespace fa::map
