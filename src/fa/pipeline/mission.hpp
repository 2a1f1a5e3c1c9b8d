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
// Poses: ground truth (one monolithic map in W; the planner plans in W), or the SLAM in the
// loop (poses = "slam"): our RGB-D + IMU SLAM tracks every frame, the map is a set of submaps
// anchored to its keyframes and moved by its updates, and the planner, the map and the MAV's
// controller all live in the estimated navigation frame N: origin and heading at the launch
// point (the datum the operator gives, the scene's first pose), z up along the gravity the
// IMU measures while the MAV rests before launch (MissionConfig::rest_s). The MAV itself
// flies in the true world (so its IMU and its camera agree with its motion); what it knows
// of where it is comes from the SLAM: T_TN (true world from N) is the estimate's error,
// updated at every frame from the SLAM's belief of that frame. A replanning starts from the
// estimate (T_TN^-1 of where the MAV will rest) and the chosen path, valid in the map's N,
// goes to the controller through the same T_TN: the path is flown where the estimate said it
// was, so a drifting estimate flies a drifted path (nav_error_m reports the error as the
// planner saw it). Collisions, first observations and coverage are measured on the true
// flight; completeness and accuracy on the mesh after a Sim(3) alignment of the SLAM's
// trajectory to the truth.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/explore/explore_config.hpp"
#include "fa/map/map_config.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/pipeline/slam_runner.hpp"
#include "fa/sim/sim_config.hpp"
#include "fa/submap/submap_config.hpp"

namespace fa::pipeline {

/// Mission settings besides the planner's, MAV's and mapper's sections.
struct MissionConfig {
  double first_seen_share = 0.1;  ///< share of a target's surface in view and in range that counts as observed
  double checkpoint_s = 60;       ///< s of sim time between checkpoints of the map folder (0: none)
  double stats_every_s = 5;       ///< s of sim time between explored-volume / coverage samples
  double coverage_cell = 0.2;     ///< m, cell of the explored-volume and coverage grids
  double progress_every_s = 10;   ///< s of sim time between progress lines
  double clearance_every_s = 0.02;///< s of sim time between clearance samples of the flown trajectory
  double rest_s = 1;              ///< s the MAV rests before launch with the SLAM in the loop (its accelerometer levels N)
  bool revalidate = true;         ///< re-check the segment being flown at every frame against the latest map and pose estimate; brake and replan when it is no longer free
  bool hold_when_lost = true;     ///< SLAM in the loop: no replanning while tracking is lost (brake and hover after lost_brake_s), replan once it tracks again
  double lost_brake_s = 1.0;      ///< s lost before the MAV brakes; until then it flies on along the segment it was on (checked free before the loss), which often brings the view back
  double lost_search_s = 2;       ///< s lost before the MAV, at rest, turns in place (by lost_search_deg) to look for texture
  double lost_search_deg = 60;    ///< deg of each turn in place while lost
  double distrust_loss_s = 1.0;   ///< s: a loss at least this long, not relocalised, ends the trust in free space mapped before it (the IMU's dead reckoning over a shorter one drifts less than mav.safety_margin)

  template <class V>
  void visit(V&& v) {
    v("first_seen_share", first_seen_share, "", "share of a target's surface in view that counts as its first observation");
    v("checkpoint_s", checkpoint_s, "s", "sim time between map checkpoints (0: none)");
    v("stats_every_s", stats_every_s, "s", "sim time between explored-volume samples");
    v("coverage_cell", coverage_cell, "m", "cell of the coverage grid");
    v("progress_every_s", progress_every_s, "s", "sim time between progress lines");
    v("clearance_every_s", clearance_every_s, "s", "sim time between clearance samples");
    v("rest_s", rest_s, "s", "rest before launch with the SLAM in the loop: the mean accelerometer reading levels the navigation frame");
    v("revalidate", revalidate, "", "re-check the segment being flown at every frame (latest map, latest estimate); brake and replan when it is no longer free");
    v("hold_when_lost", hold_when_lost, "", "SLAM in the loop: no replanning while tracking is lost (brake and hover after lost_brake_s), replan once it tracks again");
    v("lost_brake_s", lost_brake_s, "s", "time lost before the MAV brakes (until then it flies on along its segment, checked free before the loss)");
    v("lost_search_s", lost_search_s, "s", "time lost in a hover before turning in place to look for texture");
    v("lost_search_deg", lost_search_deg, "deg", "turn in place per search step while lost");
    v("distrust_loss_s", distrust_loss_s, "s", "a tracking loss at least this long, not relocalised, ends the planner's trust in the free space mapped before it");
  }
};

/// An operator's commands to a running mission (the service's POST /api/mission/*): any
/// thread sets them, the mission takes them at its next frame (sim time), in the order
/// query, then stop or return (the latest of those two wins).
class MissionControl {
 public:
  enum class Motion { None, Stop, Return };
  struct Pending {
    std::optional<std::string> query;  ///< explore under this query from now on
    Motion motion = Motion::None;      ///< Stop: hover where it is; Return: fly back to the launch point along known free space, then hover
  };
  /// Explore under `text` from the next frame on (the paper's demo: "then under the query
  /// kitchen"); ends a stop or a return.
  void setQuery(std::string text) {
    std::lock_guard lock(mutex_);
    pending_.query = std::move(text);
  }
  void stop() { setMotion(Motion::Stop); }
  void returnHome() { setMotion(Motion::Return); }
  /// The commands since the last take() (mission thread).
  Pending take() {
    std::lock_guard lock(mutex_);
    return std::exchange(pending_, Pending{});
  }

 private:
  void setMotion(Motion m) {
    std::lock_guard lock(mutex_);
    pending_.motion = m;
  }
  std::mutex mutex_;
  Pending pending_;
};

struct MissionOptions {
  std::filesystem::path scene_dir;  ///< a folder written by fa sim (the world is rebuilt from scene.json)
  std::filesystem::path out;        ///< explore.json, map/, top-down PNG
  std::vector<std::string> queries; ///< the query schedule: the first, then the next once found (until_found)
  std::vector<std::string> scored;  ///< more targets scored (completeness, first seen), never queried
  bool until_found = false;
  double minutes = 5;               ///< sim time limit
  std::uint64_t seed = 1;           ///< planner and sensor noise
  std::string poses = "gt";         ///< gt (ground truth, one map) or slam (the SLAM in the loop, submaps)
  SlamSettings slam;                ///< with poses = slam
  submap::SubmapConfig submap;      ///< with poses = slam
  bool progress = true;
  bool write_map = true;            ///< the final map folder (and checkpoints)
  /// Called with the mission's mapper before the first frame (a live viewer attaches to its
  /// snapshots) and with nullptr after the last.
  std::function<void(SemanticMapper*)> on_mapper;
  /// Called after every replanning (mission thread) with the mission's state: sim time, query,
  /// position and goal (W), explored volume, coverage, events so far.
  std::function<void(const nlohmann::json&)> on_status;
  /// Called (mission thread) with every event the moment it happens: found, query, stop,
  /// return, home, lost, tracking, relaunch, brake... (the same objects as explore.json's events).
  std::function<void(const nlohmann::json&)> on_event;
  /// An operator's commands while the mission flies (nullptr: none).
  std::shared_ptr<MissionControl> control;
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
