#include "fa/slam/rgbd_odometry.hpp"

#include <chrono>
#include <cmath>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <fmt/format.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>
#include <utility>

namespace fa::slam {

void OdometryConfig::validate() const {
  if (input != "rgbd" && input != "stereo") throw std::invalid_argument("slam.input must be rgbd or stereo");
  if (features < 50) throw std::invalid_argument("slam.features must be at least 50");
  if (fast_threshold < 1 || fast_threshold > 255) throw std::invalid_argument("slam.fast_threshold must be in [1, 255]");
  if (!(ratio > 0 && ratio <= 1)) throw std::invalid_argument("slam.ratio must be in (0, 1]");
  if (!(ransac_px > 0)) throw std::invalid_argument("slam.ransac_px must be positive");
  if (ransac_iterations < 1) throw std::invalid_argument("slam.ransac_iterations must be positive");
  if (min_inliers < 6) throw std::invalid_argument("slam.min_inliers must be at least 6 (PnP)");
  if (trust_inliers < min_inliers) throw std::invalid_argument("slam.trust_inliers must be at least slam.min_inliers");
  if (!(keyframe_overlap > 0 && keyframe_overlap < 1)) throw std::invalid_argument("slam.keyframe_overlap must be in (0, 1)");
  if (max_dead_reckoning < 0) throw std::invalid_argument("slam.max_dead_reckoning must be >= 0");
  if (!(min_depth > 0 && max_depth > min_depth)) throw std::invalid_argument("slam.min_depth / max_depth must satisfy 0 < min < max");
  if (icp_levels < 1 || icp_levels > 8) throw std::invalid_argument("slam.icp_levels must be in [1, 8]");
  if (icp_iterations < 1) throw std::invalid_argument("slam.icp_iterations must be positive");
  if (!(icp_points > 0 && icp_points <= 1)) throw std::invalid_argument("slam.icp_points must be in (0, 1]");
  if (!(icp_max_depth_diff > 0)) throw std::invalid_argument("slam.icp_max_depth_diff must be positive");
  if (!(icp_max_translation > 0)) throw std::invalid_argument("slam.icp_max_translation must be positive");
  if (!(icp_max_rotation > 0 && icp_max_rotation <= 180)) throw std::invalid_argument("slam.icp_max_rotation must be in (0, 180]");
  if (!(icp_min_overlap >= 0 && icp_min_overlap <= 1)) throw std::invalid_argument("slam.icp_min_overlap must be in [0, 1]");
  if (!(icp_max_gyro_deviation > 0)) throw std::invalid_argument("slam.icp_max_gyro_deviation must be positive");
  if (!(pnp_max_gyro_deviation >= 0)) throw std::invalid_argument("slam.pnp_max_gyro_deviation must be >= 0");
  if (!(icp_max_imu_deviation > 0)) throw std::invalid_argument("slam.icp_max_imu_deviation must be positive");
  if (!(icp_min_constraint >= 0 && icp_min_constraint <= 1.0 / 3)) throw std::invalid_argument("slam.icp_min_constraint must be in [0, 1/3]");
}

RgbdOdometry::RgbdOdometry(const OdometryConfig& cfg, const PinholeCamera& cam) : cfg_(cfg), cam_(cam) {
  cfg_.validate();
  if (!cam.valid()) throw std::invalid_argument("RgbdOdometry: invalid camera");
  K_ = (cv::Mat_<double>(3, 3) << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  orb_ = cv::ORB::create(cfg_.features, 1.2f, 8, 31, 0, 2, cv::ORB::HARRIS_SCORE, 31, cfg_.fast_threshold);
  if (cfg_.depth_fallback) {
    // Multi-scale RGB-D ICP: point-to-plane (Newcombe et al. 2011, KinectFusion's tracking)
    // plus a photometric term (OpenCV contrib's implementation). iterCounts[0] is the finest level.
    std::vector<int> iterations;
    for (int l = 0; l < cfg_.icp_levels; ++l) iterations.push_back((l + 1) * cfg_.icp_iterations);
    cv::Mat K32;
    K_.convertTo(K32, CV_32F);
    icp_ = cv::rgbd::RgbdICPOdometry::create(K32, float(cfg_.min_depth), float(cfg_.max_depth), float(cfg_.icp_max_depth_diff),
                                             float(cfg_.icp_points), iterations);
    icp_->setMaxTranslation(cfg_.icp_max_translation);
    icp_->setMaxRotation(cfg_.icp_max_rotation);
  }
}

double RgbdOdometry::depthOverlap(const cv::Mat& depth, const Transform& T_prev_curr, double& score, double& constraint) const {
  constexpr int kStep = 4;  // px between the checked pixels
  const Eigen::Matrix3f R = T_prev_curr.linear().cast<float>();
  const Eigen::Vector3f t = T_prev_curr.translation().cast<float>();
  const float fx = float(cam_.fx), fy = float(cam_.fy), cx = float(cam_.cx), cy = float(cam_.cy);
  const float zmin = float(cfg_.min_depth), zmax = float(cfg_.max_depth), tol = float(cfg_.icp_max_depth_diff);
  std::size_t valid = 0, agree = 0;
  double sum = 0;
  Eigen::Matrix3d normals = Eigen::Matrix3d::Zero();
  for (int v = 0; v < depth.rows; v += kStep) {
    const float* row = depth.ptr<float>(v);
    for (int u = 0; u < depth.cols; u += kStep) {
      const float z = row[u];
      if (!(z >= zmin && z <= zmax)) continue;
      ++valid;
      const Eigen::Vector3f p = R * Eigen::Vector3f((float(u) - cx) / fx * z, (float(v) - cy) / fy * z, z) + t;
      if (!(p.z() > 0)) continue;
      const int up = int(std::lround(fx * p.x() / p.z() + cx)), vp = int(std::lround(fy * p.y() / p.z() + cy));
      if (up < 0 || vp < 0 || up >= prev_depth_.cols || vp >= prev_depth_.rows) continue;
      const float zp = prev_depth_.at<float>(vp, up);
      if (!(zp >= zmin && zp <= zmax)) continue;
      const float e = std::abs(zp - p.z());
      if (e > tol) continue;
      ++agree;
      // The surface normal there (from the right and lower neighbours), for the degeneracy test.
      if (u + kStep < depth.cols && v + kStep < depth.rows) {
        const float zr = row[u + kStep], zd = depth.ptr<float>(v + kStep)[u];
        if (zr >= zmin && zr <= zmax && zd >= zmin && zd <= zmax && std::abs(zr - z) < tol && std::abs(zd - z) < tol) {
          const Eigen::Vector3f p0((float(u) - cx) / fx * z, (float(v) - cy) / fy * z, z);
          const Eigen::Vector3f pr((float(u + kStep) - cx) / fx * zr, (float(v) - cy) / fy * zr, zr);
          const Eigen::Vector3f pd((float(u) - cx) / fx * zd, (float(v + kStep) - cy) / fy * zd, zd);
          const Eigen::Vector3f n = (pr - p0).cross(pd - p0).normalized();
          if (n.allFinite()) normals += (n * n.transpose()).cast<double>();
        }
      }
      // Agreement weighted by closeness (Tukey-like), in depth and intensity.
      const float ei = std::abs(float(gray_.at<std::uint8_t>(v, u)) - float(gray_prev_.at<std::uint8_t>(vp, up))) / 32.f;
      sum += std::max(0.f, 1.f - (e / tol) * (e / tol)) * std::max(0.f, 1.f - ei * ei);
    }
  }
  score = valid ? sum / double(valid) : 0.0;
  // How well the surfaces pin the motion down: the smallest eigenvalue of the normals'
  // scatter over its trace (0: one plane, ICP slides along it; 1/3: normals in all directions;
  // Zhang et al. 2016's degeneracy test in its simplest form).
  const double trace = normals.trace();
  constraint = trace > 0 ? Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(normals, Eigen::EigenvaluesOnly).eigenvalues()(0) / trace : 0.0;
  return valid ? double(agree) / double(valid) : 0.0;
}

bool RgbdOdometry::registerDepth(const cv::Mat& depth, const Transform& guess, Transform& T_prev_curr, double& overlap, double& score) {
  overlap = 0, score = 0;
  if (!icp_ || prev_depth_.empty()) return false;
  // Rt maps the source's (this frame's) points into the destination's (the previous frame's).
  cv::eigen2cv(guess.matrix(), icp_init_);
  if (!icp_->compute(gray_, depth, cv::Mat(), gray_prev_, prev_depth_, cv::Mat(), icp_Rt_, icp_init_)) return false;
  Eigen::Matrix4d M;
  cv::cv2eigen(icp_Rt_, M);
  T_prev_curr = orthonormalised(Transform(M));  // OpenCV accumulates the rotation in single precision
  double constraint = 0;
  overlap = depthOverlap(depth, T_prev_curr, score, constraint);
  return overlap >= cfg_.icp_min_overlap && constraint >= cfg_.icp_min_constraint;
}

void RgbdOdometry::startKeyframe(const cv::Mat& depth, const Transform& T_WC, bool link) {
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
  if (link) {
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
  // Re-orthonormalised: an Isometry's inverse is its transpose, so a correction from a pose a
  // little off a rotation doubles that error in T_WC_prev_, at every keyframe; frames chained
  // from the previous one (the depth fallback) blew up within 50 frames without this.
  T_WC_prev_ = orthonormalised(correction * T_WC_prev_);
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
    if (icp_) depth.copyTo(prev_depth_), std::swap(gray_, gray_prev_);  // the depth fallback's previous frame (buffers reused)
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
  // PnP needs min_inliers; a weaker RANSAC estimate (at least 6 inliers) still guides the
  // depth fallback.
  bool ok = false, weak = false;
  Transform T_CK = T_WC_pred.inverse() * T_WK_;
  if (r.matches >= 6) {
    // Hypotheses from EPnP on minimal sets (fast), then Levenberg-Marquardt on the inliers;
    // rvec / tvec map keyframe-camera points into this camera.
    cv::Mat R, rvec, tvec;
    const bool found = cv::solvePnPRansac(object_, image_, K_, cv::noArray(), rvec, tvec, false, cfg_.ransac_iterations,
                                          float(cfg_.ransac_px), 0.999, inliers_, cv::SOLVEPNP_EPNP);
    r.inliers = found ? int(inliers_.size()) : 0;
    ok = found && r.inliers >= cfg_.min_inliers && r.matches >= cfg_.min_inliers;
    // Below trust_inliers (with the depth fallback) the PnP pose only seeds the registration.
    weak = found && r.inliers >= 6 && (!ok || (icp_ && r.inliers < cfg_.trust_inliers));
    if (ok || weak) {
      inlier_object_.clear(), inlier_image_.clear();
      for (int k : inliers_) inlier_object_.push_back(object_[std::size_t(k)]), inlier_image_.push_back(image_[std::size_t(k)]);
      cv::solvePnPRefineLM(inlier_object_, inlier_image_, K_, cv::noArray(), rvec, tvec);
      cv::Rodrigues(rvec, R);
      Eigen::Matrix3d R_CK;
      Eigen::Vector3d t_CK;
      cv::cv2eigen(R, R_CK);
      cv::cv2eigen(tvec, t_CK);
      T_CK.linear() = R_CK;
      T_CK.translation() = t_CK;
    }
  }
  // The gyroscope's rotation since the previous frame bounds the PnP pose's (a wrong fit on a
  // few inliers, typically after a loss, can be tilted by tens of degrees).
  if ((ok || weak) && R_prev_curr && cfg_.pnp_max_gyro_deviation > 0) {
    const Transform T_prev_curr = T_WC_prev_.inverse() * T_WK_ * T_CK.inverse();
    if (rotationAngle(T_prev_curr, makeTransform(*R_prev_curr, Vec3::Zero())) * 180 / M_PI > cfg_.pnp_max_gyro_deviation) {
      ok = weak = false;
      T_CK = T_WC_pred.inverse() * T_WK_;
      ++gyro_refused_;
      r.gyro_refused = true;
    }
  }
  r.tracked = ok;
  r.T_WC = ok ? Transform(T_WK_ * T_CK.inverse()) : T_WC_pred;
  // The depth fallback, only after a tracked frame (registration chained to a predicted pose
  // would call a dead-reckoned frame tracked). RGB-D ICP has a narrow basin at the motions
  // it must handle (15 cm, 17 degrees between TUM-cabinet frames), so it starts from each of
  // up to three guesses: the weak PnP estimate, no motion (with the gyroscope's rotation),
  // and the prediction; the one from the PnP estimate when accepted, else the accepted one
  // with the best agreement, wins.
  if ((!ok || weak) && lost_streak_ == 0 && icp_) {
    guesses_.clear();
    if (weak) guesses_.push_back(T_WC_prev_.inverse() * T_WK_ * T_CK.inverse());
    Transform still = Transform::Identity();
    if (R_prev_curr) still.linear() = *R_prev_curr;
    guesses_.push_back(still);
    guesses_.push_back(T_WC_prev_.inverse() * T_WC_pred);
    Transform best;
    double best_score = -1;
    for (const Transform& guess : guesses_) {
      Transform T_prev_curr;
      double overlap = 0, score = 0;
      if (!registerDepth(depth, guess, T_prev_curr, overlap, score)) continue;
      // With an IMU, a registration must agree with its motion: ICP slides along a wall that
      // pins nothing down (the demo building's textureless walls: 2.5 m ATE without this
      // check, where dead reckoning through the same frames keeps 6 cm).
      if (R_prev_curr && rotationAngle(T_prev_curr, makeTransform(*R_prev_curr, Vec3::Zero())) * 180 / M_PI > cfg_.icp_max_gyro_deviation)
        continue;
      if (t_prev_curr && lost_streak_ <= cfg_.max_dead_reckoning && (T_prev_curr.translation() - *t_prev_curr).norm() > cfg_.icp_max_imu_deviation)
        continue;
      if (score > best_score) best_score = score, best = T_prev_curr, r.overlap = overlap;
      // The weak PnP estimate, when ICP from it is accepted, wins: the agreement barely tells
      // the wrong minima along a cabinet's planes from the right one (TUM cabinet: from
      // the PnP guess 0.4-2.5 cm per frame, from the others up to 10 cm at a higher score).
      if (weak && &guess == guesses_.data()) break;
    }
    if (best_score >= 0) {
      r.tracked = r.depth_tracked = true;
      r.T_WC = orthonormalised(T_WC_prev_ * best);  // a chain of products drifts from a rotation
      ok = false;                                   // the PnP pose is not used: no feature links
    }
  }
  // A new keyframe when the overlap with the keyframe drops, or to resume after a loss (or
  // after the depth fallback: the features start again from this frame). Its points are
  // linked to the keyframe's only when PnP gave the pose.
  if (!ok || double(r.inliers) < cfg_.keyframe_overlap * double(kf_points_K_.size())) {
    startKeyframe(depth, r.T_WC, ok);
    r.keyframe = true, r.keyframe_id = keyframe_id_;
  }
  return finish();
}

}  // namespace fa::slam
