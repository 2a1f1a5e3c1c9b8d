#pragma once
// Pictures of meshes for people: an Embree ray caster with vertex colours and simple
// lighting, and a default oblique viewpoint that frames the whole mesh.
#include <filesystem>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/map/mesher.hpp"

namespace fa::viz {

/// Renders the mesh (frame K) seen from camera pose T_KC: vertex colours interpolated over
/// each triangle, shaded by a head light and a fixed key light. CV_8UC3 BGR, background grey.
cv::Mat renderMesh(const map::Mesh& mesh, const PinholeCamera& cam, const Transform& T_KC);

/// A camera pose looking down at the mesh's bounding box from above and to the side, at a
/// distance that fits the box into a camera with the given field of view. `up_K` is the
/// world's up direction in frame K (z up for the simulator; -y for Replica's OpenCV-like
/// world).
Transform overviewPose(const map::Mesh& mesh, const PinholeCamera& cam, const Vec3& up_K);

/// renderMesh from overviewPose, written as PNG (atomically). For room-tall meshes the top
/// 35 cm along up (the ceiling) is left out of the picture, so rooms are seen from above.
void writeMeshOverviewPng(const map::Mesh& mesh, const Vec3& up_K, const std::filesystem::path& file, int width = 1024,
                          int height = 768);

}  // namespace fa::viz
