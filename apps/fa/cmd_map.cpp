// fa map DATASET --out DIR: one occupancy map from the dataset's poses, saved with its mesh.
// fa mesh MAP --out FILE.ply: re-exports the mesh of a saved map.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <fstream>


#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/core/progress.hpp"
#include "fa/eval/trajectory_eval.hpp"
#include "fa/dataset/trajectory_io.hpp"
#include "fa/pipeline/slam_runner.hpp"
#include "fa/map/mesher.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/pipeline/frame_source.hpp"
#include "fa/pipeline/pose_sources.hpp"
#include "fa/pipeline/map_folder.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::app {
namespace {

struct MapOptions {
  ConfigOptions cfg;
  std::string dataset, out, format, poses = "gt";
  std::size_t frames = 0, every = 1;
  bool dense = false;
  int dense_stride = 4;
  std::string serve;  ///< --serve [ADDR:PORT]
  CLI::Option* serve_opt = nullptr;
};

struct MeshOptions {
  std::string map, out, png;
};

void runMap(Settings& s, const MapOptions& o) {
  const std::string format = o.format.empty() ? dataset::detectFormat(o.dataset) : o.format;
  resolveConfig(s, o.cfg, format);
  if (!o.format.empty()) s.dataset.format = o.format;
  const auto ds = dataset::openDataset(o.dataset, s.dataset);
  // Default backends: the simulation ones where the dataset has ground truth, else the
  // dataset's instance ids, else geometry only. Resolved before printing: what is printed runs.
  auto& pipe = s.semantic.pipeline;
  const bool has_gt = bool(dataset::openGroundTruth(*ds));
  if (pipe.segmenter == "auto") pipe.segmenter = has_gt ? "sim" : (ds->hasInstances() ? "gt" : "none");
  if (pipe.encoder == "auto") pipe.encoder = has_gt && pipe.segmenter != "none" && pipe.segmenter != "gt" ? "sim" : "none";
  // Served live: snapshots every 10 frames unless set (the viewer and the API read them).
  const bool serving = o.serve_opt && o.serve_opt->count() > 0;
  if (serving && !o.serve.empty()) s.serve.listen = o.serve;
  if (serving && pipe.snapshot_every == 0) pipe.snapshot_every = 10;
  printConfig(s, o.cfg);
  std::unique_ptr<LiveService> live;
  if (serving) live = std::make_unique<LiveService>(s, pipe.encoder, s.semantic.clip);
  pipeline::MapBuildOptions opts;
  opts.max_frames = o.frames;
  opts.every = o.every;
  opts.stereo = s.stereo;
  const bool live_slam = o.poses == "slam", final_slam = o.poses == "slam-final";
  // The pose source: the dataset's, a trajectory file's, the final SLAM trajectory's, or the
  // live SLAM's (every frame into the submap of its keyframe; keyframe poses the SLAM corrects
  // later move their submaps, system.md step 2).
  std::unique_ptr<pipeline::SlamRunner> slam;
  std::unique_ptr<pipeline::PoseSource> poses;
  if (live_slam || final_slam) {
    slam = std::make_unique<pipeline::SlamRunner>(ds->camera(), ds->rig(), slamSettings(s), ds->root());
    opts.load_right = slam->needsRight();
  }
  if (live_slam) {
    opts.submap = s.submap;
    poses = std::make_unique<pipeline::LiveSlamPoses>(*slam, [q = o.cfg.quiet](const std::string& n) {
      if (!q) std::fprintf(stderr, "\n%s\n", n.c_str());
    });
  } else if (final_slam) {
    pipeline::DatasetSource pass_source(*ds, {o.frames, o.every, slam->needsRight()}, s.stereo);
    pipeline::runSlamPass(pass_source, *slam, !o.cfg.quiet);
    poses = std::make_unique<pipeline::TrajectoryPoses>(pipeline::finalSlamPoses(*slam, ds->size()), "slam-final");
  } else if (o.poses != "gt") {
    poses = std::make_unique<pipeline::TrajectoryPoses>(pipeline::associatePoses(*ds, o.poses, s.dataset.tum_max_time_diff), "file");
  }
  opts.poses = poses.get();
  opts.segmenter = pipe.segmenter;
  opts.encoder = pipe.encoder;
  opts.dense_baseline = o.dense;
  opts.dense.pixel_stride = o.dense_stride;
  std::fprintf(stderr, "segmenter %s, encoder %s, poses %s%s\n", opts.segmenter.c_str(), opts.encoder.c_str(), o.poses.c_str(),
               live_slam ? (s.submap.enabled ? " (live, submaps)" : " (live, monolithic: submap.enabled=false)") : "");
  if (live) opts.on_mapper = live->hook();
  const auto r = pipeline::buildMap(*ds, s.map, opts, s.semantic);
  nlohmann::json extra;
  extra["poses"] = o.poses;
  if (opts.encoder == "clip") extra["models"] = std::filesystem::absolute(s.semantic.clip.models).string();
  if (slam) {
    // The SLAM's costs, its final trajectory beside the map, and where the dataset has
    // ground-truth poses the Sim(3) that aligns the map to them (fa eval applies it).
    extra["slam"] = slam->stats().toJson(false);
    extra["slam"]["input"] = s.slam.input;
    const auto report = pipeline::reportSlamTrajectory(*slam);
    std::vector<dataset::StampedPose> traj;
    for (std::size_t k = 0; k < report.T_WC.size() && k < report.timestamps.size(); ++k) traj.push_back({report.timestamps[k], report.T_WC[k]});
    std::filesystem::create_directories(o.out);
    dataset::writeTumTrajectory(std::filesystem::path(o.out) / "trajectory.txt", traj);
    report.addTo(extra);
  }
  if (!slam) {  // a trajectory of an earlier SLAM run into this folder does not belong to this map
    std::error_code ec;
    std::filesystem::remove(std::filesystem::path(o.out) / "trajectory.txt", ec);
  }
  const auto o2 = pipeline::writeMapOutputs(r, *ds, o.out, extra);
  const bool as_submaps = r.keyframe_anchored;
  std::printf("%s", fmt::format("mapped {} frames of {} ({}x{}), voxel {} m, range {} m, {} thread(s)\n"
                                "  integration median {:.1f} ms per frame; {} submap(s), {} blocks, {:.2f} MiB\n"
                                "  mesh {} vertices, {} triangles; ray-cast view {:.1f} ms; {} segments\n"
                                "  wrote {}/{}, mesh.ply, mesh.png, render.png, map.json{}\n",
                                r.frames, o.dataset, ds->camera().width, ds->camera().height, s.map.voxel_size,
                                s.map.far_plane, s.map.threads, o2.integrate_ms_median, r.submaps.size(), r.submaps.blockCount(),
                                r.submaps.mapBytes() / 1048576.0, o2.mesh_vertices, o2.mesh_triangles, o2.render_ms,
                                r.submaps.segmentCount(), o.out,
                                as_submaps ? "submaps.json, submaps/" : "map.famap, segments.fasegs", slam ? ", trajectory.txt" : "")
                        .c_str());
  if (slam) {
    std::printf("  slam (input %s): %s\n", s.slam.input.c_str(), slam->stats().summary().c_str());
    if (extra["slam"].contains("ate_rmse_m"))
      std::printf("  slam ATE %.3f m over %.1f m against the dataset's poses (Sim(3) to them: scale %.4f); %zu frames moved submaps\n",
                  extra["slam"]["ate_rmse_m"].get<double>(), extra["slam"]["path_length_m"].get<double>(),
                  extra["S_gt_W_scale"].get<double>(), r.pose_updates);
  }
  if (s.semantic.pipeline.mode == "online")
    std::printf("%s", fmt::format("  online ({} clock): {} frames with segments (median latency {:.0f} ms), {} depth only, {} not integrated ({} late)\n",
                                  s.semantic.pipeline.clock, r.frames_semantic,
                                  pipeline::median(r.timing_ms.count("inference_latency") ? r.timing_ms.at("inference_latency")
                                                                                          : std::vector<double>{}),
                                  r.frames_depth_only, r.frames_not_integrated, r.frames_late)
                          .c_str());
  if (r.snapshots)
    std::printf("%s", fmt::format("  {} snapshots published, median {:.2f} ms each\n", r.snapshots,
                                  pipeline::median(r.timing_ms.at("publish")))
                          .c_str());
  if (r.dense)
    std::printf("%s", fmt::format("  dense per-voxel baseline: {} voxels with features, {:.1f} MiB (segment features: {:.2f} MiB)\n",
                                  r.dense->size(), r.dense->memoryBytes() / 1048576.0, r.segments().featureBytes() / 1048576.0)
                          .c_str());
  if (live) live->serveUntilSignal();
}

}  // namespace

