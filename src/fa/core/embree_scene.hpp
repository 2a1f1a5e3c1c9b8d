#pragma once
// One Embree 3 device and scene holding a single triangle mesh, released together. Shared by
// the simulator's renderer and the mesh pictures.
#include <vector>

#include <Eigen/Core>
#include <embree3/rtcore.h>

namespace fa {

class EmbreeScene {
 public:
  /// Builds the acceleration structure over the triangles (indices into vertices).
  /// Throws std::runtime_error when Embree cannot create a device.
  EmbreeScene(const std::vector<Eigen::Vector3f>& vertices, const std::vector<Eigen::Vector3i>& triangles,
              RTCBuildQuality quality = RTC_BUILD_QUALITY_MEDIUM);
  ~EmbreeScene();
  EmbreeScene(const EmbreeScene&) = delete;
  EmbreeScene& operator=(const EmbreeScene&) = delete;
  RTCScene scene() const { return scene_; }

 private:
  RTCDevice device_ = nullptr;
  RTCScene scene_ = nullptr;
};

}  // namespace fa
