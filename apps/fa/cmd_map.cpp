// fa map DATASET --out DIR: one occupancy map from the dataset's poses, saved with its mesh.
// fa mesh MAP --out FILE.ply: re-exports the mesh of a saved map.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>


#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/core/progress.hpp"
#include "fa/eval/trajectory_eval.hpp"
#include "fa/slam/rgbd_slam.hpp"
#include "fa/map/mesher.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::app {
namespace {

struct MapOptions {
  ConfigOptions cfg;
  std::string dataset, out, format, poses = "gt";
  std::size_t frames = 0, every = 1;
  std::string segmenter, encoder, models;
  bool no_segments = false, no_fusion = false, no_overseg = false, dense = false;
  int dense_stride = 4;
};

struct MeshOptions {
  std::string map, out, png;
};

/// Poses from the RGB-D SLAM (odometry, keyframe pose graph, loop closure), run over the
/// frames first: each frame gets its pose in the final, optimised trajectory. Frames where
/// tracking was lost get none (they are left out of the map and counted as frames without a
/// pose).
std::vector<std::optional<Transform>> slamPoses(const dataset::Dataset& ds, Settings& s, std::size_t max_frames,
                                                std::size_t every, bool quiet) {
  if (s.slam.input != "rgbd")
    throw InputError(ds.root(), "fa map --poses slam uses the dataset's depth: slam.input=" + s.slam.input +
                                    " is supported by fa slam only (write its trajectory, then fa map --poses FILE)");
  slam::RgbdSlam slam(s.slam, s.loop, ds.camera(), s.ba);
  std::vector<std::optional<Transform>> poses(ds.size());
  std::size_t total = (ds.size() + every - 1) / every, lost = 0;
  if (max_frames) total = std::min(total, max_frames);
  Progress bar("slam", total);
  RgbdFrame frame;
  std::vector<bool> tracked;
  for (std::size_t k = 0; k < total; ++k) {
    ds.load(k * every, frame);
    const auto r = slam.track(frame.colour, frame.depth);
    tracked.push_back(r.odometry.tracked);
    lost += !r.odometry.tracked;
    for (const auto& lc : r.loops)
      if (!quiet) bar.note(fmt::format("loop closure: keyframe {} -> {} ({} inliers)", lc.from, lc.to, lc.inliers));
    if (!quiet) bar.update(k + 1);
  }
  if (!quiet) bar.finish();
  const auto T = slam.trajectory();
  for (std::size_t k = 0; k < total; ++k)
    if (tracked[k]) poses[k * every] = T[k];
  std::fprintf(stderr, "slam: %zu keyframes, %zu loop closures, %zu of %zu frames lost (left out of the map)\n", slam.keyframes(),
               slam.loops().size(), lost, total);
  return poses;
}

/// Poses from a trajectory file (TUM: matched to the frames by timestamp within 0.02 s;
/// Replica: by index).
std::vector<std::optional<Transform>> filePoses(const dataset::Dataset& ds, const std::string& file) {
  const auto t = eval::readTrajectory(file);
  std::vector<std::optional<Transform>> poses(ds.size());
  if (t.timestamps.empty()) {
    if (t.T_WC.size() < ds.size())
      throw InputError(file, fmt::format("{} poses for {} frames (a file without timestamps lists one pose per frame)",
                                         t.T_WC.size(), ds.size()));
    for (std::size_t i = 0; i < ds.size(); ++i) poses[i] = t.T_WC[i];
    return poses;
  }
  std::vector<std::size_t> order(t.T_WC.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return t.timestamps[a] < t.timestamps[b]; });
  std::size_t matched = 0;
  for (std::size_t i = 0; i < ds.size(); ++i) {
    const double ts = ds.timestamp(i);
    const auto it = std::lower_bound(order.begin(), order.end(), ts, [&](std::size_t k, double v) { return t.timestamps[k] < v; });
    double best = 0.02;
    for (auto c : {it, it == order.begin() ? order.end() : it - 1})
      if (c != order.end() && std::abs(t.timestamps[*c] - ts) <= best) best = std::abs(t.timestamps[*c] - ts), poses[i] = t.T_WC[*c];
    matched += poses[i].has_value();
  }
  if (matched == 0) throw InputError(file, "no pose within 0.02 s of any frame's timestamp");
  return poses;
}

