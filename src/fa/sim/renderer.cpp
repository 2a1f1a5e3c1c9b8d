#include "fa/sim/renderer.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "fa/core/embree_scene.hpp"
#include "fa/sim/texture.hpp"

namespace fa::sim {

struct Renderer::Impl {
  const Scene& scene;
  std::unique_ptr<EmbreeScene> embree;
  RTCScene rtc = nullptr;  // embree's scene
  std::unique_ptr<tbb::task_arena> arena;
  std::vector<Eigen::Vector3f> tri_normal;  // unit geometric normal per triangle
  std::uint8_t srgb[4096];                   // linear [0,1] -> 8-bit sRGB

  explicit Impl(const Scene& s, int threads) : scene(s) {
    if (scene.instances.size() > 65535) throw std::runtime_error("more than 65535 instances: ids do not fit 16 bits");
    embree = std::make_unique<EmbreeScene>(scene.vertices_W, scene.triangles, RTC_BUILD_QUALITY_HIGH);
    rtc = embree->scene();
    tri_normal.resize(scene.triangles.size());
    for (std::size_t i = 0; i < scene.triangles.size(); ++i) {
      const auto& t = scene.triangles[i];
      const Eigen::Vector3f a = scene.vertices_W[t[0]], b = scene.vertices_W[t[1]], c = scene.vertices_W[t[2]];
      Eigen::Vector3f n = (b - a).cross(c - a);
      tri_normal[i] = n.norm() > 0 ? n.normalized() : Eigen::Vector3f::UnitZ();
    }
    arena = std::make_unique<tbb::task_arena>(threads > 0 ? threads : int(tbb::task_arena::automatic));
    for (int i = 0; i < 4096; ++i) {
      const double x = i / 4095.0;
      const double s = x <= 0.0031308 ? 12.92 * x : 1.055 * std::pow(x, 1 / 2.4) - 0.055;
      srgb[i] = static_cast<std::uint8_t>(std::lround(std::clamp(s, 0.0, 1.0) * 255));
    }
  }
};

Renderer::Renderer(const Scene& scene, int threads) : impl_(std::make_unique<Impl>(scene, threads)) {}
Renderer::~Renderer() = default;

RayHit Renderer::castRay(const Vec3& o, const Vec3& dir) const {
  const Vec3 d = dir.normalized();
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh{};
  rh.ray.org_x = float(o.x()), rh.ray.org_y = float(o.y()), rh.ray.org_z = float(o.z());
  rh.ray.dir_x = float(d.x()), rh.ray.dir_y = float(d.y()), rh.ray.dir_z = float(d.z());
  rh.ray.tnear = 0.f;
  rh.ray.tfar = std::numeric_limits<float>::infinity();
  rh.ray.mask = 0xFFFFFFFF;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->rtc, &ctx, &rh);
  RayHit out;
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) {
    out.distance = std::numeric_limits<double>::infinity();
    return out;
  }
  out.distance = rh.ray.tfar;
  out.triangle = rh.hit.primID;
  out.instance = impl_->scene.tri_instance[rh.hit.primID];
  return out;
}

