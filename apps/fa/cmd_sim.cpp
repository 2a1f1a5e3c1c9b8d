// fa sim: generate a synthetic indoor dataset with full ground truth.
#include <cstdio>
#include <fstream>
#include <iterator>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/core/image_io.hpp"
#include "fa/bench/demo_report.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/sim/asl_writer.hpp"
#include "fa/sim/writer.hpp"

namespace fa::app {
namespace {

struct SimOptions {
  ConfigOptions cfg;
  std::string out;
  std::string layout = "replica";
  std::optional<std::uint64_t> seed;
  std::optional<int> rooms, frames, width, height;
  std::optional<double> fps;
};

void printSummary(const sim::SimSummary& s, bool asl = false) {
  const std::string last =
      asl ? fmt::format("  layout      EuRoC / ASL: {} (distorted grey stereo, imu0, ground truth, fa_labels)\n",
                        (s.out / "mav0").string())
          : fmt::format("  preview     {}\n", (s.out / "preview.png").string());
  std::printf("%s", fmt::format("wrote {} ({})\n"
                                "  frames      {} at {}x{} (fx {:.1f}), {:.1f} s, path {:.1f} m (loop {:.1f} s)\n"
                                "  rooms       {}: {}\n"
                                "  instances   {} of {} classes, {} triangles, {} labelled GT points, {} IMU samples\n"
                                "  classes     {}\n"
                                "  render      {:.1f} ms per frame (colour, depth, labels, stereo); total {:.1f} s\n"
                                "{}",
                                s.out.string(), s.scene_name, s.frames, s.camera.width, s.camera.height, s.camera.fx,
                                s.duration_s, s.path_length_m, s.loop_period_s, s.rooms, fmt::join(s.rooms_list, ", "),
                                s.instances, s.classes_present, s.triangles, s.gt_points, s.imu_samples,
                                fmt::join(s.classes_list, ", "), s.render_ms_per_frame, s.total_s, last)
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
  auto* cmd = app.add_subcommand("sim", "generate a synthetic indoor dataset (Replica or EuRoC / ASL layout + full "
                                        "ground truth)");
  cmd->add_option("--out", opts->out, "output folder")->required();
  cmd->add_option("--layout", opts->layout,
                  "replica: the Replica layout with depth, labels, stereo, IMU (docs/synthetic-dataset.md); asl: the "
                  "EuRoC / ASL layout, distorted grey stereo + IMU + ground truth + labels (docs/euroc-layout.md)")
      ->check(CLI::IsMember({"replica", "asl"}))
      ->capture_default_str();
  addSimShortcuts(cmd, *opts);
  addConfigOptions(cmd, opts->cfg);
  cmd->callback([&s, opts] {
    applySimShortcuts(s, *opts);
    resolveConfig(s, opts->cfg, "sim");
    printConfig(s, opts->cfg);
    if (opts->layout == "asl") printSummary(sim::writeAslDataset(s.sim, opts->out), true);
    else printSummary(sim::writeSyntheticDataset(s.sim, opts->out));
  });
}

/// The paper's fire-response demo on the demo building: explore until a fire extinguisher is
/// found, then under the query "kitchen"; appended to report.json and report.md.
void runDemoMission(const Settings& s, const std::filesystem::path& scene, const std::filesystem::path& out, double minutes) {
  pipeline::MissionOptions m;
  m.scene_dir = scene;
  m.out = out / "explore";
  m.queries = {"fire extinguisher", "kitchen"};
  m.until_found = true;
  m.minutes = minutes;
  m.seed = 1;
  m.mav = s.mav;
  m.planner = s.planner;
  m.mission = s.mission;
  m.map = s.map;
  m.sem = s.semantic;
  std::printf("\nFindAnything demo: exploration mission, \"fire extinguisher\" until found, then \"kitchen\" (%.1f min sim)\n", minutes);
  const auto j = pipeline::runMission(m);
  std::string md = "\n## Exploration: the fire-response mission\n\n";
  md += fmt::format("`fa explore {} --query \"fire extinguisher\" --until-found --then kitchen --minutes {} --seed 1 --out {}`: the semantic "
                    "planner, ground-truth poses, {:.0f} s of sim time in {:.1f} s wall ({:.1f}x real time), {} frames at {} Hz; explored {:.1f} m3 "
                    "({:.1f} % of the free volume), path {:.1f} m, {} collisions (closest {:.2f} m to the true geometry, robot radius {} m). "
                    "Top-down map with the flown path: `explore/topdown.png`.\n\n",
                    scene.string(), minutes, (out / "explore").string(), j["sim_s"].get<double>(), j["wall_s"].get<double>(),
                    j["realtime_factor"].get<double>(), j["frames"].get<std::size_t>(), j["camera_rate_hz"].get<double>(),
                    j["explored_m3"].get<double>(), 100 * j["coverage"].get<double>(), j["path_m"].get<double>(),
                    j["collisions"].get<std::size_t>(), j["min_clearance_m"].is_null() ? 0.0 : j["min_clearance_m"].get<double>(), m.mav.radius);
  md += "| query | found at (s) | found segment on the true target | first in view (s) | completeness (%) | RMSE (m) |\n|---|---:|---|---:|---:|---:|\n";
  auto num = [](const nlohmann::json& v, const char* f) { return v.is_null() ? std::string("-") : fmt::format(fmt::runtime(f), v.get<double>()); };
  for (const auto& t : j["targets"]) {
    md += fmt::format("| {} | {} | {} | {} | {} | {} |\n", t["query"].get<std::string>(), num(t["found_s"], "{:.1f}"),
                      t["found_on_target"].is_null() ? "-" : (t["found_on_target"].get<bool>() ? "yes" : "no"), num(t["first_seen_s"], "{:.1f}"),
                      num(t["completeness"], "{:.1f}"), num(t["rmse_m"], "{:.3f}"));
    std::printf("%s", fmt::format("  '{}': found at {} s ({}), first in view at {} s\n", t["query"].get<std::string>(), num(t["found_s"], "{:.1f}"),
                                  t["found_on_target"].is_null() ? "never found" : (t["found_on_target"].get<bool>() ? "on the true object" : "NOT on the true object"),
                                  num(t["first_seen_s"], "{:.1f}"))
                          .c_str());
  }
  std::ifstream in(out / "report.md");
  const std::string old((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  writeFileAtomic(out / "report.md", old + md);
  std::ifstream jin(out / "report.json");
  nlohmann::json report = nlohmann::json::parse(jin);
  report["exploration"] = j;
  writeFileAtomic(out / "report.json", report.dump(2) + "\n");
}

void registerDemo(CLI::App& app, Settings& s) {
  auto opts = std::make_shared<SimOptions>();
  auto demo = std::make_shared<pipeline::DemoOptions>();
  auto* cmd = app.add_subcommand("demo", "the main job on the embedded default scene: generate it (once), map it with the "
                                         "sim backends, evaluate, query; writes report.json, report.md, pictures, meshes");
  opts->out = "out/demo";
  cmd->add_option("--out", opts->out, "output folder (the scene goes to OUT/scene, the map to OUT/map)")->capture_default_str();
  cmd->add_option("--every", demo->every, "map every n-th frame")->capture_default_str();
  cmd->add_flag("!--no-ablations", demo->ablations, "skip the ablation and dense-baseline runs");
  auto explore_minutes = std::make_shared<double>(2.0);
  cmd->add_option("--explore-minutes", *explore_minutes,
                  "the fire-response mission's length in sim minutes (\"fire extinguisher\" until found, then \"kitchen\"; 0 = none)")
      ->capture_default_str();
  addSimShortcuts(cmd, *opts);
  addConfigOptions(cmd, opts->cfg);
  cmd->callback([&s, opts, demo, explore_minutes] {
    applySimShortcuts(s, *opts);
    resolveConfig(s, opts->cfg, "sim");
    printConfig(s, opts->cfg);
    const std::filesystem::path out(opts->out), scene = out / "scene";
    // Generated once: a scene folder written with the same simulator settings is reused.
    std::string stamp;  // every sim.* field, as text
    for (const auto& f : s.schema.fields())
      if (f.key.rfind("sim.", 0) == 0) stamp += f.key + "=" + s.schema.get(f.key) + "\n";
    const auto stamp_file = scene / ".fa-sim-config";
    bool reuse = false;
    if (std::filesystem::exists(scene / "scene.json") && std::filesystem::exists(stamp_file)) {
      std::ifstream in(stamp_file);
      const std::string old((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      reuse = old == stamp;
    }
    if (reuse) {
      std::printf("FindAnything demo: reusing the scene in %s (same simulator settings)\n", scene.string().c_str());
    } else {
      std::printf("FindAnything demo: generating the embedded default scene (seed %llu)\n",
                  static_cast<unsigned long long>(s.sim.seed));
      printSummary(sim::writeSyntheticDataset(s.sim, scene));
      writeFileAtomic(stamp_file, stamp);
    }
    const auto report = pipeline::runSemanticDemo(scene, out, s.map, s.semantic, *demo);
    // The short summary.
    std::printf("\n%s", fmt::format("{:<22} {:>7} {:>7}\n", "run (findanything)", "mAcc", "f-mIoU").c_str());
    std::printf("%s", fmt::format("{:<22} {:>7.2f} {:>7.2f}\n", "full fusion", report["semantic"]["mAcc"].get<double>(),
                                  report["semantic"]["fmIoU"].get<double>()).c_str());
    if (report.contains("ablations"))
      for (const auto& [name, j] : report["ablations"].items())
        std::printf("%s", fmt::format("{:<22} {:>7.2f} {:>7.2f}\n", name, j["mAcc"].get<double>(), j["fmIoU"].get<double>()).c_str());
    std::printf("\nstage medians (ms per frame):");
    for (const auto& [stage, j] : report["timing_ms"].items()) std::printf(" %s %.2f", stage.c_str(), j["median"].get<double>());
    std::printf("\n\n");
    for (const auto& q : report["queries"]) {
      const auto& t = q["top"][0];
      std::printf("%s", fmt::format("query {:<20} top-1: segment {} score {:.3f}, GT {} in {}\n", "\"" + q["text"].get<std::string>() + "\"",
                                    t["segment"].get<std::uint32_t>(), t["score"].get<double>(), t["gt_class"].get<std::string>(),
                                    t["gt_room"].get<std::string>()).c_str());
    }
    if (*explore_minutes > 0) runDemoMission(s, scene, out, *explore_minutes);
    std::printf("\nwrote %s/report.json, report.md, query_*.png / .ply, map/ (map.famap, segments.fasegs, mesh.ply, "
                "mesh.png, render.png)\nnext: ./build/fa query %s/map \"sofa\" --png sofa.png\n",
                opts->out.c_str(), opts->out.c_str());
  });
}

}  // namespace fa::app
