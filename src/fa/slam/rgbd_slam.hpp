#pragma once
// RGB-D SLAM (system.md step 1; issue 6): the frontend (RgbdOdometry) plus a backend that
// keeps every keyframe in a pose graph, detects loop closures and optimises the graph.
//
// Per new keyframe (the backend runs only then):
// 1. a node for it, with an odometry edge from the previous keyframe: the relative pose of the
//    two frontend estimates (weak when the keyframe was started after a tracking loss);
// 2. loop detection: the keyframe's descriptors query the KeyframeDatabase for the
//    best-voted keyframes at least min_separation keyframes older (unless a loop was accepted
//    less than cooldown keyframes ago: that place is constrained already); each candidate is verified
//    geometrically (ratio-tested matches of the two keyframes' descriptors, the candidate's
//    3-D points against this keyframe's pixels, PnP RANSAC, at least min_inliers inliers and
//    a consistent inlier ratio); a verified candidate adds a loop edge;
// 3. after a loop edge, the whole graph is optimised (PoseGraph, Ceres); every keyframe pose
//    that changed is published (SlamResult::updated) and the frontend continues from the
//    corrected pose of its keyframe.
// Every frame keeps its pose relative to its keyframe, T_KC, so the whole trajectory follows
// the optimised keyframes (trajectory()).
//
// Before loop detection, a local bundle adjustment (Ceres) refines the newest `ba.window`
// keyframes and the landmarks they share: a landmark is a keyframe point linked to the
// previous keyframe's point by a PnP inlier match (tracked over consecutive keyframes); its
// residuals in each observing keyframe are the reprojection error (pixel_sigma) and the
// depth error (RGB-D, depth_sigma per metre), under a Huber loss. The oldest keyframe of the
// window is held fixed; the refined poses and the window's odometry edges go back to the
// pose graph, and the moved keyframes are published like an optimisation's.
//
// With IMU data (addImu, and track() given the frame's timestamp), the window also holds one
// IMU factor per pair of consecutive keyframes (imu_preintegration.hpp), with biases shared
// by the window (priors tie them to the previous window's estimates):
// * until the inertial initialisation, the gyroscope factor only: the preintegrated rotation
//   against the keyframes' relative rotation;
// * the inertial initialisation, once imu.init_keyframes consecutive tracked keyframes span
//   imu.init_time: gravity in W and the keyframes' velocities by linear least squares on their
//   (metric) poses, refused when |g| comes out far from imu.gravity;
// * after it, the full factor (rotation, velocity, position; Forster et al. 2017, equation
//   (45)) with a velocity per keyframe, the accelerometer bias and gravity (its direction
//   refined per window around the previous estimate: the window's oldest keyframe is held
//   fixed with the visual estimate's rotation drift, and the IMU needs gravity relative to
//   the keyframes).
//   The frontend is then given the IMU's whole predicted motion, so a tracking loss is
//   dead-reckoned by the IMU (for at most slam.max_dead_reckoning frames).
//
// After a tracking loss, the first loop.relocalise_keyframes keyframes are verified against
// the newest keyframes before the loss (with all their features); a match is an edge across
// the loss (a loop edge, with its robust loss) and the graph is optimised as after a loop.
//
// Not here: the pose graph has no IMU edges (its optimisation after a loop closure rotates
// the velocities with their keyframes), and no global roll and pitch correction from gravity.
#include <cstdint>
#include <map>
#include <set>
#include <vector>

#include "fa/slam/imu_preintegration.hpp"
#include "fa/slam/keyframe_database.hpp"
#include "fa/slam/pose_graph.hpp"
#include "fa/slam/rgbd_odometry.hpp"

