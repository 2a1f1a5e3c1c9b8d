#include "fa/pipeline/submap_ablation.hpp"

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
#include "fa/submap/submap_manager.hpp"

namespace fa::pipeline {
namespace {

/// The occupied voxel centres of every submap in the ground truth's frame (point_gt =
/// S_gt_W point_W), one per voxel of W (the oldest submap's), with the voxel's instance id.
eval::SegmentedPoints mapPoints(const submap::SubmapManager& maps, const Eigen::Matrix4d& S_gt_W, double voxel,
                                const dataset::GroundTruthTables& tables) {
  eval::SegmentedPoints out;
  std::unordered_map<std::uint64_t, std::size_t, VoxelKeyHash> seen;
  for (std::size_t s = 0; s < maps.size(); ++s) {
    const submap::Submap& sm = maps.submap(s);
    sm.map.forEachOccupiedCell([&](const Vec3& lo_K, double edge, const map::VoxelData& d) {
      const Vec3 p_W = sm.T_WK * (lo_K + Vec3::Constant(0.5 * edge));
      const std::uint64_t key = packVoxelKey(
          Eigen::Vector3i(int(std::floor(p_W.x() / voxel)), int(std::floor(p_W.y() / voxel)), int(std::floor(p_W.z() / voxel))));
      if (!seen.emplace(key, out.xyz.size()).second) return;
      const Eigen::Vector4d p_gt = S_gt_W * p_W.homogeneous();
      out.xyz.push_back(p_gt.head<3>().cast<float>());
      const bool labelled = d.segment != map::kNoId && d.segment != map::kNotMapped && d.segment > 0 &&
                            d.segment < tables.instance_class.size() && tables.classOf(int(d.segment)) > 0;
      out.segment.push_back(labelled ? std::int32_t(d.segment) : -1);
    });
  }
  // One-hot class features per instance id.
  const int classes = int(tables.class_names.size());
  out.segment_features = eval::FeatureMatrix::Zero(Eigen::Index(tables.instance_class.size()), classes);
  for (std::size_t i = 1; i < tables.instance_class.size(); ++i)
    if (tables.instance_class[i] > 0 && tables.instance_class[i] < classes)
      out.segment_features(Eigen::Index(i), tables.instance_class[i]) = 1.f;
  return out;
}

}  // namespace

SubmapAblationResult runSubmapAblation(const dataset::Dataset& ds, const map::MapConfig& map_cfg,
                                       const submap::SubmapConfig& submap_cfg, const SlamSettings& slam_cfg,
                                       const SubmapAblationOptions& opt) {
  if (!ds.hasInstances()) throw InputError(ds.root(), "the submap ablation needs instance images (a synthetic scene)");
  const auto gt = dataset::openGroundTruth(ds);
  if (!gt) throw InputError(ds.root(), "the submap ablation needs ground-truth labels (a synthetic scene)");
  const eval::LabelledPoints gt_points = eval::syntheticGroundTruth(ds.root());
  submap::SubmapConfig with = submap_cfg, without = submap_cfg, reference = submap_cfg;
  with.enabled = true, without.enabled = false, reference.enabled = false;
  submap::SubmapManager submaps(with, map_cfg), monolithic(without, map_cfg), truth(reference, map_cfg);
  DatasetSlam slam(ds, slam_cfg);  // the dataset's depth, or stereo depth with slam.input=stereo
  SubmapAblationResult r;
  r.frames = opt.max_frames ? std::min(opt.max_frames, ds.size()) : ds.size();
  eval::Trajectory gt_traj;
  Progress bar("ablation", r.frames);
  RgbdFrame f;
  for (std::size_t i = 0; i < r.frames; ++i) {
    ds.load(i, f);
    if (!f.T_WC) throw InputError(ds.root(), fmt::format("frame {} has no ground-truth pose", i));
    const slam::SlamResult s = slam.track(i, f);
    gt_traj.T_WC.push_back(*f.T_WC);
    const cv::Mat ids = ds.loadInstances(i);
    // The keyframes this frame's optimisation moved move their submaps first, so that the
    // frame goes into its submap at that submap's current pose (as fa map --poses slam does).
    if (!s.updated.empty()) {
      ++r.optimisations;
      submaps.updateKeyframePoses(s.updated);
      monolithic.updateKeyframePoses(s.updated);
    }
    if (s.odometry.tracked) {
      ++r.tracked;
      submaps.integrate(f.depth, &f.colour, &ids, ds.camera(), s.T_WC, s.keyframe_id, s.T_WK);
      monolithic.integrate(f.depth, &f.colour, &ids, ds.camera(), s.T_WC, s.keyframe_id, s.T_WK);
    }
    truth.integrate(f.depth, &f.colour, &ids, ds.camera(), *f.T_WC, 0, Transform::Identity());
    if (opt.progress) bar.update(i + 1);
  }
  if (opt.progress) bar.finish();
  r.keyframes = slam.slam().keyframes();
  r.loops = slam.slam().loops().size();
  r.submaps = submaps.size();
  eval::Trajectory est;
  est.T_WC = slam.slam().trajectory();
  r.slam = eval::evaluateTrajectory(est, gt_traj);
  const Eigen::Matrix4d S_gt_W = eval::alignSim3WithAxes(est.T_WC, gt_traj.T_WC);
  const auto& tables = gt->tables();
  const int classes = int(tables.class_names.size());
  const eval::FeatureMatrix class_text = eval::FeatureMatrix::Identity(classes, classes);
  const auto p_sub = mapPoints(submaps, S_gt_W, map_cfg.voxel_size, tables);
  const auto p_mono = mapPoints(monolithic, S_gt_W, map_cfg.voxel_size, tables);
  const auto p_gt = mapPoints(truth, Eigen::Matrix4d::Identity(), map_cfg.voxel_size, tables);
  r.points_submaps = p_sub.size(), r.points_monolithic = p_mono.size(), r.points_ground_truth = p_gt.size();
  r.with_submaps = eval::evaluateFindAnything(p_sub, gt_points, class_text, {}, "submaps");
  r.monolithic = eval::evaluateFindAnything(p_mono, gt_points, class_text, {}, "monolithic");
  r.ground_truth_poses = eval::evaluateFindAnything(p_gt, gt_points, class_text, {}, "ground-truth poses");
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
