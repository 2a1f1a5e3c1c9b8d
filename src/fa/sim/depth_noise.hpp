#pragma once
// Depth sensor models applied to the renderer's exact depth.
//
// "none": exact depth clipped to [depth_min, depth_max].
// "kinect" (structured light, Nguyen et al. 2012): axial sigma(z) = a + b (z - c)^2;
// "realsense" (active stereo): sigma(z) = z^2 subpixel / (f B).
// Both then quantise disparity d = f B / z (f = sensor_focal, the physical sensor's) to steps of disparity_step px, drop returns at
// grazing incidence (probability rising linearly from 0 at grazing_dropout_deg to 1 at
// 90 degrees), at depth edges (probability edge_dropout where a 4-neighbour jumps by more
// than edge_jump) and at random (random_dropout). Noise is a pure function of
// (seed, pixel), so a frame is reproducible and the loop parallelises.
#include <cstdint>

#include <opencv2/core.hpp>

#include "fa/sim/sim_config.hpp"

namespace fa::sim {

/// Writes the sensor depth for exact depth `truth` (CV_32F metres, 0 = no hit) with
/// incidence cosines `cos_incidence` into `out` (reused when the size matches).
/// Throws std::invalid_argument for an unknown cfg.depth_noise.
void applyDepthNoise(const SimConfig& cfg, const cv::Mat& truth, const cv::Mat& cos_incidence, std::uint64_t seed,
                     cv::Mat& out);

}  // namespace fa::sim
