// fa explore SCENE --query "bed" --minutes 5 --seed N --out DIR: a closed-loop exploration
// mission of the simulated MAV in a fa sim world (fa/pipeline/mission.hpp).
#include <cstdio>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/pipeline/mission.hpp"

namespace fa::app {
namespace {

struct ExploreOptions {
  ConfigOptions cfg;
  std::string scene, out, poses = "gt";
  std::string query;
  std::vector<std::string> then, score;
  bool until_found = false, no_map = false;
  std::string serve;  ///< --serve [ADDR:PORT]
  CLI::Option* serve_opt = nullptr;
  double minutes = 5;
  std::uint64_t seed = 1;
};

void runExplore(Settings& s, const ExploreOptions& o) {
  if (!o.then.empty() && !o.until_found) throw std::invalid_argument("--then needs --until-found (the next query starts when one is found)");
  resolveConfig(s, o.cfg, o.poses == "slam" ? "explore-slam" : "");  // config/explore-slam.yaml
  pipeline::MissionOptions m;
  m.scene_dir = o.scene;
  m.out = o.out;
  if (!o.query.empty()) m.queries.push_back(o.query);
  for (const auto& t : o.then) m.queries.push_back(t);
  m.scored = o.score;
  m.until_found = o.until_found;
  m.minutes = o.minutes;
  m.seed = o.seed;
  m.poses = o.poses;
  m.slam = slamSettings(s);
  m.submap = s.submap;
  m.progress = !o.cfg.quiet;
  m.write_map = !o.no_map;
  m.mav = s.mav;
  m.planner = s.planner;
  m.mission = s.mission;
  m.map = s.map;
  m.sem = s.semantic;
  if (m.sem.pipeline.mode == "online") m.sem.pipeline.clock = "sim";  // the mission's clock is sim time
  const bool serving = o.serve_opt && o.serve_opt->count() > 0;
  if (serving && !o.serve.empty()) s.serve.listen = o.serve;
  printConfig(s, o.cfg);
  std::unique_ptr<LiveService> live;
  if (serving) {
    live = std::make_unique<LiveService>(s, "sim", s.semantic.clip);  // the mission's backends are the simulator's
    m.on_mapper = live->hook();
    m.on_status = [l = live.get()](const nlohmann::json& st) { l->setStatus(st); };
    m.on_event = [l = live.get()](const nlohmann::json& e) { l->onEvent(e); };
    m.control = std::make_shared<pipeline::MissionControl>();
    live->setMission({[c = m.control](std::string text) { c->setQuery(std::move(text)); }, [c = m.control] { c->stop(); },
                      [c = m.control] { c->returnHome(); }});
  }
  const auto j = runMission(m);
  std::string targets;
  for (const auto& t : j["targets"]) {
    auto num = [&](const char* k, const char* f) { return t[k].is_null() ? std::string("-") : fmt::format(fmt::runtime(f), t[k].get<double>()); };
    targets += fmt::format("  '{}' ({}): completeness {} %, RMSE {} m, first seen {} s, found {} s\n", t["query"].get<std::string>(),
                           t["kind"].get<std::string>(), num("completeness", "{:.1f}"), num("rmse_m", "{:.3f}"), num("first_seen_s", "{:.1f}"),
                           num("found_s", "{:.1f}"));
  }
  std::printf("%s", fmt::format("explored {} with the {} planner: {:.0f} s sim in {:.0f} s wall ({:.1f}x real time), end: {}\n"
                                "  explored {:.1f} m3, coverage {:.1f} %, path {:.1f} m, collisions {}, min clearance {:.3f} m\n"
                                "  planning median {:.1f} ms, frontier update median {:.2f} ms per frame\n{}  wrote {}/explore.json, topdown.png{}\n",
                                o.scene, j["planner"].get<std::string>(), j["sim_s"].get<double>(), j["wall_s"].get<double>(),
                                j["realtime_factor"].get<double>(), j["end"].get<std::string>(), j["explored_m3"].get<double>(),
                                100 * j["coverage"].get<double>(), j["path_m"].get<double>(), j["collisions"].get<std::size_t>(),
                                j["min_clearance_m"].is_null() ? 0.0 : j["min_clearance_m"].get<double>(),
                                j["planning_ms"]["median"].is_null() ? 0.0 : j["planning_ms"]["median"].get<double>(),
                                j["frontier_ms"]["median"].is_null() ? 0.0 : j["frontier_ms"]["median"].get<double>(), targets, o.out,
                                o.no_map ? "" : ", map/")
                        .c_str());
  if (j.contains("slam"))
    std::printf("%s", fmt::format("  SLAM in the loop: ATE {:.3f} m (SE(3)), {} submaps; {}\n",
                                  j["slam"]["ate_rmse_m"].is_null() ? -1.0 : j["slam"]["ate_rmse_m"].get<double>(),
                                  j["slam"]["submaps"].get<std::size_t>(), j["slam"]["summary"].get<std::string>())
                          .c_str());
  if (live) {
    live->setStatus({{"done", true}, {"end", j["end"]}, {"sim_s", j["sim_s"]}, {"collisions", j["collisions"]}, {"explored_m3", j["explored_m3"]},
                     {"coverage", j["coverage"]}, {"targets", j["targets"]}});
    live->serveUntilSignal();
  }
}

}  // namespace

void registerExplore(CLI::App& app, Settings& s) {
  auto o = std::make_shared<ExploreOptions>();
  auto* cmd = app.add_subcommand("explore", "fly the simulated MAV through a fa sim world, mapping and searching for a query");
  cmd->add_option("scene", o->scene, "scene folder written by fa sim (the world is rebuilt from its scene.json)")->required();
  cmd->add_option("--out", o->out, "output folder: explore.json, topdown.png, map/")->required();
  cmd->add_option("--query", o->query, "what to look for (the semantic planner's query)");
  cmd->add_flag("--until-found", o->until_found, "switch to the next --then query once this one is found");
  cmd->add_option("--then", o->then, "queries after the first is found (with --until-found), in order");
  cmd->add_option("--score", o->score, "more targets to score (completeness, first observation) without querying them");
  cmd->add_option("--minutes", o->minutes, "mission length in sim time (minutes)");
  cmd->add_option("--seed", o->seed, "seed of the planner and the sensor noise");
  cmd->add_option("--poses", o->poses, "gt (ground-truth poses, one map) or slam (our RGB-D + IMU SLAM in the loop, submaps; the camera at mav.slam_camera_rate_hz)")->check(CLI::IsMember({"gt", "slam"}));
  cmd->add_flag("--no-map", o->no_map, "do not write the map folder (benchmark runs)");
  o->serve_opt = cmd->add_option("--serve", o->serve, "serve the live map and the mission's state while it flies (ADDR:PORT, default serve.listen), then until Ctrl-C")
                     ->expected(0, 1);
  addSetOption(cmd, o->cfg, "--planner", "semantic (FindAnything), geometric or nearest-frontier (planner.planner)", {"planner.planner"});
  addConfigOptions(cmd, o->cfg);
  cmd->callback([&s, o] { runExplore(s, *o); });
}

}  // namespace fa::app