namespace fa::slam {

struct LoopClosureConfig {
  bool enabled = true;          ///< detect loops and optimise the pose graph
  int min_separation = 30;      ///< keyframes between a keyframe and its loop candidates
  int candidates = 2;           ///< best-voted keyframes verified per new keyframe
  double relative_score = 0.5;  ///< candidates below this fraction of the best score are not verified
  int cooldown = 5;             ///< keyframes without loop detection after an accepted loop
  int ransac_iterations = 100;  ///< PnP RANSAC iterations of the verification
  int verify_features = 300;    ///< at most this many of the keyframe's features (evenly spaced) are matched in a verification
  double min_score = 0.05;      ///< fraction of a keyframe's descriptors that must vote for a candidate
  double ratio = 0.8;           ///< Lowe's ratio of the verification matches
  int min_inliers = 40;         ///< PnP inliers that accept a loop
  double min_inlier_ratio = 0.3;  ///< inliers / ratio-tested matches that accept a loop
  double ransac_px = 3.0;       ///< px, PnP RANSAC inlier reprojection error of the verification
  double odom_sigma_t = 0.01;   ///< m, odometry edge translation sigma
  double odom_sigma_r = 0.005;  ///< rad, odometry edge rotation sigma
  double loop_sigma_t = 0.02;   ///< m, loop edge translation sigma
  double loop_sigma_r = 0.01;   ///< rad, loop edge rotation sigma
  double lost_sigma_scale = 100;  ///< odometry sigmas times this for a keyframe started after a loss
  int iterations = 50;          ///< Ceres iterations per optimisation
  /// Relocalisation: the first keyframes after a tracking loss are verified (as loop
  /// candidates are) against the last keyframes before it; a match adds an edge across the
  /// loss and the graph is optimised.
  int relocalise_keyframes = 3;  ///< keyframes after a loss that try it (0: off)
  int relocalise_candidates = 2; ///< newest keyframes before the loss each one is verified against (with all its features)

  template <class V>
  void visit(V&& v) {
    v("enabled", enabled, "", "detect loop closures and optimise the keyframe pose graph");
    v("min_separation", min_separation, "keyframes", "keyframes between a keyframe and its loop candidates");
    v("candidates", candidates, "", "best-voted keyframes verified per new keyframe");
    v("relative_score", relative_score, "", "candidates below this fraction of the best score are not verified");
    v("cooldown", cooldown, "keyframes", "keyframes without loop detection after an accepted loop");
    v("ransac_iterations", ransac_iterations, "", "PnP RANSAC iterations of the verification");
    v("verify_features", verify_features, "", "features of the new keyframe matched in a verification (evenly spaced)");
    v("min_score", min_score, "", "fraction of the descriptors that must vote for a candidate");
    v("ratio", ratio, "", "Lowe's ratio of the verification matches");
    v("min_inliers", min_inliers, "", "PnP inliers that accept a loop");
    v("min_inlier_ratio", min_inlier_ratio, "", "PnP inliers / matches that accept a loop");
    v("ransac_px", ransac_px, "px", "PnP RANSAC inlier error of the verification");
    v("odom_sigma_t", odom_sigma_t, "m", "odometry edge translation sigma");
    v("odom_sigma_r", odom_sigma_r, "rad", "odometry edge rotation sigma");
    v("loop_sigma_t", loop_sigma_t, "m", "loop edge translation sigma");
    v("loop_sigma_r", loop_sigma_r, "rad", "loop edge rotation sigma");
    v("lost_sigma_scale", lost_sigma_scale, "", "odometry sigmas scale after a tracking loss");
    v("iterations", iterations, "", "Ceres iterations per pose-graph optimisation");
    v("relocalise_keyframes", relocalise_keyframes, "keyframes", "keyframes after a tracking loss that try to relocalise against the keyframes before it (0: off)");
    v("relocalise_candidates", relocalise_candidates, "keyframes", "newest keyframes before a loss each of those is verified against");
  }
  void validate() const;
};

/// The local (sliding-window) bundle adjustment run at each new keyframe.
struct BundleAdjustmentConfig {
  bool enabled = true;        ///< refine the newest keyframes and their landmarks
  int window = 5;             ///< keyframes in the window (the oldest is held fixed)
  int iterations = 5;         ///< Levenberg-Marquardt iterations per keyframe
  double pixel_sigma = 1.0;   ///< px, reprojection residual sigma
  double depth_sigma = 0.02;  ///< m per m of depth, depth residual sigma (RGB-D; Kinect-like noise and misregistration)
  double huber = 2.0;         ///< Huber loss threshold, in sigmas

