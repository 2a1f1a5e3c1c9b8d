#include "fa/viz/mesh_render.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "fa/core/embree_scene.hpp"
#include "fa/core/image_io.hpp"

namespace fa::viz {

cv::Mat renderMesh(const map::Mesh& mesh, const PinholeCamera& cam, const Transform& T_KC) {
  cv::Mat out(cam.height, cam.width, CV_8UC3, cv::Scalar(60, 60, 60));
  if (mesh.triangles.empty()) return out;
  const EmbreeScene embree(mesh.vertices_K, mesh.triangles);
  const RTCScene scene = embree.scene();
  const Eigen::Matrix3f R = T_KC.linear().cast<float>();
  const Eigen::Vector3f o = T_KC.translation().cast<float>();
  const Eigen::Vector3f key = (R * Eigen::Vector3f(-0.4f, -0.8f, -0.3f)).normalized();  // from above-left of the view
  tbb::parallel_for(tbb::blocked_range<int>(0, cam.height), [&](const tbb::blocked_range<int>& rows) {
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    for (int r = rows.begin(); r < rows.end(); ++r) {
      auto* px = out.ptr<std::uint8_t>(r);
      for (int u = 0; u < cam.width; ++u) {
        const Eigen::Vector3f d = (R * cam.ray(u, r).cast<float>()).normalized();
        RTCRayHit rh{};
        rh.ray.org_x = o.x(), rh.ray.org_y = o.y(), rh.ray.org_z = o.z();
        rh.ray.dir_x = d.x(), rh.ray.dir_y = d.y(), rh.ray.dir_z = d.z();
        rh.ray.tnear = 0.f;
        rh.ray.tfar = std::numeric_limits<float>::infinity();
        rh.ray.mask = 0xFFFFFFFF;
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rtcIntersect1(scene, &ctx, &rh);
        if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) continue;
        const auto& t = mesh.triangles[rh.hit.primID];
        const float b1 = rh.hit.u, b2 = rh.hit.v, b0 = 1 - b1 - b2;
        Eigen::Vector3f c = Eigen::Vector3f::Zero();
        if (!mesh.colours.empty())
          for (int k = 0; k < 3; ++k) {
            const float w = k == 0 ? b0 : (k == 1 ? b1 : b2);
            const auto& col = mesh.colours[std::size_t(t[k])];
            c += w * Eigen::Vector3f(col[0], col[1], col[2]);
          }
        if (c.sum() < 1.f) c = Eigen::Vector3f(200, 200, 200);  // uncoloured mesh: grey
        Eigen::Vector3f n(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
        n.normalize();
        if (n.dot(d) > 0) n = -n;
        const float shade = 0.6f + 0.35f * std::max(0.f, -n.dot(d)) + 0.35f * std::max(0.f, -n.dot(key));
        for (int k = 0; k < 3; ++k) px[3 * u + k] = std::uint8_t(std::clamp(c[2 - k] * shade, 0.f, 255.f));  // BGR
      }
    }
  });
  return out;
}

Transform overviewPose(const map::Mesh& mesh, const PinholeCamera& cam, const Vec3& up_K) {
  Eigen::AlignedBox3d box;
  for (const auto& p : mesh.vertices_K) box.extend(p.cast<double>());
  if (box.isEmpty()) return Transform::Identity();
  const Vec3 up = up_K.normalized();
  const Vec3 centre = box.center();
  const double radius = 0.5 * box.sizes().norm();
  const double hfov = 2 * std::atan(0.5 * cam.width / cam.fx), vfov = 2 * std::atan(0.5 * cam.height / cam.fy);
  const double dist = radius / std::sin(0.5 * std::min(hfov, vfov));
  // Look from 55 degrees above the horizon, along a horizontal direction orthogonal to up.
  Vec3 side = up.unitOrthogonal();
  const double elev = 55 * M_PI / 180;
  const Vec3 eye = centre + dist * (std::cos(elev) * side + std::sin(elev) * up);
  const Vec3 z = (centre - eye).normalized();     // camera forward
  const Vec3 x = z.cross(up).normalized();        // camera right (y down = -up projected)
  const Vec3 y = z.cross(x);
  Mat3 R;
  R.col(0) = x, R.col(1) = y, R.col(2) = z;
  return makeTransform(R, eye);
}

void writeMeshOverviewPng(const map::Mesh& mesh_in, const Vec3& up_K, const std::filesystem::path& file, int width,
                          int height) {
  // Indoors the ceiling hides everything from above: leave out triangles in the top
  // kCeilingCut metres along up when the mesh is room-tall.
  constexpr double kCeilingCut = 0.35, kRoomTall = 2.0;
  const Vec3 up = up_K.normalized();
  double lo = 1e30, hi = -1e30;
  for (const auto& p : mesh_in.vertices_K) lo = std::min(lo, up.dot(p.cast<double>())), hi = std::max(hi, up.dot(p.cast<double>()));
  map::Mesh cut;
  const map::Mesh* mesh_ptr = &mesh_in;
  if (hi - lo > kRoomTall) {
    cut = mesh_in;
    cut.triangles.clear();
    for (const auto& t : mesh_in.triangles) {
      double top = -1e30;
      for (int k = 0; k < 3; ++k) top = std::max(top, up.dot(mesh_in.vertices_K[std::size_t(t[k])].cast<double>()));
      if (top < hi - kCeilingCut) cut.triangles.push_back(t);
    }
    mesh_ptr = &cut;
  }
  const map::Mesh& mesh = *mesh_ptr;
  const double f = 0.5 * width / std::tan(0.5 * 60 * M_PI / 180);  // 60 degree horizontal field of view
  const PinholeCamera cam{width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0};
  writeImage(file, renderMesh(mesh, cam, overviewPose(mesh, cam, up_K)));
}

}  // namespace fa::viz
