#pragma once
// Trajectory accuracy, as the TUM RGB-D benchmark tools define it (Sturm et al., IROS 2012):
//
//   ATE: the estimated positions are aligned to the ground truth by the least-squares rigid
//   transform (SE(3), Horn / Umeyama; and Sim(3), with scale, for monocular-like estimates),
//   then the RMSE of the position differences is reported.
//   RPE: for each pair of matched poses `delta` apart (in matched frames), the relative
//   motion error E_i = (Q_i^-1 Q_{i+d})^-1 (P_i^-1 P_{i+d}); the RMSE of its translation (m)
//   and the mean of its rotation angle (deg). Independent of any alignment.
//
// Matching: when both trajectories have timestamps, each estimate takes the ground-truth
// pose nearest in time, within max_dt seconds (the TUM tool's 0.02 s), each ground-truth pose
// used once; otherwise poses are matched by index (Replica-format files have no timestamps).
#include <filesystem>
#include <optional>
#include <vector>

#include "fa/core/transform.hpp"

#include "fa/dataset/dataset.hpp"

namespace fa::eval {

/// A trajectory of camera poses T_WC, with or without timestamps (same length when given).
struct Trajectory {
  std::vector<Transform> T_WC;
  std::vector<double> timestamps;  ///< seconds; empty: index order only
};

struct TrajectoryEvalConfig {
  double max_dt = 0.02;  ///< s, largest time difference of a timestamp match
  int rpe_delta = 1;     ///< matched frames between the two poses of an RPE pair
};

struct TrajectoryErrors {
  std::size_t estimated = 0, ground_truth = 0, matched = 0;
  double ate_rmse_m = 0;       ///< after SE(3) alignment
  double ate_mean_m = 0, ate_median_m = 0, ate_max_m = 0;
  double ate_sim3_rmse_m = 0;  ///< after Sim(3) alignment
  double sim3_scale = 1;       ///< scale of the Sim(3) alignment (estimate -> ground truth)
  double rpe_trans_m = 0;      ///< RMSE of the relative translation error
  double rpe_rot_deg = 0;      ///< mean relative rotation error
  double path_length_m = 0;    ///< of the matched ground truth
  Transform T_gt_est = Transform::Identity();  ///< the SE(3) alignment
  /// The Sim(3) alignment as a 4x4 matrix [s R, t; 0, 1]: point_gt = s R point_est + t.
  Eigen::Matrix4d S_gt_est = Eigen::Matrix4d::Identity();
};

/// Throws std::invalid_argument when fewer than 3 poses match.
TrajectoryErrors evaluateTrajectory(const Trajectory& estimate, const Trajectory& ground_truth,
                                    const TrajectoryEvalConfig& cfg = {});

/// The error of the estimated motion between two estimated poses, a and b (indices into the
/// estimate, matched to the ground truth as evaluateTrajectory does): the translation of
/// (T_WC_a^-1 T_WC_b) against the ground truth's, m. Frame-independent (no alignment), so
/// it isolates a stretch: a tracking loss, a dead-reckoned gap. Throws std::invalid_argument
/// when a or b has no ground-truth match.
double spanError(const Trajectory& estimate, const Trajectory& ground_truth, std::size_t a, std::size_t b,
                 const TrajectoryEvalConfig& cfg = {});

/// A trajectory file in TUM format (8 numbers per line, with timestamps) or Replica format
/// (16 numbers per line, no timestamps), told apart by its first pose line; or a dataset
/// folder (its poses and timestamps, read with `cfg`, which should hold the format preset:
/// layouts without timestamps take theirs from dataset.fps; frames without a pose are left
/// out). Throws fa::InputError naming the file.
Trajectory readTrajectory(const std::filesystem::path& file_or_dataset, const dataset::DatasetConfig& cfg = {});

/// The Sim(3) S_gt_W that maps an estimated trajectory (in W) onto its ground truth, pose by
/// pose (Umeyama), fitted to each camera's centre and the tips of its three axes (1 m long):
/// positions alone leave the rotation free about a straight path; the axes pin it. Used to
/// align a SLAM map to the ground truth before its evaluation (as the paper does). Throws
/// std::invalid_argument for lists of different or zero length.
Eigen::Matrix4d alignSim3WithAxes(const std::vector<Transform>& est_T_WC, const std::vector<Transform>& gt_T_WC);

}  // namespace fa::eval
