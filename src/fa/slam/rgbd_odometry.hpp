#pragma once
// The SLAM frontend, RGB-D version (system.md step 1; issue 6): frame-to-keyframe visual
// odometry with OpenCV's ORB features.
//
// Per frame: ORB keypoints and descriptors; matches to the current keyframe's keypoints that
// have a depth (brute-force Hamming, two nearest neighbours, Lowe's ratio test); the pose from
// 3-D (keyframe) to 2-D (this frame) correspondences by PnP RANSAC (cv::solvePnPRansac with
// EPnP hypotheses, then Levenberg-Marquardt refinement on the inliers). A frame
// becomes the new keyframe when the inliers fall below keyframe_overlap of the keyframe's
// points (the reference's keypoint-overlap rule, reference-notes.md "Submaps and SLAM").
// When fewer than trust_inliers survive (a weakly textured scene, a fast turn), the depth
// fallback (depth_fallback, on by default) registers this frame to the previous one by
// multi-scale RGB-D ICP (point-to-plane plus photometric; OpenCV contrib's
// cv::rgbd::RgbdICPOdometry), started from the weak PnP estimate when RANSAC found one, else
// from no motion and from the prediction; it is accepted when the registered depth agrees with
// the previous frame's over at least icp_min_overlap of the pixels, the agreeing surfaces are
// not one plane (icp_min_constraint), and, with an IMU, it agrees with the gyroscope's rotation
// and the IMU's predicted translation (icp_max_gyro_deviation, icp_max_imu_deviation). The frame is then tracked
// (OdometryResult::depth_tracked) and starts a keyframe without feature links; when the
// registration is refused, a PnP pose with at least min_inliers is kept. The features stay
// the default: ICP runs only where PnP is weak, and only after a tracked frame.
// With a gyroscope, a PnP pose whose rotation since the previous frame is further than
// pnp_max_gyro_deviation from the gyroscope's is refused like a failed one: a few inliers on
// one textured patch can fit a pose tilted by tens of degrees (a SLAM mission: 27 degrees
// after a 0.4 s loss, kept by the map from then on, the MAV flown into the floor).
// Tracking is lost when both fail: the frame is reported as lost, its pose is a
// constant-velocity prediction (not to be integrated into a map), and it starts a new
// keyframe so that tracking can resume.
//
// The backend (keyframe pose graph, loop closure) is RgbdSlam (rgbd_slam.hpp); this class
// alone drifts.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/rgbd.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/transform.hpp"

namespace fa::slam {

struct OdometryConfig {
  std::string input = "rgbd";     ///< rgbd (the dataset's depth) or stereo (depth from the stereo pair, StereoDepth)
  int features = 1000;            ///< ORB keypoints per frame
  int fast_threshold = 7;         ///< ORB's FAST corner threshold (intensity levels); lower finds corners on faint texture
  double ratio = 0.8;             ///< Lowe's ratio of the best to the second-best match distance
  double ransac_px = 3.0;         ///< px, PnP RANSAC inlier reprojection error
  int ransac_iterations = 300;    ///< PnP RANSAC iterations
  int min_inliers = 25;           ///< fewer inliers: tracking lost (unless the depth fallback registers the frame)
  int trust_inliers = 50;         ///< with the depth fallback, fewer PnP inliers only seed its registration
  int max_dead_reckoning = 20;   ///< frames: with a gyroscope, a loss dead-reckons the translation (IMU, else the last velocity) this long
  double keyframe_overlap = 0.3;  ///< new keyframe when inliers / keyframe points drop below this (0.55 gave a keyframe almost every frame at 10 fps)
  double min_depth = 0.3;         ///< m, nearest keypoint depth used
  double max_depth = 6.0;         ///< m, farthest keypoint depth used
  bool depth_fallback = true;     ///< where PnP is weak or fails, register the frame to the previous one (RGB-D ICP)
  int icp_levels = 4;             ///< ICP image pyramid levels
  int icp_iterations = 10;        ///< ICP iterations at the finest level; each coarser level adds as many
  double icp_points = 0.1;        ///< fraction of the pixels ICP uses per level
  double icp_max_depth_diff = 0.1;   ///< m, largest point-to-plane distance of an ICP correspondence (and of the overlap check; KinectFusion's 0.1 m)
  double icp_max_translation = 0.5;  ///< m, larger ICP motions between two frames are refused
  double icp_max_rotation = 30;      ///< deg, larger ICP rotations between two frames are refused
  double icp_min_overlap = 0.5;      ///< fraction of this frame's valid depth pixels that must agree with the previous frame's
  double icp_min_constraint = 0.03;  ///< smallest eigenvalue / trace of the agreeing normals' scatter (0: a single plane, degenerate)
  double icp_max_gyro_deviation = 2.0;  ///< deg: with a gyroscope, a registration rotating further from its rotation is refused
  double icp_max_imu_deviation = 0.05;  ///< m: with the IMU's predicted translation, a registration further from it is refused
  double pnp_max_gyro_deviation = 5.0;  ///< deg: with a gyroscope, a PnP pose rotating further from its rotation is refused (0: off)

