#include "fa/bench/submap_ablation.hpp"

#include <cmath>
#include <stdexcept>
#include <unordered_map>

#include <Eigen/Geometry>
#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/core/progress.hpp"
#include "fa/core/voxel_key.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/eval/ground_truth_points.hpp"
#include "fa/eval/map_eval.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/pipeline/pose_sources.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::pipeline {

SubmapAblationResult runSubmapAblation(const dataset::Dataset& ds, const map::MapConfig& map_cfg,
                                       const submap::SubmapConfig& submap_cfg, const SlamSettings& slam_cfg,
                                       const SubmapAblationOptions& opt) {
  if (!ds.hasInstances()) throw InputError(ds.root(), "the submap ablation needs instance images (a synthetic scene)");
  const auto gt = dataset::openGroundTruth(ds);
  if (!gt) throw InputError(ds.root(), "the submap ablation needs ground-truth labels (a synthetic scene)");
  const eval::LabelledPoints gt_points = eval::syntheticGroundTruth(ds.root());
  SlamRunner slam(ds.camera(), ds.rig(), slam_cfg, ds.root());  // the dataset's depth, or stereo depth with slam.input=stereo
  SubmapAblationResult r;
  // The same frame loop three times: the live SLAM into submaps (its placements recorded),
  // the recorded placements into one map anchored to the first keyframe, the dataset's poses.
  MapBuildOptions o;
  o.max_frames = opt.max_frames;
  o.segmenter = "gt";
  o.encoder = "none";
  o.progress = opt.progress;
  o.load_right = slam.needsRight();
  SemanticConfig sem;
  LiveSlamPoses live(slam);
  RecordingPoses recording(live);
  o.poses = &recording;
  o.submap = submap_cfg;
  o.submap.enabled = true;
  const auto submaps = buildMap(ds, map_cfg, o, sem);
  RecordedPoses replay(recording.placements(), true);
  o.poses = &replay;
  o.submap.enabled = false;
  const auto monolithic = buildMap(ds, map_cfg, o, sem);
  o.poses = nullptr;
  const auto truth = buildMap(ds, map_cfg, o, sem);

  r.frames = recording.placements().size();
  for (const auto& p : recording.placements()) {
    r.tracked += p.T_WC.has_value();
    r.optimisations += !p.updated.empty();
  }
  r.keyframes = slam.slam().keyframes();
  r.loops = slam.slam().loops().size();
  r.submaps = submaps.submaps.size();
  eval::Trajectory gt_traj, est;
  for (const auto& f : slam.frames()) {
    if (!f.ground_truth) throw InputError(ds.root(), fmt::format("frame {} has no ground-truth pose", f.index));
    gt_traj.T_WC.push_back(*f.ground_truth);
  }
  est.T_WC = slam.slam().trajectory();
  r.slam = eval::evaluateTrajectory(est, gt_traj);
  const auto report = reportSlamTrajectory(slam);
  const Eigen::Matrix4d S_gt_W = report.S_gt_W.value_or(Eigen::Matrix4d::Identity());
  // Scored as fa eval scores a map (eval::evaluateSubmaps, the findanything protocol: mesh
  // vertices labelled by their segment), a segment's feature being its instance's class
  // (one-hot features against one-hot class "text").
  const auto& tables = gt->tables();
  const int classes = int(tables.class_names.size());
  const eval::FeatureMatrix class_text = eval::FeatureMatrix::Identity(classes, classes);
  eval::IdFeatures by_id;
  by_id.features = eval::FeatureMatrix::Zero(Eigen::Index(tables.instance_class.size()), classes);
  for (std::size_t i = 1; i < tables.instance_class.size(); ++i)
    if (tables.instance_class[i] > 0 && tables.instance_class[i] < classes) by_id.features(Eigen::Index(i), tables.instance_class[i]) = 1.f;
  by_id.row_of = [&](std::size_t, std::uint32_t id) -> int {
    return id < tables.instance_class.size() && tables.classOf(int(id)) > 0 ? int(id) : -1;
  };
  const eval::MapEvalOptions eo;
  const auto e_sub = eval::evaluateSubmaps(submaps.submaps, S_gt_W, gt_points, class_text, eo, "submaps", &by_id);
  const auto e_mono = eval::evaluateSubmaps(monolithic.submaps, S_gt_W, gt_points, class_text, eo, "monolithic", &by_id);
  const auto e_gt = eval::evaluateSubmaps(truth.submaps, Eigen::Matrix4d::Identity(), gt_points, class_text, eo, "ground-truth poses", &by_id);
  r.with_submaps = e_sub.result, r.monolithic = e_mono.result, r.ground_truth_poses = e_gt.result;
  r.points_submaps = e_sub.predicted, r.points_monolithic = e_mono.predicted, r.points_ground_truth = e_gt.predicted;
  return r;
}

nlohmann::json SubmapAblationResult::toJson() const {
  nlohmann::json j;
  j["frames"] = frames, j["tracked"] = tracked, j["keyframes"] = keyframes, j["loops"] = loops;
  j["optimisations"] = optimisations, j["submaps"] = submaps;
  j["slam"] = {{"ate_rmse_m", slam.ate_rmse_m}, {"ate_sim3_rmse_m", slam.ate_sim3_rmse_m}, {"sim3_scale", slam.sim3_scale},
               {"path_length_m", slam.path_length_m}};
  j["submaps_result"] = with_submaps.toJson(true);
  j["monolithic_result"] = monolithic.toJson(true);
  j["ground_truth_poses_result"] = ground_truth_poses.toJson(true);
  j["points"] = {{"submaps", points_submaps}, {"monolithic", points_monolithic}, {"ground_truth_poses", points_ground_truth}};
  return j;
}

std::string SubmapAblationResult::toMarkdown() const {
  std::string s = fmt::format("SLAM: {} frames ({} tracked), {} keyframes, {} loop closures, {} frames with keyframe pose updates; ATE {:.3f} m "
                              "({:.2f} % of {:.1f} m), Sim(3) {:.3f} m\n\n",
                              frames, tracked, keyframes, loops, optimisations, slam.ate_rmse_m,
                              slam.path_length_m > 0 ? 100 * slam.ate_rmse_m / slam.path_length_m : 0.0, slam.path_length_m,
                              slam.ate_sim3_rmse_m);
  s += "| map | submaps | points | mAcc | f-mIoU |\n|---|---|---|---|---|\n";
  s += fmt::format("| SLAM poses, submaps | {} | {} | {:.2f} | {:.2f} |\n", submaps, points_submaps, with_submaps.mAcc, with_submaps.fmIoU);
  s += fmt::format("| SLAM poses, monolithic | 1 | {} | {:.2f} | {:.2f} |\n", points_monolithic, monolithic.mAcc, monolithic.fmIoU);
  s += fmt::format("| ground-truth poses (reference) | 1 | {} | {:.2f} | {:.2f} |\n", points_ground_truth, ground_truth_poses.mAcc,
                   ground_truth_poses.fmIoU);
  return s;
}

}  // namespace fa::pipeline
