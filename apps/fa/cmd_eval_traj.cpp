// fa eval-traj: trajectory accuracy (ATE, RPE) against ground truth, like the TUM tools.
#include <cstdio>
#include <memory>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/eval/trajectory_eval.hpp"

namespace fa::app {
namespace {

struct EvalTrajOptions {
  std::string estimate, ground_truth, json_file;
  std::vector<std::string> spans;  // "A:B"
  eval::TrajectoryEvalConfig cfg;
  ConfigOptions config;
};

void runEvalTraj(Settings& s, const EvalTrajOptions& o) {
  // A dataset folder as ground truth is opened as every command opens it: with its format's
  // preset (e.g. replica-sem's 3 fps, which its timestamps come from).
  const bool folder = std::filesystem::is_directory(o.ground_truth);
  resolveConfig(s, o.config, folder ? dataset::detectFormat(o.ground_truth) : "");
  printConfig(s, o.config);
  const auto est = eval::readTrajectory(o.estimate);
  const auto gt = eval::readTrajectory(o.ground_truth, s.dataset);
  const auto r = eval::evaluateTrajectory(est, gt, o.cfg);
  std::printf("%s", fmt::format("{} of {} estimated poses matched ({} ground-truth poses), path length {:.3f} m\n"
                                "  ATE RMSE {:.4f} m after SE(3) alignment (mean {:.4f}, median {:.4f}, max {:.4f}), "
                                "{:.2f} % of the path\n"
                                "  ATE RMSE {:.4f} m after Sim(3) alignment (scale {:.4f})\n"
                                "  RPE over {} frame(s): translation RMSE {:.4f} m, rotation mean {:.3f} deg\n",
                                r.matched, r.estimated, r.ground_truth, r.path_length_m, r.ate_rmse_m, r.ate_mean_m,
                                r.ate_median_m, r.ate_max_m, r.path_length_m > 0 ? 100 * r.ate_rmse_m / r.path_length_m : 0.0,
                                r.ate_sim3_rmse_m, r.sim3_scale, o.cfg.rpe_delta, r.rpe_trans_m, r.rpe_rot_deg)
                        .c_str());
  nlohmann::json spans = nlohmann::json::array();
  for (const std::string& sp : o.spans) {
    std::size_t a = 0, b = 0;
    char colon = 0, extra = 0;
    if (std::sscanf(sp.c_str(), "%zu%c%zu%c", &a, &colon, &b, &extra) != 3 || colon != ':' || a >= b)
      throw InputError(o.estimate, fmt::format("--span {}: expected FROM:TO, two frame indices of the estimate with FROM < TO", sp));
    double err = 0;
    try {
      err = eval::spanError(est, gt, a, b, o.cfg);
    } catch (const std::invalid_argument& e) {
      throw InputError(o.estimate, e.what());
    }
    std::printf("  span %zu:%zu: motion error %.4f m\n", a, b, err);
    spans.push_back({{"from", a}, {"to", b}, {"error_m", err}});
  }
  if (o.json_file.empty()) return;
  nlohmann::json j;
  if (!spans.empty()) j["spans"] = spans;
  j["estimate"] = o.estimate;
  j["ground_truth"] = o.ground_truth;
  j["matched"] = r.matched;
  j["estimated"] = r.estimated;
  j["ground_truth_poses"] = r.ground_truth;
  j["ate_rmse_m"] = r.ate_rmse_m;
  j["ate_mean_m"] = r.ate_mean_m;
  j["ate_median_m"] = r.ate_median_m;
  j["ate_max_m"] = r.ate_max_m;
  j["ate_sim3_rmse_m"] = r.ate_sim3_rmse_m;
  j["sim3_scale"] = r.sim3_scale;
  j["rpe_trans_m"] = r.rpe_trans_m;
  j["rpe_rot_deg"] = r.rpe_rot_deg;
  j["rpe_delta_frames"] = o.cfg.rpe_delta;
  j["path_length_m"] = r.path_length_m;
  j["max_dt_s"] = o.cfg.max_dt;
  writeFileAtomic(o.json_file, j.dump(2) + "\n");
}

}  // namespace

void registerEvalTraj(CLI::App& app, Settings& s) {
  auto o = std::make_shared<EvalTrajOptions>();
  auto* cmd = app.add_subcommand("eval-traj", "trajectory accuracy against ground truth: ATE (SE(3) and Sim(3) aligned) and RPE");
  cmd->add_option("estimate", o->estimate, "estimated trajectory: TUM or Replica file")->required();
  cmd->add_option("ground_truth", o->ground_truth, "ground truth: TUM or Replica file, or a dataset folder with poses")->required();
  cmd->add_option("--json", o->json_file, "write ate_rmse_m, ate_sim3_rmse_m, rpe_trans_m, path_length_m, ... to this file");
  cmd->add_option("--max-dt", o->cfg.max_dt, "s, largest timestamp difference of a match")->capture_default_str()->check(CLI::NonNegativeNumber);
  cmd->add_option("--span", o->spans, "FROM:TO (repeatable): the error of the estimated motion between estimated poses FROM and TO, m "
                                      "(no alignment; e.g. across a tracking loss)");
  cmd->add_option("--delta", o->cfg.rpe_delta, "matched frames between the poses of an RPE pair")->capture_default_str()->check(CLI::PositiveNumber);
  addConfigOptions(cmd, o->config);
  cmd->callback([&s, o] { runEvalTraj(s, *o); });
}

}  // namespace fa::app
