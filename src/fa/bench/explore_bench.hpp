#pragma once
// fa bench explore: the exploration planners side by side on one scene (issue: autonomous
// exploration, "Evaluation"). Missions run as child `fa explore` processes, `jobs` at a time
// (one per core: each mission is single-threaded), each with its own seed; the results are
// collected into one JSON and drawn: the paper's figure (completeness and RMSE of each queried
// target, 10th-90th percentile per planner), explored volume over time with percentile bands
// per planner, and one run's top-down map.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fa::bench {

struct ExploreBenchOptions {
  std::filesystem::path scene, out;
  std::filesystem::path exe;             ///< the fa binary
  std::vector<std::string> queries{"bed", "bathroom"};
  int runs = 10;                         ///< per planner and query (semantic), per planner (geometric)
  int nf_runs = 5;                       ///< nearest-frontier runs
  double minutes = 5;
  int jobs = 2;
  std::uint64_t seed0 = 1;
  std::string poses = "gt";              ///< gt, or slam (the SLAM in the loop)
  std::vector<std::string> extra_args;   ///< passed to every fa explore (e.g. --set ...)
  bool progress = true;
};

/// Runs the missions (skipping those whose explore.json exists: a rerun resumes), then
/// summarise() and plots. Returns the summary.
nlohmann::json runExploreBench(const ExploreBenchOptions& o);
/// The summary of every DIR/runs/*/explore.json: per planner and target, the 10th, 50th and
/// 90th percentile of completeness, RMSE and time to first observation; per planner explored
/// volume and coverage at the end, collisions, stage costs.
nlohmann::json summariseExploreRuns(const std::filesystem::path& out, const std::vector<std::string>& queries);
/// targets.png, volume.png from a summary and its runs.
void plotExploreBench(const nlohmann::json& summary, const std::filesystem::path& out);

}  // namespace fa::bench
