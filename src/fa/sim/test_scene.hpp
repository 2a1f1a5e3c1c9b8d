#pragma once
// Tests' small synthetic scenes: the demo building rendered at low resolution for a few
// frames (fast enough to generate inside a unit test).
#include <memory>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/sim_config.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace fa::sim::test {

inline SimConfig smallScene(int width, int height, int frames, double gt_points_per_m2 = 5) {
  SimConfig cfg;
  cfg.width = width;
  cfg.height = height;
  cfg.frames = frames;
  cfg.gt_points_per_m2 = gt_points_per_m2;
  return cfg;
}

/// The demo building rendered on the fly along its trajectory (exact depth), w x h.
struct SimSequence {
  SimConfig cfg;
  Scene scene;
  std::unique_ptr<Trajectory> traj;
  std::unique_ptr<Renderer> renderer;
  PinholeCamera cam;
  explicit SimSequence(int w = 160, int h = 120) {
    cfg.width = w;
    cfg.height = h;
    scene = generateBuilding(cfg);
    traj = std::make_unique<Trajectory>(scene.path_xy, cfg);
    renderer = std::make_unique<Renderer>(scene, 1);
    cam = simCamera(cfg);
  }
  /// Frame at time t: exact depth (clipped like a sensor), instance ids as segments.
  void frame(double t, cv::Mat& depth, cv::Mat& colour, cv::Mat& ids, Transform& T_WC) const {
    RenderBuffers buf;
    T_WC = traj->T_WC(t);
    renderer->render(cam, T_WC, buf);
    depth = buf.depth.clone();
    colour = buf.colour.clone();
    buf.instance.convertTo(ids, CV_32S);
  }
};

}  // namespace fa::sim::test