  template <class V>
  void visit(V&& v) {
    v("enabled", enabled, "", "local bundle adjustment over the newest keyframes");
    v("window", window, "keyframes", "keyframes in the window (the oldest held fixed)");
    v("iterations", iterations, "", "Levenberg-Marquardt iterations per keyframe");
    v("pixel_sigma", pixel_sigma, "px", "reprojection residual sigma");
    v("depth_sigma", depth_sigma, "m/m", "depth residual sigma per metre of depth");
    v("huber", huber, "sigmas", "Huber loss threshold");
  }
  void validate() const;
};

/// The IMU factors of the bundle adjustment (used when IMU samples are given).
struct ImuConfig {
  bool enabled = true;           ///< use the dataset's IMU samples when it has them
  bool accelerometer = true;     ///< after the inertial initialisation, full factors (else gyroscope factors only)
  double gyr_noise = 1.7e-4;     ///< rad/s/sqrt(Hz), gyroscope white noise density
  double acc_noise = 2.0e-3;     ///< m/s^2/sqrt(Hz), accelerometer white noise density
  double gyr_bias_prior = 1e-3;  ///< rad/s, sigma of the window's gyroscope bias around the previous estimate
  double acc_bias_prior = 5e-3;  ///< m/s^2, sigma of the window's accelerometer bias around the previous estimate
  double min_sigma = 2e-4;       ///< rad, floor of a factor's rotation sigma (unmodelled timing and extrinsic errors)
  double min_sigma_v = 1e-3;     ///< m/s, added in quadrature to a full factor's velocity sigma
  double min_sigma_p = 5e-4;     ///< m, added in quadrature to a full factor's position sigma
  double max_gap = 0.05;         ///< s, longest stretch without IMU samples an IMU factor or prediction may bridge
  double gravity = 9.81;         ///< m/s^2, the local gravity magnitude
  double gravity_prior = 1e-3;   ///< rad, sigma of the window's gravity direction around the previous estimate
  int init_keyframes = 10;       ///< consecutive tracked keyframes the inertial initialisation uses
  double init_time = 2.0;        ///< s, the least time those keyframes must span
  double init_max_gravity_error = 0.1;  ///< fraction: the initialisation is refused when the estimated |g| is further from gravity

