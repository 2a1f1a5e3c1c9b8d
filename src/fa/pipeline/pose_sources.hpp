#pragma once
// Pose sources: where each frame's camera pose comes from (system.md steps 1-2). The mapper
// asks its pose source once per frame, in order, for every frame (a live SLAM sees them all);
// the answer places the frame: its pose T_WC, its keyframe and that keyframe's current pose,
// and the keyframe poses an optimisation changed since the previous frame.
//   DatasetPoses     the frames' ground-truth poses (one map in W)
//   TrajectoryPoses  a pose per frame from a file or from the final SLAM trajectory
//   LiveSlamPoses    the SLAM's pose at that moment; frames anchored to keyframes (submaps)
//   RecordedPoses    a live run's placements played back (one SLAM run feeds several maps)
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/core/frame.hpp"
#include "fa/core/transform.hpp"
#include "fa/dataset/dataset.hpp"
#include "fa/pipeline/slam_runner.hpp"

namespace fa::pipeline {

class FrameSource;

/// Where a frame goes.
struct FramePlacement {
  std::optional<Transform> T_WC;  ///< nullopt: no pose (none in the source, or tracking lost): left out of the map
  std::uint64_t keyframe_id = 0;  ///< the frame's (latest) keyframe; 0 for a map in W
  Transform T_WK = Transform::Identity();  ///< that keyframe's current pose
  /// Keyframe poses moved by an optimisation since the previous frame: applied to their
  /// submaps before the frame is integrated.
  std::map<std::uint64_t, Transform> updated;
  /// The first frame tracked after a tracking loss, on a keyframe started after it: it starts
  /// a submap (SubmapInput::after_loss).
  bool after_loss = false;
};

class PoseSource {
 public:
  virtual ~PoseSource() = default;
  /// Called once per frame, in order.
  virtual FramePlacement place(const SensorFrame& frame) = 0;
  /// Frames are anchored to keyframes: the map is a set of submaps moved by pose updates
  /// (false: one map in W).
  virtual bool keyframeAnchored() const { return false; }
  virtual std::string name() const = 0;
};

/// The frames' own (ground-truth) poses.
class DatasetPoses : public PoseSource {
 public:
  FramePlacement place(const SensorFrame& frame) override;
  std::string name() const override { return "dataset"; }
};

/// One pose per dataset index (nullopt: none), e.g. a trajectory file or the final SLAM
/// trajectory; frames are looked up by SensorFrame::index.
class TrajectoryPoses : public PoseSource {
 public:
  TrajectoryPoses(std::vector<std::optional<Transform>> T_WC, std::string name)
      : T_WC_(std::move(T_WC)), name_(std::move(name)) {}
  FramePlacement place(const SensorFrame& frame) override;
  std::string name() const override { return name_; }
  const std::vector<std::optional<Transform>>& poses() const { return T_WC_; }

 private:
  std::vector<std::optional<Transform>> T_WC_;
  std::string name_;
};

/// Poses of a trajectory file matched to the dataset's frames: by timestamp within
/// `max_dt` seconds when the file has timestamps (TUM), else one pose per frame in order
/// (Replica). Throws fa::InputError naming the file when it matches no frame or has too few
/// poses.
std::vector<std::optional<Transform>> associatePoses(const dataset::Dataset& ds, const std::filesystem::path& file,
                                                     double max_dt = 0.02);

/// The live SLAM: each frame gets the pose the SLAM has for it at that moment, in the submap
/// of its keyframe; a lost frame gets none (it is not absorbed into the map). `note`, when
/// given, receives the progress note of each loop closure.
///
/// The SLAM's own world is its first frame's camera. anchorWorld() re-expresses everything in
/// another frame N instead (e.g. a robot's gravity-aligned navigation frame): given the first
/// frame's pose T_NC0, every pose handed out is T_NW T_WC with T_NW = T_NC0 T_WC0^-1, fixed at
/// the first frame.
/// The stretches of keyframes tied together by tracking or by loop closures. A loss that the
/// SLAM tracks out of on a keyframe started after it opens a stretch there; its relative pose
/// to what came before is dead reckoning only, until a loop closure (a relocalisation
/// included) from one of its keyframes to an older one joins every stretch in between.
/// A loss shorter than min_loss_s (from the last tracked frame to the next one) opens none:
/// over a short loss the IMU's dead reckoning drifts less than the planner's safety margin.
class TrackingStretches {
 public:
  explicit TrackingStretches(double min_loss_s = 0) : min_loss_s_(min_loss_s) {}
  /// One frame, in order: its time (s), whether it was tracked, its keyframe, and the loop
  /// closures accepted with it (from an older keyframe to a newer one). Returns true for the
  /// first frame tracked after a loss on a keyframe started since (it starts a submap).
  bool update(double t, bool tracked, std::uint64_t keyframe_id, const std::vector<slam::LoopClosure>& loops);
  /// The first keyframe of the current stretch (0: every keyframe is tied to the current one).
  std::uint64_t connectedSince() const { return starts_.empty() ? 0 : starts_.back(); }
  /// Losses tracked out of on a new keyframe so far (a stretch opened by each that lasted
  /// min_loss_s or more and was not relocalised during the loss).
  std::size_t losses() const { return losses_; }

