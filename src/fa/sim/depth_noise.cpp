#include "fa/sim/depth_noise.hpp"

#include <cmath>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace fa::sim {
namespace {

inline std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}
inline double uniform01(std::uint64_t h) { return (h >> 11) * (1.0 / 9007199254740992.0); }

// Standard-normal quantiles at (i + 0.5) / 4096: a table lookup replaces Box-Muller's
// log/sqrt/cos per pixel (the tails are cut at about 3.6 sigma, enough for sensor noise).
struct NormalTable {
  float q[4096];
  NormalTable() {
    for (int i = 0; i < 4096; ++i) {
      // Invert the CDF by bisection on erf (runs once).
      const double p = (i + 0.5) / 4096;
      double lo = -10, hi = 10;
      for (int it = 0; it < 80; ++it) {
        const double mid = 0.5 * (lo + hi);
        (0.5 * std::erfc(-mid / std::sqrt(2.0)) < p ? lo : hi) = mid;
      }
      q[i] = float(0.5 * (lo + hi));
    }
  }
};
const NormalTable& normals() {
  static const NormalTable t;
  return t;
}

}  // namespace

void applyDepthNoise(const SimConfig& cfg, const cv::Mat& truth, const cv::Mat& cos_incidence, std::uint64_t seed,
                     cv::Mat& out) {
  enum { None, Kinect, RealSense } model;
  if (cfg.depth_noise == "none") model = None;
  else if (cfg.depth_noise == "kinect") model = Kinect;
  else if (cfg.depth_noise == "realsense") model = RealSense;
  else throw std::invalid_argument("sim.depth_noise: unknown model '" + cfg.depth_noise + "' (none, kinect, realsense)");
  out.create(truth.size(), CV_32FC1);
  const int W = truth.cols, H = truth.rows;
  // Disparity of the physical sensor (its own focal length), whatever the rendered resolution.
  const double fB = cfg.sensor_focal * (model == RealSense ? cfg.realsense_baseline : cfg.kinect_baseline);
  const double cos_start = std::cos(cfg.grazing_dropout_deg * M_PI / 180);
  const NormalTable& gauss = normals();
  tbb::parallel_for(tbb::blocked_range<int>(0, H, 8), [&](const tbb::blocked_range<int>& rows) {
    for (int v = rows.begin(); v < rows.end(); ++v) {
      const float* z_row = truth.ptr<float>(v);
      const float* c_row = cos_incidence.ptr<float>(v);
      float* o_row = out.ptr<float>(v);
      for (int u = 0; u < W; ++u) {
        double z = z_row[u];
        if (z < cfg.depth_min || z > cfg.depth_max) {
          o_row[u] = 0.f;
          continue;
        }
        if (model == None) {
          o_row[u] = float(z);
          continue;
        }
        std::uint64_t h = splitmix(seed ^ (std::uint64_t(v) * W + u) * 0x632BE59BD9B4E019ULL);
        // Dropouts.
        const double c = c_row[u];
        if (c < cos_start) {
          const double angle = std::acos(std::clamp(c, 0.0, 1.0));
          const double p = (angle - std::acos(cos_start)) / (M_PI / 2 - std::acos(cos_start));
          if (uniform01(h) < p) {
            o_row[u] = 0.f;
            continue;
          }
        }
        h = splitmix(h);
        bool edge = false;
        auto jump = [&](float zn) {
          if (zn <= 0 || std::abs(zn - z) > cfg.edge_jump) edge = true;
        };
        if (u > 0) jump(z_row[u - 1]);
        if (u + 1 < W) jump(z_row[u + 1]);
        if (v > 0) jump(truth.ptr<float>(v - 1)[u]);
        if (v + 1 < H) jump(truth.ptr<float>(v + 1)[u]);
        if (edge && uniform01(h) < cfg.edge_dropout) {
          o_row[u] = 0.f;
          continue;
        }
        h = splitmix(h);
        if (uniform01(h) < cfg.random_dropout) {
          o_row[u] = 0.f;
          continue;
        }
        // Axial noise.
        const double sigma = model == Kinect ? cfg.kinect_sigma_a + cfg.kinect_sigma_b * (z - cfg.kinect_sigma_c) * (z - cfg.kinect_sigma_c)
                                             : z * z * cfg.realsense_subpixel / fB;
        z += sigma * gauss.q[(h >> 40) & 4095];
        // Disparity quantisation.
        if (cfg.disparity_step > 0 && z > 0) {
          const double d = std::round(fB / z / cfg.disparity_step) * cfg.disparity_step;
          z = d > 0 ? fB / d : 0.0;
        }
        o_row[u] = (z >= cfg.depth_min && z <= cfg.depth_max) ? float(z) : 0.f;
      }
    }
  });
}

}  // namespace fa::sim
