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
// Tracking is lost when fewer than min_inliers survive: the frame is reported as lost, its
// pose is a constant-velocity prediction (not to be integrated into a map), and it starts
// a new keyframe so that tracking can resume.
//
// The backend (keyframe pose graph, loop closure) is RgbdSlam (rgbd_slam.hpp); this class
// alone drifts.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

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
  int min_inliers = 25;           ///< fewer inliers: tracking lost
  int max_dead_reckoning = 20;   ///< frames: with a gyroscope, a loss dead-reckons the translation (IMU, else the last velocity) this long
  double keyframe_overlap = 0.3;  ///< new keyframe when inliers / keyframe points drop below this (0.55 gave a keyframe almost every frame at 10 fps)
  double min_depth = 0.3;         ///< m, nearest keypoint depth used
  double max_depth = 6.0;         ///< m, farthest keypoint depth used

  template <class V>
  void visit(V&& v) {
    v("input", input, "", "rgbd (the dataset's depth) or stereo (depth from the rectified stereo pair by SGBM)");
    v("features", features, "", "ORB keypoints per frame");
    v("fast_threshold", fast_threshold, "", "FAST corner threshold of ORB (lower: more corners on faint texture)");
    v("ratio", ratio, "", "Lowe's ratio test of the two nearest matches");
    v("ransac_px", ransac_px, "px", "PnP RANSAC inlier reprojection error");
    v("ransac_iterations", ransac_iterations, "", "PnP RANSAC iterations");
    v("min_inliers", min_inliers, "", "fewer PnP inliers: tracking lost");
    v("max_dead_reckoning", max_dead_reckoning, "frames", "with a gyroscope, lost frames dead-reckon the translation (IMU, else the last velocity) this many frames");
    v("keyframe_overlap", keyframe_overlap, "", "inlier fraction of the keyframe's points below which a new keyframe starts");
    v("min_depth", min_depth, "m", "nearest keypoint depth used");
    v("max_depth", max_depth, "m", "farthest keypoint depth used");
  }
  void validate() const;
};

struct OdometryResult {
  Transform T_WC = Transform::Identity();  ///< W = the first frame's camera
  bool tracked = true;                     ///< false: lost (pose predicted only)
  bool keyframe = false;                   ///< this frame started a keyframe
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
  void startKeyframe(const cv::Mat& depth, const Transform& T_WC, bool tracked);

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
  cv::Mat gray_, descriptors_;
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
};

}  // namespace fa::slam