void runMap(Settings& s, const MapOptions& o) {
  const std::string format = o.format.empty() ? dataset::detectFormat(o.dataset) : o.format;
  resolveConfig(s, o.cfg, format);
  if (!o.format.empty()) s.dataset.format = o.format;
  const auto ds = dataset::openDataset(o.dataset, s.dataset);
  pipeline::MapBuildOptions opts;
  if (o.poses == "slam") {
    opts.poses = slamPoses(*ds, s, o.frames, o.every, o.cfg.quiet);
  } else if (o.poses != "gt") {
    opts.poses = filePoses(*ds, o.poses);
  }
  opts.max_frames = o.frames;
  opts.every = o.every;
  // Default backends: the simulation ones where the dataset has ground truth, else the
  // dataset's instance ids, else geometry only.
  const bool has_gt = ds->format() == "synthetic" || ds->format() == "replica-sem";
  opts.segmenter = !o.segmenter.empty() ? o.segmenter : (o.no_segments ? "none" : (has_gt ? "sim" : (ds->hasInstances() ? "gt" : "none")));
  opts.encoder = !o.encoder.empty() ? o.encoder : (has_gt && opts.segmenter != "none" && opts.segmenter != "gt" ? "sim" : "none");
  if (!o.models.empty()) s.semantic.clip.models = s.semantic.efficientsam.models = o.models;
  if (o.no_fusion) s.semantic.fusion.fuse = false;
  if (o.no_overseg) s.semantic.tracking.prefer_smallest = false;
  opts.dense_baseline = o.dense;
  opts.dense.pixel_stride = o.dense_stride;
  std::fprintf(stderr, "segmenter %s, encoder %s\n", opts.segmenter.c_str(), opts.encoder.c_str());
  const auto r = pipeline::buildMap(*ds, s.map, opts, s.semantic);
  const auto o2 = pipeline::writeMapOutputs(r, *ds, o.out);
  std::printf("%s", fmt::format("mapped {} frames of {} ({}x{}), voxel {} m, range {} m, {} thread(s)\n"
                                "  integration median {:.1f} ms per frame; {} blocks, {:.2f} MiB\n"
                                "  mesh {} vertices, {} triangles; ray-cast view {:.1f} ms; {} segments\n"
                                "  wrote {}/map.famap, segments.fasegs, mesh.ply, mesh.png, render.png, map.json\n",
                                r.frames, o.dataset, ds->camera().width, ds->camera().height, s.map.voxel_size,
                                s.map.far_plane, s.map.threads, o2.integrate_ms_median, r.map.blockCount(),
                                r.map.memoryBytes() / 1048576.0, o2.mesh_vertices, o2.mesh_triangles, o2.render_ms, r.segments.size(), o.out)
                        .c_str());
  if (s.semantic.pipeline.mode == "online")
    std::printf("%s", fmt::format("  online: {} frames with segments (median latency {:.0f} ms), {} depth only, {} not integrated\n",
                                  r.frames_semantic,
                                  pipeline::median(r.timing_ms.count("inference_latency") ? r.timing_ms.at("inference_latency")
                                                                                          : std::vector<double>{}),
                                  r.frames_depth_only, r.frames_not_integrated)
                          .c_str());
  if (r.dense)
    std::printf("%s", fmt::format("  dense per-voxel baseline: {} voxels with features, {:.1f} MiB (segment features: {:.2f} MiB)\n",
                                  r.dense->size(), r.dense->memoryBytes() / 1048576.0, r.segments.featureBytes() / 1048576.0)
                          .c_str());
}

}  // namespace

void registerMap(CLI::App& app, Settings& s) {
  auto o = std::make_shared<MapOptions>();
  auto* cmd = app.add_subcommand("map", "build an occupancy map from a dataset and its poses; writes map, mesh and picture");
  cmd->add_option("dataset", o->dataset, "dataset folder")->required();
  cmd->add_option("--out", o->out, "output folder")->required();
  cmd->add_option("--format", o->format, "force the dataset format");
  cmd->add_option("--poses", o->poses, "pose source: gt (the dataset's), slam (the RGB-D odometry frontend) or a TUM / Replica trajectory file")
      ->capture_default_str();
  cmd->add_option("--frames", o->frames, "at most this many frames (0 = all)");
  cmd->add_option("--every", o->every, "use every n-th frame")->capture_default_str();
  cmd->add_flag("--no-segments", o->no_segments, "geometry only (the same as --segmenter none)");
  cmd->add_option("--segmenter", o->segmenter, "sim (needs ground truth), graph, efficientsam (TorchScript model, see --models), gt (the dataset's instance ids) or none; "
                  "default: sim where the dataset has labels, else gt or none");
  cmd->add_option("--encoder", o->encoder, "sim (needs ground truth), clip (TorchScript models, see --models) or none; "
                  "default: sim with the sim segmenter");
  cmd->add_option("--models", o->models, "folder of the TorchScript models (sets clip.models and efficientsam.models)");
  cmd->add_flag("--no-fusion", o->no_fusion, "ablation: keep each segment's first feature (fusion.fuse=false)");
  cmd->add_flag("--no-oversegmentation", o->no_overseg, "ablation: masks largest first, no finer-segment rule");
  cmd->add_flag("--dense-baseline", o->dense, "also fuse one feature per voxel (RayFronts-style baseline, memory report)");
  addConfigOptions(cmd, o->cfg);
  cmd->callback([&s, o] { runMap(s, *o); });

  auto m = std::make_shared<MeshOptions>();
  auto* mesh = app.add_subcommand("mesh", "re-export the mesh of a saved map (PLY, optionally a PNG picture)");
  mesh->add_option("map", m->map, "map file written by fa map (map.famap)")->required();
  mesh->add_option("--out", m->out, "output PLY file")->required();
  mesh->add_option("--png", m->png, "also write a picture of the mesh (up direction from map.json beside the map)");
  mesh->callback([m] {
    const auto map = map::OccupancyMap::load(m->map);
    const auto mesh = map::extractMesh(map);
    map::writeMeshPly(mesh, m->out);
    if (!m->png.empty()) {
      // The world's up direction: from the map.json that fa map wrote beside the map, else z.
      Vec3 up = Vec3::UnitZ();
      const auto info = std::filesystem::path(m->map).parent_path() / "map.json";
      if (std::filesystem::exists(info)) {
        std::ifstream in(info);
        const auto j = nlohmann::json::parse(in, nullptr, false);
        if (!j.is_discarded() && j.contains("up_K") && j["up_K"].size() == 3)
          up = Vec3(j["up_K"][0].get<double>(), j["up_K"][1].get<double>(), j["up_K"][2].get<double>());
      }
      viz::writeMeshOverviewPng(mesh, up, m->png);
    }
    std::printf("wrote %s: %zu vertices, %zu triangles\n", m->out.c_str(), mesh.vertices_K.size(), mesh.triangles.size());
  });
}

}  // namespace fa::app