  template <class V>
  void visit(V&& v) {
    v("enabled", enabled, "", "IMU factors in the bundle adjustment when the dataset has IMU samples");
    v("accelerometer", accelerometer, "", "full (accelerometer) factors after the inertial initialisation; false: gyroscope only");
    v("gyr_noise", gyr_noise, "rad/s/sqrt(Hz)", "gyroscope white noise density");
    v("acc_noise", acc_noise, "m/s^2/sqrt(Hz)", "accelerometer white noise density");
    v("gyr_bias_prior", gyr_bias_prior, "rad/s", "sigma of the window's gyroscope bias around the previous estimate");
    v("acc_bias_prior", acc_bias_prior, "m/s^2", "sigma of the window's accelerometer bias around the previous estimate");
    v("min_sigma", min_sigma, "rad", "floor of an IMU factor's rotation sigma");
    v("min_sigma_v", min_sigma_v, "m/s", "added in quadrature to a full factor's velocity sigma");
    v("min_sigma_p", min_sigma_p, "m", "added in quadrature to a full factor's position sigma");
    v("max_gap", max_gap, "s", "longest stretch without IMU samples that a factor or a prediction may bridge");
    v("gravity", gravity, "m/s^2", "local gravity magnitude");
    v("gravity_prior", gravity_prior, "rad", "sigma of the window's gravity direction around the previous estimate");
    v("init_keyframes", init_keyframes, "keyframes", "consecutive tracked keyframes of the inertial initialisation");
    v("init_time", init_time, "s", "least time those keyframes span");
    v("init_max_gravity_error", init_max_gravity_error, "", "refuse the initialisation when |g| is off by more than this fraction");
  }
  void validate() const;
};

struct LoopClosure {
  std::uint64_t from = 0, to = 0;  ///< the old keyframe and the new one
  int matches = 0, inliers = 0;
};

struct SlamResult {
  OdometryResult odometry;                 ///< the frontend's result (its T_WC before any correction)
  Transform T_WC = Transform::Identity();  ///< this frame's pose after the backend
  std::uint64_t keyframe_id = 0;           ///< the frame's keyframe
  Transform T_WK = Transform::Identity();  ///< its current pose
  bool loop_closed = false;
  std::vector<LoopClosure> loops;          ///< accepted this frame (a relocalisation across a loss included)
  bool relocalised = false;                ///< this frame's keyframe was relocalised across a loss
  /// Keyframe poses changed by an optimisation this frame (empty when none ran).
  std::map<std::uint64_t, Transform> updated;
  double frontend_ms = 0, backend_ms = 0;
  double optimise_ms = 0;  ///< of backend_ms, the pose-graph optimisation (0 when none ran)
  double ba_ms = 0;        ///< of backend_ms, the local bundle adjustment (0 when none ran)
  int optimise_iterations = 0;
};

class RgbdSlam {
 public:
  RgbdSlam(const OdometryConfig& odometry, const LoopClosureConfig& loop, const PinholeCamera& cam,
           const BundleAdjustmentConfig& ba = {}, const ImuConfig& imu = {});
  /// colour CV_8UC3 (registered to depth), depth CV_32FC1 metres.
  SlamResult track(const cv::Mat& colour, const cv::Mat& depth);
  /// The same for a frame taken at `timestamp` (s, the IMU's clock): with IMU samples given
  /// up to that time, a new keyframe gets an IMU factor to the previous one.
  SlamResult track(const cv::Mat& colour, const cv::Mat& depth, double timestamp);

  /// The IMU's pose relative to the camera (p_S = T_SC p_C).
  void setImuExtrinsics(const Transform& T_SC) { R_SC_ = T_SC.linear(), T_CS_ = T_SC.inverse(); }
  /// One IMU sample (in time order). Ignored when imu.enabled is false.
  void addImu(const ImuSample& s);
  /// The current gyroscope bias estimate (rad/s; zero without IMU).
  const Vec3& gyroBias() const { return gyr_bias_; }
  /// Keyframes relocalised across a tracking loss so far.
  std::size_t relocalisations() const { return relocalisations_; }
  /// Gyroscope-only factors used by the bundle adjustments so far.
  std::size_t gyroFactors() const { return gyro_factors_; }
  /// Full (accelerometer) factors used by the bundle adjustments so far.
  std::size_t imuFactors() const { return imu_factors_; }
  /// The current accelerometer bias estimate (m/s^2; zero before the inertial initialisation).
  const Vec3& accBias() const { return acc_bias_; }
  /// The inertial initialisation: done once, at keyframe initKeyframe(), with gravity in W.
  bool inertialInitialised() const { return inertial_; }
  const Vec3& gravityW() const { return g_W_; }
  std::uint64_t initKeyframe() const { return init_keyframe_; }
  const InertialInit& initResult() const { return init_; }

  /// Every frame so far: its keyframe's current pose times its T_KC.
  std::vector<Transform> trajectory() const;
  std::size_t keyframes() const { return graph_.size(); }
  const std::vector<LoopClosure>& loops() const { return loops_; }
  const PoseGraph& graph() const { return graph_; }

 private:
  struct Keyframe {
    std::uint64_t id = 0;
    std::vector<cv::Point3f> points_K;
    std::vector<cv::Point2f> pixels;
    cv::Mat descriptors;
  };
  /// Geometric verification of a candidate keyframe with at most max_features of the
  /// query's features (0: loop.verify_features).
  bool verify(const Keyframe& query, const Keyframe& candidate, Transform& T_candidate_query, LoopClosure& lc, int max_features = 0);
  /// Refines the window's keyframes (all but the oldest) and the landmarks seen by two or
  /// more of them; writes the poses and the window's odometry edges back to the graph.
  /// Returns the keyframes it moved.
  std::map<std::uint64_t, Transform> bundleAdjust();

