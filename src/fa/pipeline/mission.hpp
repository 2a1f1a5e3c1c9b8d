#pragma once
// The closed loop of semantic-guided exploration (issue: autonomous exploration): a simulated
// MAV in a fa sim world is one more frame source of the per-frame mapper, and its planner one
// more consumer of the mapper's snapshots. No frame loop of its own: the schedule
// (scheduler.hpp, forEachFrame) pulls frames from the MissionSource; each next() first lets
// the planner read the newest snapshot when a replanning is due (published on request, so
// the map is copied only then), then flies the MAV for one camera period and renders the
// frame from the pose it reached. Sim time is the mission clock: the loop runs as fast as the
// machine allows, the networks' latency is spent in sim time (pipeline.clock=sim), and the
// same seed gives the same flight.
//
// Poses: ground truth (one monolithic map in W). The planner plans in W.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/explore/explore_config.hpp"
#include "fa/map/map_config.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/sim/sim_config.hpp"

namespace fa::pipeline {

/// Mission settings besides the planner's, MAV's and mapper's sections.
struct MissionConfig {
  double first_seen_share = 0.1;  ///< share of a target's surface in view and in range that counts as observed
  double checkpoint_s = 60;       ///< s of sim time between checkpoints of the map folder (0: none)
  double stats_every_s = 5;       ///< s of sim time between explored-volume / coverage samples
  double coverage_cell = 0.2;     ///< m, cell of the explored-volume and coverage grids
  double progress_every_s = 10;   ///< s of sim time between progress lines
  double clearance_every_s = 0.02;///< s of sim time between clearance samples of the flown trajectory

  template <class V>
  void visit(V&& v) {
    v("first_seen_share", first_seen_share, "", "share of a target's surface in view that counts as its first observation");
    v("checkpoint_s", checkpoint_s, "s", "sim time between map checkpoints (0: none)");
    v("stats_every_s", stats_every_s, "s", "sim time between explored-volume samples");
    v("coverage_cell", coverage_cell, "m", "cell of the coverage grid");
    v("progress_every_s", progress_every_s, "s", "sim time between progress lines");
    v("clearance_every_s", clearance_every_s, "s", "sim time between clearance samples");
  }
};

struct MissionOptions {
  std::filesystem::path scene_dir;  ///< a folder written by fa sim (the world is rebuilt from scene.json)
  std::filesystem::path out;        ///< explore.json, map/, top-down PNG
  std::vector<std::string> queries; ///< the query schedule: the first, then the next once found (until_found)
  std::vector<std::string> scored;  ///< more targets scored (completeness, first seen), never queried
  bool until_found = false;
  double minutes = 5;               ///< sim time limit
  std::uint64_t seed = 1;           ///< planner and sensor noise
  bool progress = true;
  bool write_map = true;            ///< the final map folder (and checkpoints)
  explore::MavConfig mav;
  explore::PlannerConfig planner;
  MissionConfig mission;
  map::MapConfig map;
  SemanticConfig sem;
  sim::SimConfig sim;               ///< filled from the scene; the sensor-noise fields may be overridden
  bool sim_from_scene = true;       ///< read sim from scene_dir/scene.json (false: use `sim` as given)
};

/// Runs one mission and writes DIR/explore.json, DIR/topdown.png and DIR/map/. Returns the
/// report (explore.json's content). Throws fa::InputError for a bad scene folder and
/// std::invalid_argument for bad settings.
nlohmann::json runMission(const MissionOptions& opts);

}  // namespace fa::pipeline
