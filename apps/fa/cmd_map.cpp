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
#include "fa/pipeline/dataset_slam.hpp"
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

/// --poses slam-final: the SLAM runs over the frames first; each frame gets its pose in the
/// final, optimised trajectory (offline: the best single map). Frames where tracking was lost
/// get none (they are left out of the map and counted as frames without a pose).
std::vector<std::optional<Transform>> finalSlamPoses(const dataset::Dataset& ds, pipeline::DatasetSlam& run, std::size_t max_frames,
                                                     std::size_t every, bool quiet) {
  std::vector<std::optional<Transform>> poses(ds.size());
  std::size_t total = (ds.size() + every - 1) / every;
  if (max_frames) total = std::min(total, max_frames);
  Progress bar("slam", total);
  RgbdFrame frame;
  std::vector<bool> tracked;
  for (std::size_t k = 0; k < total; ++k) {
    ds.load(k * every, frame);
    const auto r = run.track(k * every, frame);
    tracked.push_back(r.odometry.tracked);
    for (const auto& lc : r.loops)
      if (!quiet) bar.note(pipeline::loopNote(r, lc));
    if (!quiet) bar.update(k + 1);
  }
  if (!quiet) bar.finish();
  const auto T = run.slam().trajectory();
  for (std::size_t k = 0; k < total; ++k)
    if (tracked[k]) poses[k * every] = T[k];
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
  const bool live_slam = o.poses == "slam", final_slam = o.poses == "slam-final";
  std::unique_ptr<pipeline::DatasetSlam> slam;
  std::vector<std::size_t> slam_indices;  // dataset index of each frame the SLAM saw
  if (live_slam && s.semantic.pipeline.mode == "online")
    throw std::invalid_argument("--poses slam maps every frame as the SLAM poses it: drop pipeline.mode=online (or use --poses slam-final)");
  if (live_slam || final_slam) slam = std::make_unique<pipeline::DatasetSlam>(*ds, slamSettings(s));
  if (live_slam) {
    // Live: every frame is integrated with its pose at that moment into the submap of its
    // keyframe; keyframe poses the SLAM corrects later move their submaps (system.md step 2).
    opts.submap = s.submap;
    opts.pose_source = [&](std::size_t i, const RgbdFrame& frame) {
      const slam::SlamResult r = slam->track(i, frame);
      slam_indices.push_back(i);
      pipeline::FramePose p;
      if (r.odometry.tracked) p.T_WC = r.T_WC;  // a lost frame is not absorbed into the map
      p.keyframe_id = r.keyframe_id;
      p.T_WK = r.T_WK;
      p.updated = r.updated;
      for (const auto& lc : r.loops)
        if (!o.cfg.quiet)
          std::fprintf(stderr, "\n%s\n", pipeline::loopNote(r, lc).c_str());
      return p;
    };
  } else if (final_slam) {
    opts.poses = finalSlamPoses(*ds, *slam, o.frames, o.every, o.cfg.quiet);
    for (std::size_t k = 0; k < slam->stats().frames; ++k) slam_indices.push_back(k * std::max<std::size_t>(1, o.every));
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
  std::fprintf(stderr, "segmenter %s, encoder %s, poses %s%s\n", opts.segmenter.c_str(), opts.encoder.c_str(), o.poses.c_str(),
               live_slam ? (s.submap.enabled ? " (live, submaps)" : " (live, monolithic: submap.enabled=false)") : "");
  const auto r = pipeline::buildMap(*ds, s.map, opts, s.semantic);
  nlohmann::json extra;
  extra["poses"] = o.poses;
  if (slam) {
    // The SLAM's costs, its final trajectory beside the map, and where the dataset has
    // ground-truth poses the Sim(3) that aligns the map to them (fa eval applies it).
    extra["slam"] = slam->stats().toJson(false);
    extra["slam"]["input"] = s.slam.input;
    const auto T = slam->slam().trajectory();
    std::vector<dataset::StampedPose> traj;
    std::vector<Transform> est, gt;
    for (std::size_t k = 0; k < T.size() && k < slam_indices.size(); ++k) {
      const std::size_t i = slam_indices[k];
      traj.push_back({ds->timestamp(i), T[k]});
      if (const auto p = ds->pose(i)) est.push_back(T[k]), gt.push_back(*p);
    }
    std::filesystem::create_directories(o.out);
    dataset::writeTumTrajectory(std::filesystem::path(o.out) / "trajectory.txt", traj);
    if (est.size() >= 3) {
      const Eigen::Matrix4d S = eval::alignSim3WithAxes(est, gt);
      extra["S_gt_W"] = std::vector<double>(S.data(), S.data() + 16);  // column-major 4x4
      extra["S_gt_W_scale"] = std::cbrt(S.topLeftCorner<3, 3>().determinant());
      eval::Trajectory e, g;
      e.T_WC = est, g.T_WC = gt;
      const auto err = eval::evaluateTrajectory(e, g);
      extra["slam"]["ate_rmse_m"] = err.ate_rmse_m;
      extra["slam"]["path_length_m"] = err.path_length_m;
    }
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
    std::printf("%s", fmt::format("  online: {} frames with segments (median latency {:.0f} ms), {} depth only, {} not integrated\n",
                                  r.frames_semantic,
                                  pipeline::median(r.timing_ms.count("inference_latency") ? r.timing_ms.at("inference_latency")
                                                                                          : std::vector<double>{}),
                                  r.frames_depth_only, r.frames_not_integrated)
                          .c_str());
  if (r.dense)
    std::printf("%s", fmt::format("  dense per-voxel baseline: {} voxels with features, {:.1f} MiB (segment features: {:.2f} MiB)\n",
                                  r.dense->size(), r.dense->memoryBytes() / 1048576.0, r.segments().featureBytes() / 1048576.0)
                          .c_str());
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
