#include "fa/slam/rgbd_odometry.hpp"

#include <chrono>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

namespace fa::slam {

void OdometryConfig::validate() const {
  if (input != "rgbd" && input != "stereo") throw std::invalid_argument("slam.input must be rgbd or stereo");
  if (features < 50) throw std::invalid_argument("slam.features must be at least 50");
  if (fast_threshold < 1 || fast_threshold > 255) throw std::invalid_argument("slam.fast_threshold must be in [1, 255]");
  if (!(ratio > 0 && ratio <= 1)) throw std::invalid_argument("slam.ratio must be in (0, 1]");
  if (!(ransac_px > 0)) throw std::invalid_argument("slam.ransac_px must be positive");
  if (ransac_iterations < 1) throw std::invalid_argument("slam.ransac_iterations must be positive");
  if (min_inliers < 6) throw std::invalid_argument("slam.min_inliers must be at least 6 (PnP)");
  if (!(keyframe_overlap > 0 && keyframe_overlap < 1)) throw std::invalid_argument("slam.keyframe_overlap must be in (0, 1)");
  if (max_dead_reckoning < 0) throw std::invalid_argument("slam.max_dead_reckoning must be >= 0");
  if (!(min_depth > 0 && max_depth > min_depth)) throw std::invalid_argument("slam.min_depth / max_depth must satisfy 0 < min < max");
}

RgbdOdometry::RgbdOdometry(const OdometryConfig& cfg, const PinholeCamera& cam) : cfg_(cfg), cam_(cam) {
  cfg_.validate();
  if (!cam.valid()) throw std::invalid_argument("RgbdOdometry: invalid camera");
  K_ = (cv::Mat_<double>(3, 3) << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  orb_ = cv::ORB::create(cfg_.features, 1.2f, 8, 31, 0, 2, cv::ORB::HARRIS_SCORE, 31, cfg_.fast_threshold);
}

void RgbdOdometry::startKeyframe(const cv::Mat& depth, const Transform& T_WC, bool tracked) {
  kf_points_prev_ = kf_points_K_.size();  // the previous keyframe's points, which the links index
  kf_points_K_.clear();
  std::vector<int> keep;
  point_of_keypoint_.assign(keypoints_.size(), -1);
  for (std::size_t i = 0; i < keypoints_.size(); ++i) {
    const cv::Point2f& p = keypoints_[i].pt;
    const int u = int(std::lround(p.x)), v = int(std::lround(p.y));
    if (u < 0 || v < 0 || u >= depth.cols || v >= depth.rows) continue;
    const float z = depth.at<float>(v, u);
    if (!(z >= cfg_.min_depth && z <= cfg_.max_depth)) continue;
    kf_points_K_.emplace_back(float((p.x - cam_.cx) / cam_.fx * z), float((p.y - cam_.cy) / cam_.fy * z), z);
    point_of_keypoint_[i] = int(keep.size());
    keep.push_back(int(i));
  }
  kf_descriptors_.create(int(keep.size()), descriptors_.cols, descriptors_.type());
  for (std::size_t k = 0; k < keep.size(); ++k) descriptors_.row(keep[k]).copyTo(kf_descriptors_.row(int(k)));
  // The inlier matches to the previous keyframe whose keypoint has a depth: the same scene
  // point in both keyframes (the backend's landmark tracks).
  // One link per previous point: two keypoints (ORB fires on one corner at two pyramid
  // levels) may match the same point; the first is kept.
  links_.clear();
  if (tracked) {
    linked_.assign(kf_points_prev_, 0);
    for (int k : inliers_) {
      const int point = point_of_keypoint_[std::size_t(match_keypoint_[std::size_t(k)])];
      const int from = match_point_[std::size_t(k)];
      if (point < 0 || linked_[std::size_t(from)]) continue;
      linked_[std::size_t(from)] = 1;
      links_.emplace_back(from, point);
    }
  }
  linked_keyframe_id_ = keyframe_id_;
  T_WK_ = T_WC;
  keyframe_id_ = next_keyframe_id_++;
}

void RgbdOdometry::correctKeyframePose(const Transform& T_WK) {
  const Transform correction = T_WK * T_WK_.inverse();  // in W: old estimate -> new
  T_WK_ = T_WK;
  T_WC_prev_ = correction * T_WC_prev_;
}

OdometryResult RgbdOdometry::track(const cv::Mat& colour, const cv::Mat& depth) { return track(colour, depth, nullptr, nullptr); }

OdometryResult RgbdOdometry::track(const cv::Mat& colour, const cv::Mat& depth, const Mat3* R_prev_curr, const Vec3* t_prev_curr) {
  const auto t0 = std::chrono::steady_clock::now();
  if (colour.type() != CV_8UC3 || depth.type() != CV_32FC1 || colour.size() != depth.size() || depth.cols != cam_.width ||
      depth.rows != cam_.height)
    throw std::invalid_argument(fmt::format("RgbdOdometry::track: needs CV_8UC3 colour and CV_32FC1 depth of the camera's size "
                                            "{}x{} (got {}x{} and {}x{})",
                                            cam_.width, cam_.height, colour.cols, colour.rows, depth.cols, depth.rows));
  cv::cvtColor(colour, gray_, cv::COLOR_BGR2GRAY);
  orb_->detectAndCompute(gray_, cv::noArray(), keypoints_, descriptors_);
  OdometryResult r;
  auto finish = [&] {
    T_prev_curr_ = T_WC_prev_.inverse() * r.T_WC;
    lost_streak_ = r.tracked ? 0 : lost_streak_ + 1;
    // No velocity through a loss, unless dead reckoning with a gyroscope, and then not for long.
    if (!r.tracked && (!R_prev_curr || lost_streak_ > cfg_.max_dead_reckoning)) T_prev_curr_ = Transform::Identity();
    T_WC_prev_ = r.T_WC;
    r.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return r;
  };
  if (!initialised_) {
    initialised_ = true;
    startKeyframe(depth, Transform::Identity(), false);
    r.keyframe = true, r.keyframe_id = keyframe_id_;
    return finish();
  }
  Transform T_WC_pred = T_WC_prev_ * T_prev_curr_;  // constant velocity
  if (R_prev_curr) T_WC_pred.linear() = T_WC_prev_.linear() * *R_prev_curr;  // the gyroscope's rotation
  // The IMU's translation (velocity, gravity, accelerometer), through a loss not for long.
  if (R_prev_curr && t_prev_curr && lost_streak_ <= cfg_.max_dead_reckoning) T_WC_pred.translation() = T_WC_prev_ * *t_prev_curr;
  object_.clear(), image_.clear(), match_keypoint_.clear(), match_point_.clear();
  if (!kf_descriptors_.empty() && !descriptors_.empty()) {
    knn_.clear();  // knnMatch appends
    matcher_.knnMatch(descriptors_, kf_descriptors_, knn_, 2);
    for (const auto& m : knn_) {
      if (m.size() < 2 || m[0].distance >= cfg_.ratio * m[1].distance) continue;
      object_.push_back(kf_points_K_[std::size_t(m[0].trainIdx)]);
      match_keypoint_.push_back(m[0].queryIdx), match_point_.push_back(m[0].trainIdx);
      image_.push_back(keypoints_[std::size_t(m[0].queryIdx)].pt);
    }
  }
  r.matches = int(object_.size());
  r.keyframe_id = keyframe_id_;
  bool ok = r.matches >= cfg_.min_inliers;
  Transform T_CK = T_WC_pred.inverse() * T_WK_;
  if (ok) {
    // Hypotheses from EPnP on minimal sets (fast), then Levenberg-Marquardt on the inliers;
    // rvec / tvec map keyframe-camera points into this camera.
    cv::Mat R, rvec, tvec;
    ok = cv::solvePnPRansac(object_, image_, K_, cv::noArray(), rvec, tvec, false, cfg_.ransac_iterations, float(cfg_.ransac_px),
                            0.999, inliers_, cv::SOLVEPNP_EPNP);
    r.inliers = ok ? int(inliers_.size()) : 0;
    ok = ok && r.inliers >= cfg_.min_inliers;
    if (ok) {
      inlier_object_.clear(), inlier_image_.clear();
      for (int k : inliers_) inlier_object_.push_back(object_[std::size_t(k)]), inlier_image_.push_back(image_[std::size_t(k)]);
      cv::solvePnPRefineLM(inlier_object_, inlier_image_, K_, cv::noArray(), rvec, tvec);
    }
    if (ok) {
      cv::Rodrigues(rvec, R);
      Eigen::Matrix3d R_CK;
      Eigen::Vector3d t_CK;
      cv::cv2eigen(R, R_CK);
      cv::cv2eigen(tvec, t_CK);
      T_CK.linear() = R_CK;
      T_CK.translation() = t_CK;
    }
  }
  r.tracked = ok;
  r.T_WC = ok ? Transform(T_WK_ * T_CK.inverse()) : T_WC_pred;
  // A new keyframe when the overlap with the keyframe drops, or to resume after a loss.
  if (!ok || double(r.inliers) < cfg_.keyframe_overlap * double(kf_points_K_.size())) {
    startKeyframe(depth, r.T_WC, ok);
    r.keyframe = true, r.keyframe_id = keyframe_id_;
  }
  return finish();
}

}  // namespace fa::slam
