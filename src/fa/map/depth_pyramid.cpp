#include "fa/map/depth_pyramid.hpp"

#include <algorithm>
#include <limits>

namespace fa::map {

void DepthPyramid::build(const cv::Mat& depth, float near, float far) {
  width_ = depth.cols;
  height_ = depth.rows;
  int n_levels = 1;
  while ((std::max(width_, height_) >> (n_levels - 1)) > 1) ++n_levels;
  levels_.resize(std::size_t(n_levels));
  constexpr float inf = std::numeric_limits<float>::infinity();
  for (int l = 1; l < n_levels; ++l) {
    Level& L = levels_[std::size_t(l)];
    L.w = std::max(1, (width_ + (1 << l) - 1) >> l);
    L.h = std::max(1, (height_ + (1 << l) - 1) >> l);
    const std::size_t n = std::size_t(L.w) * std::size_t(L.h);
    L.min.resize(n);  // resize keeps capacity: no allocation once the size is known
    L.max.resize(n);
    L.flags.resize(n);
  }
  // Level 0 is the image itself (read in place by query()); level 1 is built from it directly
  // and every further level from the one below, so the full-resolution image is never copied.
  depth0_ = &depth;
  near_ = near;
  far_ = far;
  if (n_levels > 1) {
    Level& L = levels_[1];
    for (int y = 0; y < L.h; ++y) {
      const float* r0 = depth.ptr<float>(2 * y);
      const float* r1 = 2 * y + 1 < height_ ? depth.ptr<float>(2 * y + 1) : nullptr;
      for (int x = 0; x < L.w; ++x) {
        float mn = inf, mx = -inf;
        std::uint8_t f = 0;
        auto take = [&](float d) {
          if (d >= near && d <= far) {
            mn = std::min(mn, d), mx = std::max(mx, d);
            f |= 1;
          } else {
            f |= 2;
          }
        };
        take(r0[2 * x]);
        if (2 * x + 1 < width_) take(r0[2 * x + 1]);
        if (r1) {
          take(r1[2 * x]);
          if (2 * x + 1 < width_) take(r1[2 * x + 1]);
        }
        const std::size_t i = std::size_t(y) * std::size_t(L.w) + std::size_t(x);
        L.min[i] = mn;
        L.max[i] = mx;
        L.flags[i] = f;
      }
    }
  }
  for (int l = 2; l < n_levels; ++l) {
    const Level& P = levels_[std::size_t(l - 1)];
    Level& L = levels_[std::size_t(l)];
    for (int y = 0; y < L.h; ++y)
      for (int x = 0; x < L.w; ++x) {
        float mn = inf, mx = -inf;
        std::uint8_t f = 0;
        for (int dy = 0; dy < 2; ++dy)
          for (int dx = 0; dx < 2; ++dx) {
            const int px = 2 * x + dx, py = 2 * y + dy;
            if (px >= P.w || py >= P.h) continue;
            const std::size_t j = std::size_t(py) * std::size_t(P.w) + std::size_t(px);
            mn = std::min(mn, P.min[j]);
            mx = std::max(mx, P.max[j]);
            f |= P.flags[j];
          }
        const std::size_t i = std::size_t(y) * std::size_t(L.w) + std::size_t(x);
        L.min[i] = mn;
        L.max[i] = mx;
        L.flags[i] = f;
      }
  }
}

DepthPyramid::Range DepthPyramid::query(int u0, int v0, int u1, int v1) const {
  u0 = std::clamp(u0, 0, width_ - 1), u1 = std::clamp(u1, 0, width_ - 1);
  v0 = std::clamp(v0, 0, height_ - 1), v1 = std::clamp(v1, 0, height_ - 1);
  const int extent = std::max(u1 - u0, v1 - v0) + 1;
  int l = 0;
  while ((1 << (l + 1)) <= extent && l + 1 < int(levels_.size())) ++l;  // at most 2 x 2 cells per axis
  Range r;
  r.min = std::numeric_limits<float>::infinity();
  r.max = -std::numeric_limits<float>::infinity();
  std::uint8_t f = 0;
  if (l == 0) {  // at most 2 x 2 pixels: read the image
    for (int y = v0; y <= v1; ++y)
      for (int x = u0; x <= u1; ++x) {
        const float d = depth0_->ptr<float>(y)[x];
        if (d >= near_ && d <= far_) {
          r.min = std::min(r.min, d), r.max = std::max(r.max, d);
          f |= 1;
        } else {
          f |= 2;
        }
      }
  } else {
    const Level& L = levels_[std::size_t(l)];
    for (int y = v0 >> l; y <= (v1 >> l); ++y)
      for (int x = u0 >> l; x <= (u1 >> l); ++x) {
        const std::size_t i = std::size_t(y) * std::size_t(L.w) + std::size_t(x);
        r.min = std::min(r.min, L.min[i]);
        r.max = std::max(r.max, L.max[i]);
        f |= L.flags[i];
      }
  }
  r.any_valid = f & 1;
  r.any_invalid = f & 2;
  return r;
}

}  // namespace fa::map
