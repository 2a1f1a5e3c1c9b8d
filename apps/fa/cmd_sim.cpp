// fa sim: generate a synthetic indoor dataset with full ground truth.
#include <cstdio>

#include <fmt/format.h>

#include "app.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/sim/writer.hpp"

namespace fa::app {
namespace {

struct SimOptions {
  ConfigOptions cfg;
  std::string out;
  std::optional<std::uint64_t> seed;
  std::optional<int> rooms, frames, width, height;
  std::optional<double> fps;
};

void printSummary(const sim::SimSummary& s) {
  std::printf("%s", fmt::format("wrote {} ({})\n"
                                "  frames      {} at {}x{} (fx {:.1f}), {:.1f} s, path {:.1f} m (loop {:.1f} s)\n"
                                "  rooms       {}: {}\n"
                                "  instances   {} of {} classes, {} triangles, {} labelled GT points, {} IMU samples\n"
                                "  classes     {}\n"
                                "  render      {:.1f} ms per frame (colour, depth, labels, stereo); total {:.1f} s\n"
                                "  preview     {}\n",
                                s.out.string(), s.scene_name, s.frames, s.camera.width, s.camera.height, s.camera.fx,
                                s.duration_s, s.path_length_m, s.loop_period_s, s.rooms, fmt::join(s.rooms_list, ", "),
                                s.instances, s.classes_present, s.triangles, s.gt_points, s.imu_samples,
                                fmt::join(s.classes_list, ", "), s.render_ms_per_frame, s.total_s,
                                (s.out / "preview.png").string())
                        .c_str());
}

}  // namespace

void addSimShortcuts(CLI::App* cmd, SimOptions& o) {
  cmd->add_option("--seed", o.seed, "world seed (sim.seed; 0 = the embedded demo scene)");
  cmd->add_option("--rooms", o.rooms, "rooms besides the corridor (sim.rooms)");
  cmd->add_option("--frames", o.frames, "frames to write, 0 = the whole loop (sim.frames)");
  cmd->add_option("--width", o.width, "image width in px (sim.width)");
  cmd->add_option("--height", o.height, "image height in px (sim.height)");
  cmd->add_option("--fps", o.fps, "frame rate in Hz (sim.fps)");
}

void applySimShortcuts(Settings& s, const SimOptions& o) {
  if (o.seed) s.sim.seed = *o.seed;
  if (o.rooms) s.sim.rooms = *o.rooms;
  if (o.frames) s.sim.frames = *o.frames;
  if (o.width) s.sim.width = *o.width;
  if (o.height) s.sim.height = *o.height;
  if (o.fps) s.sim.fps = *o.fps;
}

void registerSim(CLI::App& app, Settings& s) {
  auto opts = std::make_shared<SimOptions>();
  auto* cmd = app.add_subcommand("sim", "generate a synthetic indoor dataset (Replica layout + full ground truth)");
  cmd->add_option("--out", opts->out, "output folder")->required();
  addSimShortcuts(cmd, *opts);
  addConfigOptions(cmd, opts->cfg);
  cmd->callback([&s, opts] {
    applySimShortcuts(s, *opts);
    resolveConfig(s, opts->cfg, "sim");
    printSummary(sim::writeSyntheticDataset(s.sim, opts->out));
  });
}

void registerDemo(CLI::App& app, Settings& s) {
  auto opts = std::make_shared<SimOptions>();
  auto* cmd = app.add_subcommand("demo", "the main job on the embedded default scene: generate it, map it, write mesh and pictures");
  opts->out = "demo-output";
  cmd->add_option("--out", opts->out, "output folder (the scene goes to OUT/scene)")->capture_default_str();
  addSimShortcuts(cmd, *opts);
  addConfigOptions(cmd, opts->cfg);
  cmd->callback([&s, opts] {
    applySimShortcuts(s, *opts);
    resolveConfig(s, opts->cfg, "sim");
    std::printf("FindAnything demo: generating the embedded default scene (seed %llu)\n",
                static_cast<unsigned long long>(s.sim.seed));
    const std::filesystem::path out(opts->out);
    printSummary(sim::writeSyntheticDataset(s.sim, out / "scene"));
    // Map the scene with its ground-truth poses; instance ids stand in for segment ids until
    // the segmentation stages land.
    std::printf("FindAnything demo: mapping the scene (voxel %g m, range %g m)\n", s.map.voxel_size, s.map.far_plane);
    const auto ds = dataset::openDataset(out / "scene", s.dataset);
    const auto r = pipeline::buildMap(*ds, s.map);
    const auto o = pipeline::writeMapOutputs(r, *ds, out / "map");
    std::printf("%s", fmt::format("  {} frames, integration median {:.1f} ms per frame, {} blocks, {:.2f} MiB\n"
                                  "  mesh {} vertices, {} triangles -> {}/map/mesh.ply, picture {}/map/mesh.png\n"
                                  "next: ./build/fa info {}/scene, ./build/fa mesh {}/map/map.famap --out mesh.ply\n",
                                  r.frames, o.integrate_ms_median, r.map.blockCount(), r.map.memoryBytes() / 1048576.0,
                                  o.mesh_vertices, o.mesh_triangles, opts->out, opts->out, opts->out, opts->out)
                          .c_str());
  });
}

}  // namespace fa::app