  template <class V>
  void visit(V&& v) {
    v("input", input, "", "rgbd (the dataset's depth) or stereo (depth from the rectified stereo pair by SGBM)");
    v("features", features, "", "ORB keypoints per frame");
    v("fast_threshold", fast_threshold, "", "FAST corner threshold of ORB (lower: more corners on faint texture)");
    v("ratio", ratio, "", "Lowe's ratio test of the two nearest matches");
    v("ransac_px", ransac_px, "px", "PnP RANSAC inlier reprojection error");
    v("ransac_iterations", ransac_iterations, "", "PnP RANSAC iterations");
    v("min_inliers", min_inliers, "", "fewer PnP inliers: tracking lost (unless the depth fallback registers the frame)");
    v("trust_inliers", trust_inliers, "", "with the depth fallback, a PnP pose with fewer inliers only seeds the registration (kept when it fails)");
    v("max_dead_reckoning", max_dead_reckoning, "frames", "with a gyroscope, lost frames dead-reckon the translation (IMU, else the last velocity) this many frames");
    v("keyframe_overlap", keyframe_overlap, "", "inlier fraction of the keyframe's points below which a new keyframe starts");
    v("min_depth", min_depth, "m", "nearest keypoint depth used");
    v("max_depth", max_depth, "m", "farthest keypoint depth used (and the depth fallback's farthest point)");
    v("depth_fallback", depth_fallback, "", "where PnP is weak or fails, register the frame to the previous one (RGB-D ICP)");
    v("icp_levels", icp_levels, "", "ICP image pyramid levels");
    v("icp_iterations", icp_iterations, "", "ICP iterations at the finest level (level l: (l + 1) times this)");
    v("icp_points", icp_points, "", "fraction of the pixels ICP uses per level");
    v("icp_max_depth_diff", icp_max_depth_diff, "m", "largest ICP correspondence distance (and of the overlap check)");
    v("icp_max_translation", icp_max_translation, "m", "larger ICP translations between two frames are refused");
    v("icp_max_rotation", icp_max_rotation, "deg", "larger ICP rotations between two frames are refused");
    v("icp_min_overlap", icp_min_overlap, "", "fraction of the frame's depth pixels that must agree with the previous frame's after ICP");
    v("icp_max_gyro_deviation", icp_max_gyro_deviation, "deg", "with a gyroscope, a registration whose rotation differs from the gyroscope's by more is refused");
    v("icp_max_imu_deviation", icp_max_imu_deviation, "m", "with the IMU's predicted translation, a registration further from it is refused");
    v("pnp_max_gyro_deviation", pnp_max_gyro_deviation, "deg", "with a gyroscope, a PnP pose rotating further from its rotation since the previous frame is refused (0: off)");
    v("icp_min_constraint", icp_min_constraint, "", "smallest eigenvalue / trace of the normals' scatter: below, the surfaces (one wall) leave ICP free to slide, refused");
  }
  void validate() const;
};

struct OdometryResult {
  Transform T_WC = Transform::Identity();  ///< W = the first frame's camera
  bool tracked = true;                     ///< false: lost (pose predicted only)
  bool keyframe = false;                   ///< this frame started a keyframe
  bool depth_tracked = false;              ///< tracked by the depth fallback (ICP to the previous frame), not by features
  double overlap = 0;                      ///< depth fallback: fraction of the depth pixels that agree after ICP (0: not run)
  bool gyro_refused = false;               ///< the PnP pose rotated away from the gyroscope's rotation and was refused
  std::uint64_t keyframe_id = 0;           ///< the keyframe this frame is tracked against (or starts)
  int matches = 0, inliers = 0;
  double ms = 0;                           ///< frontend time
};

class RgbdOdometry {
 public:
  RgbdOdometry(const OdometryConfig& cfg, const PinholeCamera& cam);
  /// colour CV_8UC3 (registered to depth), depth CV_32FC1 metres.
  OdometryResult track(const cv::Mat& colour, const cv::Mat& depth);
  /// The same with the camera's rotation since the previous frame measured by a gyroscope
  /// (R_prev_curr: C_prev <- C_curr) and, when given, its translation predicted by the IMU
  /// (t_prev_curr, in C_prev). It matters for lost frames (PnP starts from no guess): their
  /// pose, and that of the keyframe started after a loss (a textureless wall, a fast turn), is
  /// dead-reckoned, the rotation by the gyroscope and the translation by the IMU (else at the
  /// last velocity) for at most max_dead_reckoning frames (then the translation stops: the
  /// error of dead reckoning grows with the square of the time), instead of being frozen at the
  /// last tracked pose.
  OdometryResult track(const cv::Mat& colour, const cv::Mat& depth, const Mat3* R_prev_curr, const Vec3* t_prev_curr = nullptr);
  std::uint64_t keyframes() const { return next_keyframe_id_; }
  /// PnP poses refused for rotating away from the gyroscope (pnp_max_gyro_deviation).
  std::size_t gyroRefused() const { return gyro_refused_; }

