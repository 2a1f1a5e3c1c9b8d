#pragma once
// Shared plumbing of the fa subcommands: configuration assembly and error handling.
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "fa/core/config.hpp"
#include "fa/dataset/dataset.hpp"
#include "fa/explore/explore_config.hpp"
#include "fa/map/map_config.hpp"
#include "fa/pipeline/mission.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/pipeline/map_folder.hpp"
#include "fa/query/query.hpp"
#include "fa/serve/foxglove_bridge.hpp"
#include "fa/serve/http_server.hpp"
#include "fa/serve/map_service.hpp"
#include "fa/serve/serve_config.hpp"
#include "fa/pipeline/semantic_mapper.hpp"
#include "fa/features/encoders.hpp"
#include "fa/sim/sim_config.hpp"
#include "fa/pipeline/slam_runner.hpp"
#include "fa/slam/rgbd_odometry.hpp"
#include "fa/slam/rgbd_slam.hpp"
#include "fa/slam/stereo_depth.hpp"
#include "fa/submap/submap_config.hpp"

namespace fa::app {

/// Every configuration section, bound into one schema.
struct Settings {
  dataset::DatasetConfig dataset;
  sim::SimConfig sim;
  map::MapConfig map;
  pipeline::SemanticConfig semantic;
  slam::OdometryConfig slam;
  slam::LoopClosureConfig loop;
  slam::BundleAdjustmentConfig ba;
  slam::StereoDepthConfig stereo;
  slam::ImuConfig imu;
  submap::SubmapConfig submap;
  query::QueryConfig query;
  explore::MavConfig mav;
  explore::PlannerConfig planner;
  pipeline::MissionConfig mission;
  serve::ServeConfig serve;
  ConfigSchema schema;

  Settings() {
    schema.section("dataset", dataset);
    schema.section("sim", sim);
    schema.section("map", map);
    schema.section("sim_segmenter", semantic.sim_segmenter);
    schema.section("graph_segmenter", semantic.graph_segmenter);
    schema.section("tracking", semantic.tracking);
    schema.section("sim_encoder", semantic.sim_encoder);
    schema.section("fusion", semantic.fusion);
    schema.section("clip", semantic.clip);
    schema.section("efficientsam", semantic.efficientsam);
    schema.section("pipeline", semantic.pipeline);
    schema.section("slam", slam);
    schema.section("loop", loop);
    schema.section("ba", ba);
    schema.section("stereo", stereo);
    schema.section("imu", imu);
    schema.section("submap", submap);
    schema.section("query", query);
    schema.section("mav", mav);
    schema.section("planner", planner);
    schema.section("mission", mission);
    schema.section("serve", serve);
  }
  Settings(const Settings&) = delete;
};

/// --config FILE (repeatable) and --set key=value (repeatable), on every subcommand.
struct ConfigOptions {
  std::vector<std::string> files;
  std::vector<std::string> overrides;
  bool quiet = false;
};
void addConfigOptions(CLI::App* cmd, ConfigOptions& opts);
/// A flag that stands for one or more --set key=value, applied where it appears on the
/// command line (among the --set overrides), so that the printed configuration is what runs.
void addSetFlag(CLI::App* cmd, ConfigOptions& opts, const std::string& name, const std::string& help, std::vector<std::string> sets);
/// An option whose value goes to each key as --set key=VALUE, in command-line order.
void addSetOption(CLI::App* cmd, ConfigOptions& opts, const std::string& name, const std::string& help, std::vector<std::string> keys);

/// Applies, in order: config/<preset>.yaml (when preset is not empty and the file exists),
/// every --config file, every --set override and flag standing for one, in command-line
/// order. Throws fa::InputError on a bad file or key. Print the result with printConfig once
/// everything that depends on it (e.g. "auto" backends) is resolved.
void resolveConfig(Settings& s, const ConfigOptions& opts, const std::string& preset);
/// The effective configuration on stderr, unless quiet.
void printConfig(const Settings& s, const ConfigOptions& opts);
/// The SLAM's sections of the settings.
inline pipeline::SlamSettings slamSettings(const Settings& s) { return {s.slam, s.loop, s.ba, s.stereo, s.imu}; }

/// The folder of the shipped YAML presets (config/ of the source tree).
std::filesystem::path configDir();

// Subcommand registration; each lives in its own cmd_*.cpp.
void registerInfo(CLI::App& app, Settings& s);
void registerSim(CLI::App& app, Settings& s);
void registerDemo(CLI::App& app, Settings& s);
void registerBench(CLI::App& app, Settings& s);
void registerMap(CLI::App& app, Settings& s);  // fa map and fa mesh
void registerQuery(CLI::App& app, Settings& s);  // fa query
void registerEval(CLI::App& app, Settings& s);   // fa eval
void registerEvalTraj(CLI::App& app, Settings& s);  // fa eval-traj
void registerSlam(CLI::App& app, Settings& s);   // fa slam
void registerExplore(CLI::App& app, Settings& s);  // fa explore
void registerServe(CLI::App& app, Settings& s);    // fa serve

/// The operator service on a live mapper (fa map / fa explore --serve): the server starts at
/// once; hook() goes into the mapping job's on_mapper and feeds the service every snapshot.
class LiveService {
 public:
  /// `encoder`: the map's text side (sim, clip or none).
  LiveService(Settings& s, const std::string& encoder, features::ClipConfig clip);
  ~LiveService();
  std::function<void(pipeline::SemanticMapper*)> hook();
  /// What GET /api/status shows under "mission" (any thread).
  void setStatus(nlohmann::json j);
  /// After the job: keeps serving its final map until Ctrl-C or TERM.
  void serveUntilSignal();
  /// The mission's commands behind POST /api/mission/* (call before the mission starts).
  void setMission(serve::MissionCommands m);
  /// A mission event (found, query, stop, ...): pushed to every Foxglove client subscribed to
  /// /mission/events at once, and kept (the last 32) in GET /api/status "events".
  void onEvent(const nlohmann::json& e);

 private:
  Settings& settings_;
  std::mutex mutex_;
  std::shared_ptr<const pipeline::MapSnapshot> latest_;
  nlohmann::json status_;
  nlohmann::json events_ = nlohmann::json::array();
  std::shared_ptr<serve::MeshCache> cache_;
  std::unique_ptr<serve::MapService> service_;
  std::unique_ptr<serve::FoxgloveBridge> bridge_;
  std::unique_ptr<serve::HttpServer> server_;
};
/// The viewer's files: serve.static_dir, else the build tree's, else the install tree's (empty: none).
std::string viewerDir(const std::string& configured);
void registerTokenize(CLI::App& app);            // fa tokenize
void registerModels(CLI::App& app);              // fa models tiny

}  // namespace fa::app
