#pragma once
// The "none" image encoder: no features at all, the geometry-only fallback (the robot
// integrated depth without features when the networks were too slow, system.md).
#include "fa/features/encoder.hpp"

namespace fa::features {

/// dim() = 0; encode() leaves `out` empty (rows = cols = dim = 0, no data) and records the
/// image size when the input has an image. Thread-safe (stateless).
class NoneImageEncoder final : public ImageEncoder {
 public:
  std::string name() const override { return "none"; }
  int dim() const override { return 0; }
  void encode(const EncoderInput& in, PatchFeatures& out) override;
};

}  // namespace fa::features