  // The current keyframe, for the backend (loop detection): its id, pose estimate, and its
  // keypoints that have a depth, as points in its camera frame with their descriptors.
  std::uint64_t keyframeId() const { return keyframe_id_; }
  const Transform& keyframePose() const { return T_WK_; }
  const std::vector<cv::Point3f>& keyframePoints() const { return kf_points_K_; }
  const cv::Mat& keyframeDescriptors() const { return kf_descriptors_; }
  /// For a keyframe started by a tracked frame: pairs (point index in the previous keyframe,
  /// point index in this one) of PnP inliers, the same scene point seen by both; empty for
  /// the first keyframe and after a loss. linkedKeyframeId() is that previous keyframe.
  const std::vector<std::pair<int, int>>& keyframeLinks() const { return links_; }
  std::uint64_t linkedKeyframeId() const { return linked_keyframe_id_; }
  /// The backend moved the current keyframe to T_WK (after an optimisation): the frontend
  /// continues from there (its last pose moves with the keyframe, the velocity is kept).
  void correctKeyframePose(const Transform& T_WK);

 private:
  /// `link`: the frame was tracked by PnP against the keyframe (its inliers link the two).
  void startKeyframe(const cv::Mat& depth, const Transform& T_WC, bool link);
  /// The depth fallback: this frame's pose relative to the previous frame's (C_prev <- C)
  /// from ICP started at `guess`; false when ICP fails or the overlap or degeneracy check
  /// refuses it.
  bool registerDepth(const cv::Mat& depth, const Transform& guess, Transform& T_prev_curr, double& overlap, double& score);
  /// Fraction of the valid pixels of `depth` (on a grid) that, moved by T_prev_curr, land on
  /// the previous frame's depth within icp_max_depth_diff.
  /// `score`: the mean agreement per valid pixel, weighted by closeness in depth and intensity.
  /// `constraint`: the smallest eigenvalue over the trace of the agreeing pixels' normal
  /// scatter (0 for a single plane, along which ICP slides freely).
  double depthOverlap(const cv::Mat& depth, const Transform& T_prev_curr, double& score, double& constraint) const;

  OdometryConfig cfg_;
  PinholeCamera cam_;
  cv::Mat K_;
  cv::Ptr<cv::ORB> orb_;
  cv::BFMatcher matcher_{cv::NORM_HAMMING};
  // The keyframe: its keypoints with depth, as points in its camera frame, and descriptors.
  std::vector<cv::Point3f> kf_points_K_;
  cv::Mat kf_descriptors_;
  Transform T_WK_ = Transform::Identity();
  std::uint64_t keyframe_id_ = 0, next_keyframe_id_ = 0;
  bool initialised_ = false;
  Transform T_WC_prev_ = Transform::Identity(), T_prev_curr_ = Transform::Identity();  // constant velocity
  // Scratch, kept between frames.
  cv::Mat gray_, gray_prev_, descriptors_;
  std::vector<cv::KeyPoint> keypoints_;
  std::vector<std::vector<cv::DMatch>> knn_;
  std::vector<cv::Point3f> object_, inlier_object_;
  std::vector<cv::Point2f> image_, inlier_image_;
  std::vector<int> inliers_;
  std::vector<int> match_keypoint_, match_point_;  // per match: keypoint of this frame, keyframe point
  std::vector<int> point_of_keypoint_;             // keypoint -> keyframe point index (-1: no depth)
  std::vector<std::pair<int, int>> links_;
  std::vector<std::uint8_t> linked_;  // scratch: previous points already linked
  std::size_t kf_points_prev_ = 0;
  std::uint64_t linked_keyframe_id_ = 0;
  int lost_streak_ = 0;  // consecutive lost frames
  std::size_t gyro_refused_ = 0;
  // The depth fallback: OpenCV's ICP odometry and the previous frame's depth (kept, reused).
  cv::Ptr<cv::rgbd::RgbdICPOdometry> icp_;
  std::vector<Transform> guesses_;
  cv::Mat prev_depth_, icp_Rt_, icp_init_;
};

}  // namespace fa::slam
