#pragma once
// Embree 3 ray-casting renderer of a Scene: colour (procedural textures, Lambertian
// shading), true depth, incidence angle, and per-pixel instance / class / part / room ids.
//
// Thread safety: render() and castRay() are const and may run concurrently; each call
// parallelises over image rows with TBB (limited by the `threads` given at construction).
#include <memory>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/sim/scene.hpp"

namespace fa::sim {

struct RenderBuffers {
  cv::Mat colour;         ///< CV_8UC3, BGR, sRGB-encoded
  cv::Mat depth;          ///< CV_32FC1, metres along the optical axis, 0 = nothing hit
  cv::Mat cos_incidence;  ///< CV_32FC1, |cos| of the angle between ray and surface normal
  cv::Mat instance;       ///< CV_16UC1, instance id (0 = none)
  cv::Mat cls;            ///< CV_16UC1, class id
  cv::Mat part;           ///< CV_16UC1, part id
  cv::Mat room;           ///< CV_16UC1, room id
};

struct RayHit {
  double distance = 0;  ///< along the unit direction, m; infinity when nothing is hit
  std::uint32_t instance = 0;
  std::uint32_t triangle = 0;
};

class Renderer {
 public:
  /// Builds the acceleration structure (the scene must outlive the renderer).
  Renderer(const Scene& scene, int threads = 0);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// Renders the view of camera `cam` at pose T_WC. Buffers are (re)allocated only when
  /// their size changes. With labels = false only colour is written (stereo right image);
  /// with colour = false only depth, incidence and labels.
  void render(const PinholeCamera& cam, const Transform& T_WC, RenderBuffers& out, bool labels = true,
              bool colour = true) const;

  /// First hit along a ray from origin_W in direction dir_W (normalised inside).
  RayHit castRay(const Vec3& origin_W, const Vec3& dir_W) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fa::sim
