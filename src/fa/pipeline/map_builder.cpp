#include "fa/pipeline/map_builder.hpp"

#include <algorithm>

#include <chrono>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/map/mesher.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::pipeline {

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts) {
  MapBuildResult r{map::OccupancyMap(cfg)};
  const std::size_t every = std::max<std::size_t>(1, opts.every);
  std::size_t total = (ds.size() + every - 1) / every;
  if (opts.max_frames) total = std::min(total, opts.max_frames);
  Progress bar("map", total);
  RgbdFrame frame;
  cv::Mat ids;
  Vec3 down_sum = Vec3::Zero();
  const bool use_ids = opts.instance_segments && ds.hasInstances();
  for (std::size_t k = 0; k < total; ++k) {
    const std::size_t i = k * every;
    ds.load(i, frame);
    if (!frame.T_WC) {
      ++r.skipped_no_pose;
      continue;
    }
    if (use_ids) ids = ds.loadInstances(i);
    r.stats.push_back(r.map.integrate(map::IntegrationInput::registered(
        frame.depth, opts.colour ? &frame.colour : nullptr, use_ids ? &ids : nullptr, ds.camera(), *frame.T_WC)));
    r.last_T_KC = *frame.T_WC;
    down_sum += frame.T_WC->linear().col(1);  // camera y points down in OpenCV axes
    ++r.frames;
    if (opts.progress) bar.update(k + 1);
  }
  if (opts.progress) bar.finish();
  if (down_sum.norm() > 0) r.up_K = -down_sum.normalized();
  return r;
}

}  // namespace fa::pipeline

namespace fa::pipeline {

MapOutputs writeMapOutputs(const MapBuildResult& r, const dataset::Dataset& ds, const std::filesystem::path& out) {
  std::filesystem::create_directories(out);
  const auto& cfg = r.map.config();
  r.map.save(out / "map.famap");
  const auto mesh = map::extractMesh(r.map);
  map::writeMeshPly(mesh, out / "mesh.ply");
  viz::writeMeshOverviewPng(mesh, r.up_K, out / "mesh.png");
  MapOutputs o;
  o.mesh_vertices = mesh.vertices_K.size();
  o.mesh_triangles = mesh.triangles.size();
  std::vector<double> total;
  for (const auto& st : r.stats) total.push_back(st.total_ms);
  o.integrate_ms_median = median(total);
  if (r.frames) {
    map::RenderOutput view;
    const auto t0 = std::chrono::steady_clock::now();
    r.map.render(ds.camera(), r.last_T_KC, view);
    o.render_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    cv::Mat d8, dcol, both;
    view.depth.convertTo(d8, CV_8U, 255.0 / cfg.far_plane);
    cv::applyColorMap(d8, dcol, cv::COLORMAP_TURBO);
    dcol.setTo(cv::Scalar(0, 0, 0), view.depth == 0);
    cv::hconcat(view.colour, dcol, both);
    writeImage(out / "render.png", both);
  }
  nlohmann::json j;
  j["dataset"] = ds.root().string();
  j["format"] = ds.format();
  j["frames_integrated"] = r.frames;
  j["frames_without_pose"] = r.skipped_no_pose;
  j["width"] = ds.camera().width;
  j["height"] = ds.camera().height;
  j["voxel_size_m"] = cfg.voxel_size;
  j["far_plane_m"] = cfg.far_plane;
  j["threads"] = cfg.threads;
  j["integrate_ms_median"] = o.integrate_ms_median;
  j["render_ms"] = o.render_ms;
  j["blocks"] = r.map.blockCount();
  j["nodes"] = r.map.nodeCount();
  j["map_bytes"] = r.map.memoryBytes();
  j["mesh_vertices"] = o.mesh_vertices;
  j["mesh_triangles"] = o.mesh_triangles;
  j["up_K"] = {r.up_K.x(), r.up_K.y(), r.up_K.z()};
  writeFileAtomic(out / "map.json", j.dump(2) + "\n");
  return o;
}

}  // namespace fa::pipeline
