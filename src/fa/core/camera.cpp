#include "fa/core/camera.hpp"

#include <fmt/format.h>

namespace fa {

std::string PinholeCamera::toString() const {
  return fmt::format("{}x{} fx={:.3f} fy={:.3f} cx={:.3f} cy={:.3f}", width, height, fx, fy, cx, cy);
}

}  // namespace fa