 private:
  bool lost_ = false;                         // a frame since the last tracked one was lost
  std::uint64_t last_tracked_keyframe_ = 0;   // the keyframe of the last tracked frame
  std::optional<std::uint64_t> relinked_to_;  // the oldest keyframe a loop closure tied to during the loss
  std::vector<std::uint64_t> starts_;         // first keyframes of the open stretches, ascending
  std::size_t losses_ = 0;
  double min_loss_s_ = 0;
  double last_tracked_t_ = 0;
};

class LiveSlamPoses : public PoseSource {
 public:
  explicit LiveSlamPoses(SlamRunner& slam, std::function<void(const std::string&)> note = {}) : slam_(slam), note_(std::move(note)) {}
  FramePlacement place(const SensorFrame& frame) override;
  bool keyframeAnchored() const override { return true; }
  std::string name() const override { return "slam"; }

  /// Losses shorter than this (s) open no stretch (TrackingStretches); call before the first frame.
  void setMinLoss(double s) { stretches_ = TrackingStretches(s); }
  /// The first frame's pose in the output frame N (call before the first frame).
  void anchorWorld(const Transform& T_NC0) { T_NC0_ = T_NC0; }
  /// T_NW (identity without anchorWorld, or before the first frame).
  const Transform& T_NW() const { return T_NW_; }
  /// The SLAM's belief of the last frame's pose in N, tracked or not (a lost frame's is the
  /// SLAM's prediction: IMU dead reckoning or constant velocity); nullopt before any frame.
  const std::optional<Transform>& lastEstimate() const { return last_; }
  /// Whether the SLAM tracked the last frame (false while it is lost, and before any frame).
  bool lastTracked() const { return last_tracked_; }
  /// The first keyframe of the stretch tied to the current keyframe (TrackingStretches; 0: all
  /// of them). The first frame tracked after a loss on a new keyframe starts a submap
  /// (FramePlacement::after_loss). What was mapped from keyframes before connectedSince() may
  /// be off by the loss's drift: the planner trusts its free space no more (MapView::trustFreeFrom).
  std::uint64_t connectedSince() const { return stretches_.connectedSince(); }
  const TrackingStretches& stretches() const { return stretches_; }

 private:
  SlamRunner& slam_;
  std::function<void(const std::string&)> note_;
  std::optional<Transform> T_NC0_;
  Transform T_NW_ = Transform::Identity();
  bool first_ = true;
  std::optional<Transform> last_;
  bool last_tracked_ = false;
  TrackingStretches stretches_;
};

/// Placements recorded from another pose source (Recorder), played back in order: the same
/// SLAM run feeds several maps (fa bench submaps).
class RecordedPoses : public PoseSource {
 public:
  RecordedPoses(std::vector<FramePlacement> placements, bool anchored) : p_(std::move(placements)), anchored_(anchored) {}
  FramePlacement place(const SensorFrame& frame) override;
  bool keyframeAnchored() const override { return anchored_; }
  std::string name() const override { return "recorded"; }

 private:
  std::vector<FramePlacement> p_;
  bool anchored_;
  std::size_t next_ = 0;
};

/// Wraps a pose source and keeps every placement it gave.
class RecordingPoses : public PoseSource {
 public:
  explicit RecordingPoses(PoseSource& inner) : inner_(inner) {}
  FramePlacement place(const SensorFrame& frame) override {
    placements_.push_back(inner_.place(frame));
    return placements_.back();
  }
  bool keyframeAnchored() const override { return inner_.keyframeAnchored(); }
  std::string name() const override { return inner_.name(); }
  const std::vector<FramePlacement>& placements() const { return placements_; }

 private:
  PoseSource& inner_;
  std::vector<FramePlacement> placements_;
};

/// A SLAM run's trajectory against the frames' ground truth.
struct SlamTrajectoryReport {
  std::vector<double> timestamps;             ///< of every frame the SLAM saw
  std::vector<Transform> T_WC;                ///< the final trajectory, one pose per such frame
  std::optional<Eigen::Matrix4d> S_gt_W;      ///< point_gt = S_gt_W point_W (Sim(3), >= 3 poses with ground truth)
  double scale = 1, ate_rmse_m = 0, path_length_m = 0;
  bool has_ate = false;
  /// "S_gt_W", "S_gt_W_scale" and slam.ate_rmse_m / path_length_m, as map.json keeps them.
  void addTo(nlohmann::json& extra) const;
};
/// The SLAM's final trajectory for the frames it tracked (SlamRunner::frames()), aligned to
/// their ground truth (alignSim3WithAxes) and scored (ATE after SE(3) alignment).
SlamTrajectoryReport reportSlamTrajectory(const SlamRunner& slam);

/// The whole SLAM run over a frame source (fa slam, and --poses slam-final): every frame
/// tracked in order, loop closures noted, progress shown; the frames are in slam.frames().
void runSlamPass(FrameSource& source, SlamRunner& slam, bool progress);
/// The final trajectory's pose of every frame the SLAM tracked, per dataset index (sized
/// dataset_size; nullopt for frames lost or not seen).
std::vector<std::optional<Transform>> finalSlamPoses(const SlamRunner& slam, std::size_t dataset_size);

}  // namespace fa::pipeline
