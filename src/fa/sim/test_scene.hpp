#pragma once
// Tests' small synthetic scenes: the demo building rendered at low resolution for a few
// frames (fast enough to generate inside a unit test).
#include "fa/sim/sim_config.hpp"

namespace fa::sim::test {

inline SimConfig smallScene(int width, int height, int frames, double gt_points_per_m2 = 5) {
  SimConfig cfg;
  cfg.width = width;
  cfg.height = height;
  cfg.frames = frames;
  cfg.gt_points_per_m2 = gt_points_per_m2;
  return cfg;
}

}  // namespace fa::sim::test