void Renderer::render(const PinholeCamera& cam, const Transform& T_WC, RenderBuffers& out, bool labels,
                      bool colour) const {
  const int W = cam.width, H = cam.height;
  if (colour) out.colour.create(H, W, CV_8UC3);
  if (labels) {
    out.depth.create(H, W, CV_32FC1);
    out.cos_incidence.create(H, W, CV_32FC1);
    out.instance.create(H, W, CV_16UC1);
    out.cls.create(H, W, CV_16UC1);
    out.part.create(H, W, CV_16UC1);
    out.room.create(H, W, CV_16UC1);
  }
  const Scene& scene = impl_->scene;
  const Eigen::Matrix3f R = T_WC.linear().cast<float>();
  const Eigen::Vector3f o = T_WC.translation().cast<float>();
  const Eigen::Vector3f light = Eigen::Vector3f(0.35f, 0.25f, 1.0f).normalized();
  constexpr float kAmbient = 0.42f, kSun = 0.38f, kHead = 0.28f;
  constexpr int kPacket = 8;

  impl_->arena->execute([&] {
    tbb::parallel_for(tbb::blocked_range<int>(0, H, 4), [&](const tbb::blocked_range<int>& rows) {
      RTCIntersectContext ctx;
      rtcInitIntersectContext(&ctx);
      ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
      alignas(32) RTCRayHit8 rh;
      alignas(32) int valid[kPacket];
      for (int v = rows.begin(); v < rows.end(); ++v) {
        for (int u0 = 0; u0 < W; u0 += kPacket) {
          for (int k = 0; k < kPacket; ++k) {
            const int u = u0 + k;
            valid[k] = u < W ? -1 : 0;
            // Direction with camera z = 1, so that tfar is the depth along the optical axis.
            const Eigen::Vector3f d = R * Eigen::Vector3f(float((u - cam.cx) / cam.fx), float((v - cam.cy) / cam.fy), 1.f);
            rh.ray.org_x[k] = o.x(), rh.ray.org_y[k] = o.y(), rh.ray.org_z[k] = o.z();
            rh.ray.dir_x[k] = d.x(), rh.ray.dir_y[k] = d.y(), rh.ray.dir_z[k] = d.z();
            rh.ray.tnear[k] = 0.f;
            rh.ray.tfar[k] = std::numeric_limits<float>::infinity();
            rh.ray.mask[k] = 0xFFFFFFFF;
            rh.ray.flags[k] = 0;
            rh.ray.time[k] = 0.f;
            rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
          }
          rtcIntersect8(valid, impl_->rtc, &ctx, &rh);
          for (int k = 0; k < kPacket && u0 + k < W; ++k) {
            const int u = u0 + k;
            const bool hit = rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
            const unsigned prim = rh.hit.primID[k];
            const Eigen::Vector3f d(rh.ray.dir_x[k], rh.ray.dir_y[k], rh.ray.dir_z[k]);
            const float inv_len = 1.f / d.norm();
            Eigen::Vector3f n = hit ? impl_->tri_normal[prim] : Eigen::Vector3f::UnitZ();
            float cosi = -n.dot(d) * inv_len;
            if (cosi < 0) {
              n = -n;
              cosi = -cosi;
            }
            if (labels) {
              const std::uint32_t inst = hit ? scene.tri_instance[prim] : 0;
              out.depth.at<float>(v, u) = hit ? rh.ray.tfar[k] : 0.f;
              out.cos_incidence.at<float>(v, u) = hit ? cosi : 0.f;
              out.instance.at<std::uint16_t>(v, u) = static_cast<std::uint16_t>(inst);
              out.cls.at<std::uint16_t>(v, u) = scene.instances[inst].class_id;
              out.part.at<std::uint16_t>(v, u) = hit ? scene.tri_part[prim] : 0;
              out.room.at<std::uint16_t>(v, u) = scene.instances[inst].room_id;
            }
            if (colour) {
              Eigen::Vector3f c(0.f, 0.f, 0.f);
              if (hit) {
                const Eigen::Vector3f p = o + d * rh.ray.tfar[k];
                const Material& m = scene.materials[scene.tri_material[prim]];
                const float shade = kAmbient + kSun * std::max(0.f, n.dot(light)) + kHead * cosi;
                c = albedo(m, p, n) * shade;
              }
              auto* px = out.colour.ptr<std::uint8_t>(v) + 3 * u;
              for (int ch = 0; ch < 3; ++ch) {
                const int i = std::clamp(int(c[2 - ch] * 4095.f + 0.5f), 0, 4095);  // BGR order
                px[ch] = impl_->srgb[i];
              }
            }
          }
        }
      }
    });
  });
}

}  // namespace fa::sim