void registerMap(CLI::App& app, Settings& s) {
  auto o = std::make_shared<MapOptions>();
  auto* cmd = app.add_subcommand("map", "build an occupancy map from a dataset and its poses; writes map, mesh and picture");
  cmd->add_option("dataset", o->dataset, "dataset folder")->required();
  cmd->add_option("--out", o->out, "output folder")->required();
  cmd->add_option("--format", o->format, "force the dataset format");
  cmd->add_option("--poses", o->poses, "pose source: gt (the dataset's); slam (live SLAM: submaps anchored to keyframes, moved by loop closures); "
                  "slam-final (SLAM first, one map from its final trajectory); or a TUM / Replica trajectory file")
      ->capture_default_str();
  cmd->add_option("--frames", o->frames, "at most this many frames (0 = all)");
  cmd->add_option("--every", o->every, "use every n-th frame")->capture_default_str();
  addConfigOptions(cmd, o->cfg);
  addSetFlag(cmd, o->cfg, "--no-segments", "geometry only", {"pipeline.segmenter=none"});
  addSetOption(cmd, o->cfg, "--segmenter", "sim (needs ground truth), graph, efficientsam (TorchScript model, see --models), gt (the dataset's instance ids) or none; "
               "default auto: sim where the dataset has labels, else gt or none", {"pipeline.segmenter"});
  addSetOption(cmd, o->cfg, "--encoder", "sim (needs ground truth), clip (TorchScript models, see --models) or none; default auto: sim with the sim segmenter",
               {"pipeline.encoder"});
  addSetOption(cmd, o->cfg, "--models", "folder of the TorchScript models", {"clip.models", "efficientsam.models"});
  addSetFlag(cmd, o->cfg, "--no-fusion", "ablation: keep each segment's first feature", {"fusion.fuse=false"});
  addSetFlag(cmd, o->cfg, "--no-oversegmentation", "ablation: masks largest first, no finer-segment rule", {"tracking.prefer_smallest=false"});
  o->serve_opt = cmd->add_option("--serve", o->serve, "serve the live map while it is built (ADDR:PORT, default serve.listen), then until Ctrl-C")
                     ->expected(0, 1);
  cmd->add_flag("--dense-baseline", o->dense, "also fuse one feature per voxel (RayFronts-style baseline, memory report)");
  cmd->callback([&s, o] { runMap(s, *o); });

  auto m = std::make_shared<MeshOptions>();
  auto* mesh = app.add_subcommand("mesh", "re-export the mesh of a saved map (PLY, optionally a PNG picture)");
  mesh->add_option("map", m->map, "map folder written by fa map (or its map.famap)")->required();
  mesh->add_option("--out", m->out, "output PLY file")->required();
  mesh->add_option("--png", m->png, "also write a picture of the mesh (up direction from map.json beside the map)");
  mesh->callback([m] {
    const auto loaded = pipeline::loadMapFolder(m->map);
    const auto mesh = loaded.submaps.mesh();  // every submap at its pose, in W
    map::writeMeshPly(mesh, m->out);
    if (!m->png.empty()) viz::writeMeshOverviewPng(mesh, loaded.up_W, m->png);
    std::printf("wrote %s: %zu vertices, %zu triangles (%zu submap(s))\n", m->out.c_str(), mesh.vertices_K.size(), mesh.triangles.size(),
                loaded.submaps.size());
  });
}

}  // namespace fa::app