  BundleAdjustmentConfig ba_;
  ImuConfig imu_cfg_;
  int max_dead_reckoning_ = 0;             // the frontend's limit, frames
  int lost_streak_ = 0;                    // consecutive lost frames at the newest keyframe
  /// The preintegration spans its interval with samples (no dropout longer than imu.max_gap).
  bool covers(const ImuPreintegration& p) const { return p.samples > 0 && p.dt() > 1e-6 && p.max_gap <= imu_cfg_.max_gap; }
  std::vector<ImuSample> imu_;             // samples since a little before the previous keyframe
  Mat3 R_SC_ = Mat3::Identity();
  Transform T_CS_ = Transform::Identity();
  Vec3 gyr_bias_ = Vec3::Zero(), acc_bias_ = Vec3::Zero();
  std::size_t gyro_factors_ = 0, imu_factors_ = 0;
  bool inertial_ = false;                  // gravity and velocities initialised
  Vec3 g_W_ = Vec3::Zero();
  std::uint64_t init_keyframe_ = 0;
  InertialInit init_;
  std::map<std::uint64_t, Vec3> velocity_;  // per keyframe: the velocity of S in W (after the initialisation)
  std::set<std::uint64_t> lost_keyframes_;  // keyframes started by a lost frame (their poses are dead-reckoned)
  // The IMU state of the previous frame (after the initialisation), for the frontend's prediction.
  bool has_frame_state_ = false;
  ImuState frame_state_;
  /// Tries the inertial initialisation on the chain of keyframes ending at kf.
  void tryInertialInit(std::uint64_t kf);
  /// The IMU state of keyframe id (its graph pose, its velocity).
  ImuState keyframeState(std::uint64_t id) const;
  double frame_time_ = -1;                 // timestamp of the frame being tracked (< 0: none)
  double previous_frame_time_ = -1;        // timestamp of the previous frame (< 0: none)
  std::map<std::uint64_t, double> keyframe_time_;
  /// Per keyframe: the IMU preintegration from the previous keyframe, `from` (when both have
  /// times and the samples cover the interval).
  struct ImuLink {
    std::uint64_t from = 0;
    ImuPreintegration p;
  };
  std::map<std::uint64_t, ImuLink> imu_link_;
  std::vector<std::uint64_t> window_;  // the newest keyframes, oldest first
  /// Per keyframe, per point: its landmark (a scene point tracked over keyframes), -1 = none.
  std::map<std::uint64_t, std::vector<int>> landmark_of_;
  int next_landmark_ = 0;

  LoopClosureConfig cfg_;
  PinholeCamera cam_;
  cv::Mat K_;
  RgbdOdometry odometry_;
  PoseGraph graph_;
  KeyframeDatabase database_;
  std::map<std::uint64_t, Keyframe> keyframes_;
  std::vector<LoopClosure> loops_;
  bool has_previous_ = false;
  std::uint64_t last_loop_keyframe_ = 0;
  bool any_loop_ = false;
  std::uint64_t previous_id_ = 0;
  std::vector<std::uint64_t> before_loss_;  // the newest keyframes before the last loss (relocalisation candidates)
  std::vector<std::uint64_t> tracked_keyframes_;  // the newest keyframes started by tracked frames
  int relocalise_left_ = 0;                 // keyframes that may still try to relocalise
  std::size_t relocalisations_ = 0;
  Transform previous_T_WK_ = Transform::Identity();  // the frontend's estimate of the previous keyframe
  struct FramePose {
    std::uint64_t keyframe_id;
    Transform T_KC;
  };
  std::vector<FramePose> frames_;
  cv::BFMatcher matcher_{cv::NORM_HAMMING};
  std::vector<std::vector<cv::DMatch>> knn_;
  cv::Mat query_descriptors_;
  std::vector<int> query_rows_;
};

}  // namespace fa::slam
