// fa map DATASET --out DIR: one occupancy map from the dataset's poses, saved with its mesh.
// fa mesh MAP --out FILE.ply: re-exports the mesh of a saved map.
#include <chrono>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/map/mesher.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::app {
namespace {

struct MapOptions {
  ConfigOptions cfg;
  std::string dataset, out, format, poses = "gt";
  std::size_t frames = 0, every = 1;
  bool no_segments = false;
};

struct MeshOptions {
  std::string map, out, png;
};

void runMap(Settings& s, const MapOptions& o) {
  const std::string format = o.format.empty() ? dataset::detectFormat(o.dataset) : o.format;
  resolveConfig(s, o.cfg, format);
  if (!o.format.empty()) s.dataset.format = o.format;
  if (o.poses != "gt") throw InputError("--poses " + o.poses, "only ground-truth poses (gt) are supported so far");
  const auto ds = dataset::openDataset(o.dataset, s.dataset);
  pipeline::MapBuildOptions opts;
  opts.max_frames = o.frames;
  opts.every = o.every;
  opts.instance_segments = !o.no_segments;
  auto r = pipeline::buildMap(*ds, s.map, opts);
  const std::filesystem::path out(o.out);
  std::filesystem::create_directories(out);
  r.map.save(out / "map.famap");
  const auto mesh = map::extractMesh(r.map);
  map::writeMeshPly(mesh, out / "mesh.ply");
  viz::writeMeshOverviewPng(mesh, r.up_K, out / "mesh.png");
  // The map ray-cast from the last integrated pose: colour | depth, next to the JSON.
  double render_ms = 0;
  if (auto last = ds->pose(std::min(ds->size(), o.frames ? o.frames * o.every : ds->size()) - 1)) {
    map::RenderOutput view;
    const auto t0 = std::chrono::steady_clock::now();
    r.map.render(ds->camera(), *last, view);
    render_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    cv::Mat d8, dcol, both;
    view.depth.convertTo(d8, CV_8U, 255.0 / s.map.far_plane);
    cv::applyColorMap(d8, dcol, cv::COLORMAP_TURBO);
    dcol.setTo(cv::Scalar(0, 0, 0), view.depth == 0);
    cv::hconcat(view.colour, dcol, both);
    writeImage(out / "render.png", both);
  }
  std::vector<double> total, update;
  for (const auto& st : r.stats) total.push_back(st.total_ms), update.push_back(st.update_ms);
  nlohmann::json j;
  j["dataset"] = o.dataset;
  j["format"] = ds->format();
  j["frames_integrated"] = r.frames;
  j["frames_without_pose"] = r.skipped_no_pose;
  j["width"] = ds->camera().width;
  j["height"] = ds->camera().height;
  j["voxel_size_m"] = s.map.voxel_size;
  j["far_plane_m"] = s.map.far_plane;
  j["threads"] = s.map.threads;
  j["integrate_ms_median"] = pipeline::median(total);
  j["blocks"] = r.map.blockCount();
  j["nodes"] = r.map.nodeCount();
  j["map_bytes"] = r.map.memoryBytes();
  j["render_ms"] = render_ms;
  j["mesh_vertices"] = mesh.vertices_K.size();
  j["mesh_triangles"] = mesh.triangles.size();
  j["up_K"] = {r.up_K.x(), r.up_K.y(), r.up_K.z()};
  writeFileAtomic(out / "map.json", j.dump(2) + "\n");
  std::printf("%s", fmt::format("mapped {} frames of {} ({}x{}), voxel {} m, range {} m, {} thread(s)\n"
                                "  integration median {:.1f} ms per frame; {} blocks, {:.2f} MiB\n"
                                "  mesh {} vertices, {} triangles; ray-cast view {:.1f} ms\n"
                                "  wrote {}/map.famap, mesh.ply, mesh.png, render.png, map.json\n",
                                r.frames, o.dataset, ds->camera().width, ds->camera().height, s.map.voxel_size,
                                s.map.far_plane, s.map.threads, pipeline::median(total), r.map.blockCount(),
                                r.map.memoryBytes() / 1048576.0, mesh.vertices_K.size(), mesh.triangles.size(), render_ms, o.out)
                        .c_str());
}

}  // namespace

void registerMap(CLI::App& app, Settings& s) {
  auto o = std::make_shared<MapOptions>();
  auto* cmd = app.add_subcommand("map", "build an occupancy map from a dataset and its poses; writes map, mesh and picture");
  cmd->add_option("dataset", o->dataset, "dataset folder")->required();
  cmd->add_option("--out", o->out, "output folder")->required();
  cmd->add_option("--format", o->format, "force the dataset format");
  cmd->add_option("--poses", o->poses, "pose source: gt (the dataset's ground truth)")->capture_default_str();
  cmd->add_option("--frames", o->frames, "at most this many frames (0 = all)");
  cmd->add_option("--every", o->every, "use every n-th frame")->capture_default_str();
  cmd->add_flag("--no-segments", o->no_segments, "do not integrate the dataset's instance ids as segment ids");
  addConfigOptions(cmd, o->cfg);
  cmd->callback([&s, o] { runMap(s, *o); });

  auto m = std::make_shared<MeshOptions>();
  auto* mesh = app.add_subcommand("mesh", "re-export the mesh of a saved map (PLY, optionally a PNG picture)");
  mesh->add_option("map", m->map, "map file written by fa map (map.famap)")->required();
  mesh->add_option("--out", m->out, "output PLY file")->required();
  mesh->add_option("--png", m->png, "also write a picture of the mesh");
  mesh->callback([m] {
    const auto map = map::OccupancyMap::load(m->map);
    const auto mesh = map::extractMesh(map);
    map::writeMeshPly(mesh, m->out);
    if (!m->png.empty()) viz::writeMeshOverviewPng(mesh, Vec3::UnitZ(), m->png);
    std::printf("wrote %s: %zu vertices, %zu triangles\n", m->out.c_str(), mesh.vertices_K.size(), mesh.triangles.size());
  });
}

}  // namespace fa::app
