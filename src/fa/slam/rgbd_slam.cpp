#include "fa/slam/rgbd_slam.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <optional>
#include <stdexcept>

#include <ceres/ceres.h>
#include <fmt/format.h>
#include <ceres/rotation.h>
#include <ceres/sphere_manifold.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

namespace fa::slam {

void LoopClosureConfig::validate() const {
  if (min_separation < 1) throw std::invalid_argument("loop.min_separation must be at least 1");
  if (relocalise_keyframes < 0 || relocalise_candidates < 0)
    throw std::invalid_argument("loop.relocalise_keyframes and loop.relocalise_candidates must be >= 0");
  if (candidates < 1) throw std::invalid_argument("loop.candidates must be at least 1");
  if (!(relative_score >= 0 && relative_score <= 1)) throw std::invalid_argument("loop.relative_score must be in [0, 1]");
  if (cooldown < 0) throw std::invalid_argument("loop.cooldown must not be negative");
  if (ransac_iterations < 1) throw std::invalid_argument("loop.ransac_iterations must be positive");
  if (verify_features < min_inliers) throw std::invalid_argument("loop.verify_features must be at least loop.min_inliers");
  if (!(min_score >= 0 && min_score <= 1)) throw std::invalid_argument("loop.min_score must be in [0, 1]");
  if (!(ratio > 0 && ratio <= 1)) throw std::invalid_argument("loop.ratio must be in (0, 1]");
  if (min_inliers < 6) throw std::invalid_argument("loop.min_inliers must be at least 6 (PnP)");
  if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1)) throw std::invalid_argument("loop.min_inlier_ratio must be in [0, 1]");
  if (!(ransac_px > 0)) throw std::invalid_argument("loop.ransac_px must be positive");
  if (!(odom_sigma_t > 0 && odom_sigma_r > 0 && loop_sigma_t > 0 && loop_sigma_r > 0))
    throw std::invalid_argument("loop.*_sigma_* must be positive");
  if (!(lost_sigma_scale >= 1)) throw std::invalid_argument("loop.lost_sigma_scale must be at least 1");
  if (iterations < 1) throw std::invalid_argument("loop.iterations must be positive");
}

void BundleAdjustmentConfig::validate() const {
  if (window < 2) throw std::invalid_argument("ba.window must be at least 2");
  if (iterations < 1) throw std::invalid_argument("ba.iterations must be positive");
  if (!(pixel_sigma > 0 && depth_sigma > 0 && huber > 0)) throw std::invalid_argument("ba.pixel_sigma, depth_sigma, huber must be positive");
}

void ImuConfig::validate() const {
  if (!(gyr_noise > 0)) throw std::invalid_argument("imu.gyr_noise must be positive");
  if (!(gyr_bias_prior > 0)) throw std::invalid_argument("imu.gyr_bias_prior must be positive");
  if (!(min_sigma > 0)) throw std::invalid_argument("imu.min_sigma must be positive");
  if (!(acc_noise > 0 && acc_bias_prior > 0)) throw std::invalid_argument("imu.acc_noise and imu.acc_bias_prior must be positive");
  if (!(min_sigma_v > 0 && min_sigma_p > 0)) throw std::invalid_argument("imu.min_sigma_v and imu.min_sigma_p must be positive");
  if (!(max_gap > 0)) throw std::invalid_argument("imu.max_gap must be positive");
  if (!(gravity > 0)) throw std::invalid_argument("imu.gravity must be positive");
  if (!(gravity_prior > 0)) throw std::invalid_argument("imu.gravity_prior must be positive");
  if (init_keyframes < 3) throw std::invalid_argument("imu.init_keyframes must be at least 3");
  if (!(init_time >= 0)) throw std::invalid_argument("imu.init_time must be >= 0");
  if (!(init_max_gravity_error > 0)) throw std::invalid_argument("imu.init_max_gravity_error must be positive");
}

namespace {

// Prior on a window's state (a bias, gravity) around its previous estimate: (b - b_prev) / sigma.
struct BiasPrior {
  Vec3 b_prev;
  double weight;
  template <class T>
  bool operator()(const T* bg, T* r) const {
    for (int k = 0; k < 3; ++k) r[k] = T(weight) * (bg[k] - T(b_prev[k]));
    return true;
  }
};

/// One observation of a landmark X_W by keyframe K (pose T_WK as quaternion and translation):
/// the pixel and the depth of its keyframe point, against X_W projected into K.
struct ReprojectionDepthError {
  double u, v, z, fx, fy, cx, cy, inv_sigma_px, inv_sigma_z;

  template <class T>
  bool operator()(const T* q_WK_, const T* t_WK_, const T* X_W_, T* r) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q_WK(q_WK_);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_WK(t_WK_), X_W(X_W_);
    const Eigen::Matrix<T, 3, 1> p = q_WK.conjugate() * (X_W - t_WK);  // point_K
    if (p.z() <= T(1e-6)) {  // behind the camera: a large, smooth penalty instead of a division by ~0
      r[0] = r[1] = T(1e3), r[2] = (p.z() - T(z)) * T(inv_sigma_z);
      return true;
    }
    r[0] = (T(fx) * p.x() / p.z() + T(cx) - T(u)) * T(inv_sigma_px);
    r[1] = (T(fy) * p.y() / p.z() + T(cy) - T(v)) * T(inv_sigma_px);
    r[2] = (p.z() - T(z)) * T(inv_sigma_z);
    return true;
  }
};

}  // namespace

RgbdSlam::RgbdSlam(const OdometryConfig& odometry, const LoopClosureConfig& loop, const PinholeCamera& cam,
                   const BundleAdjustmentConfig& ba, const ImuConfig& imu)
    : ba_(ba), imu_cfg_(imu), max_dead_reckoning_(odometry.max_dead_reckoning), cfg_(loop), cam_(cam), odometry_(odometry, cam) {
  cfg_.validate();
  ba_.validate();
  imu_cfg_.validate();
  K_ = (cv::Mat_<double>(3, 3) << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
}

bool RgbdSlam::verify(const Keyframe& query, const Keyframe& candidate, Transform& T_candidate_query, LoopClosure& lc,
                      int max_features) {
  if (query.descriptors.empty() || candidate.descriptors.empty()) return false;
  // An evenly spaced subset of the query's features: brute-force matching costs about 12 ns
  // per descriptor pair here, and a true loop has inliers to spare.
  const int n = query.descriptors.rows, keep = std::min(n, max_features > 0 ? max_features : cfg_.verify_features);
  query_rows_.clear();
  query_descriptors_.create(keep, query.descriptors.cols, query.descriptors.type());
  for (int k = 0; k < keep; ++k) {
    const int row = int(std::int64_t(k) * n / keep);
    query_rows_.push_back(row);
    query.descriptors.row(row).copyTo(query_descriptors_.row(k));
  }
  knn_.clear();
  matcher_.knnMatch(query_descriptors_, candidate.descriptors, knn_, 2);
  std::vector<cv::Point3f> object;
  std::vector<cv::Point2f> image;
  for (const auto& m : knn_) {
    if (m.size() < 2 || m[0].distance >= cfg_.ratio * m[1].distance) continue;
    object.push_back(candidate.points_K[std::size_t(m[0].trainIdx)]);
    image.push_back(query.pixels[std::size_t(query_rows_[std::size_t(m[0].queryIdx)])]);
  }
  lc.matches = int(object.size());
  if (lc.matches < cfg_.min_inliers) return false;
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  if (!cv::solvePnPRansac(object, image, K_, cv::noArray(), rvec, tvec, false, cfg_.ransac_iterations, float(cfg_.ransac_px), 0.999, inliers,
                          cv::SOLVEPNP_EPNP))
    return false;
  lc.inliers = int(inliers.size());
  if (lc.inliers < cfg_.min_inliers || double(lc.inliers) < cfg_.min_inlier_ratio * double(lc.matches)) return false;
  std::vector<cv::Point3f> in_object;
  std::vector<cv::Point2f> in_image;
  for (int k : inliers) in_object.push_back(object[std::size_t(k)]), in_image.push_back(image[std::size_t(k)]);
  cv::solvePnPRefineLM(in_object, in_image, K_, cv::noArray(), rvec, tvec);
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d R_QC;
  Eigen::Vector3d t_QC;
  cv::cv2eigen(R, R_QC);
  cv::cv2eigen(tvec, t_QC);
  // rvec / tvec map candidate-keyframe points into the query keyframe's camera: T_QC.
  T_candidate_query = makeTransform(R_QC, t_QC).inverse();
  return true;
}

std::map<std::uint64_t, Transform> RgbdSlam::bundleAdjust() {
  std::map<std::uint64_t, Transform> moved;
  if (window_.size() < 2) return moved;
  // Poses of the window, and the landmarks seen by two or more of its keyframes.
  struct Pose {
    double q[4], t[3];
  };
  std::map<std::uint64_t, Pose> poses;
  for (std::uint64_t id : window_) {
    Pose& p = poses[id];
    toParameters(graph_.pose(id), p.q, p.t);
  }
  std::map<int, int> seen;  // landmark -> keyframes of the window that observe it
  for (std::uint64_t id : window_) {
    std::vector<int> here;
    for (int l : landmark_of_.at(id))
      if (l >= 0) here.push_back(l);
    std::sort(here.begin(), here.end());
    here.erase(std::unique(here.begin(), here.end()), here.end());
    for (int l : here) ++seen[l];
  }
  std::map<int, std::array<double, 3>> X;  // landmark -> position in W, from its oldest observation in the window
  ceres::Problem::Options po;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  ceres::EigenQuaternionManifold quaternion;
  ceres::HuberLoss huber(ba_.huber);
  int residuals = 0;
  for (std::uint64_t id : window_) {
    Pose& pose = poses.at(id);
    const Keyframe& kf = keyframes_.at(id);
    const std::vector<int>& lm = landmark_of_.at(id);
    const Transform T_WK = graph_.pose(id);
    for (std::size_t i = 0; i < lm.size(); ++i) {
      if (lm[i] < 0 || seen.at(lm[i]) < 2) continue;
      const cv::Point3f& p = kf.points_K[i];
      auto it = X.find(lm[i]);
      if (it == X.end()) {
        const Vec3 x = T_WK * Vec3(p.x, p.y, p.z);
        it = X.emplace(lm[i], std::array<double, 3>{x.x(), x.y(), x.z()}).first;
      }
      auto* cost = new ceres::AutoDiffCostFunction<ReprojectionDepthError, 3, 4, 3, 3>(new ReprojectionDepthError{
          kf.pixels[i].x, kf.pixels[i].y, p.z, cam_.fx, cam_.fy, cam_.cx, cam_.cy, 1 / ba_.pixel_sigma,
          1 / (ba_.depth_sigma * std::max(0.1, double(p.z)))});
      problem.AddResidualBlock(cost, &huber, pose.q, pose.t, it->second.data());
      ++residuals;
    }
  }
  if (residuals == 0) return moved;
  // IMU factors between consecutive keyframes of the window, one pair of biases for the
  // window: the full factor where both keyframes have velocities (after the inertial
  // initialisation), else the gyroscope factor.
  double bg[3] = {gyr_bias_.x(), gyr_bias_.y(), gyr_bias_.z()};
  double ba[3] = {acc_bias_.x(), acc_bias_.y(), acc_bias_.z()};
  double gw[3] = {g_W_.x(), g_W_.y(), g_W_.z()};
  std::map<std::uint64_t, std::array<double, 3>> vel;
  int gyro = 0, full = 0;
  const Eigen::Quaterniond q_SC(R_SC_), q_CS(T_CS_.linear());
  for (std::size_t k = 1; k < window_.size(); ++k) {
    const auto link = imu_link_.find(window_[k]);
    if (link == imu_link_.end() || link->second.from != window_[k - 1]) continue;
    Pose& pi = poses.at(window_[k - 1]);
    Pose& pj = poses.at(window_[k]);
    if (!problem.HasParameterBlock(pi.q) || !problem.HasParameterBlock(pj.q)) continue;
    const ImuPreintegration& g = link->second.p;
    const auto vi = velocity_.find(window_[k - 1]), vj = velocity_.find(window_[k]);
    if (inertial_ && imu_cfg_.accelerometer && vi != velocity_.end() && vj != velocity_.end()) {
      Mat9 cov = g.cov;
      for (int d = 0; d < 3; ++d) {
        cov(d, d) = std::max(cov(d, d), imu_cfg_.min_sigma * imu_cfg_.min_sigma);
        cov(3 + d, 3 + d) += imu_cfg_.min_sigma_v * imu_cfg_.min_sigma_v;
        cov(6 + d, 6 + d) += imu_cfg_.min_sigma_p * imu_cfg_.min_sigma_p;
      }
      // The square-root information: the inverse of the covariance's Cholesky factor.
      const Mat9 L = Eigen::LLT<Mat9>(cov).matrixL().solve(Mat9::Identity());
      auto& a = vel.try_emplace(window_[k - 1], std::array<double, 3>{vi->second.x(), vi->second.y(), vi->second.z()}).first->second;
      auto& b = vel.try_emplace(window_[k], std::array<double, 3>{vj->second.x(), vj->second.y(), vj->second.z()}).first->second;
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<ImuError, 9, 4, 3, 3, 4, 3, 3, 3, 3, 3>(new ImuError{
                                   Eigen::Quaterniond(g.dR), g.dv, g.dp, g.J_bg, g.J_v_bg, g.J_v_ba, g.J_p_bg, g.J_p_ba, g.bias,
                                   g.acc_bias, q_CS, T_CS_.translation(), g.dt(), L}),
                               nullptr, pi.q, pi.t, a.data(), pj.q, pj.t, b.data(), bg, ba, gw);
      ++full;
    } else {
      const double sigma = std::max(imu_cfg_.min_sigma, imu_cfg_.gyr_noise * std::sqrt(g.dt()));
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<GyroError, 3, 4, 4, 3>(
                                   new GyroError{Eigen::Quaterniond(g.dR), g.J_bg, g.bias, q_SC, 1 / sigma}),
                               nullptr, pi.q, pj.q, bg);
      ++gyro;
    }
  }
  if (gyro + full > 0)
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<BiasPrior, 3, 3>(new BiasPrior{gyr_bias_, 1 / imu_cfg_.gyr_bias_prior}),
                             nullptr, bg);
  ceres::SphereManifold<3> sphere;  // gravity keeps its magnitude: 2 degrees of freedom
  if (full > 0) {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<BiasPrior, 3, 3>(new BiasPrior{acc_bias_, 1 / imu_cfg_.acc_bias_prior}),
                             nullptr, ba);
    // Gravity in W follows the window: the window's oldest keyframe is held fixed with the
    // rotation drift of the visual estimate, and what the IMU needs is gravity relative to
    // the keyframes. Its prior: the previous estimate.
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<BiasPrior, 3, 3>(
                                 new BiasPrior{g_W_, 1 / (imu_cfg_.gravity_prior * imu_cfg_.gravity)}),
                             nullptr, gw);
    problem.SetManifold(gw, &sphere);
  }
  for (auto& [id, p] : poses) {
    if (!problem.HasParameterBlock(p.q)) continue;
    problem.SetManifold(p.q, &quaternion);
    if (id == window_.front()) problem.SetParameterBlockConstant(p.q), problem.SetParameterBlockConstant(p.t);
  }
  if (!problem.HasParameterBlock(poses.at(window_.front()).q)) return moved;  // nothing anchors the window
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_SCHUR;
  so.max_num_iterations = ba_.iterations;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  if (!summary.IsSolutionUsable()) return moved;
  if (gyro + full > 0) gyr_bias_ = Vec3(bg[0], bg[1], bg[2]), gyro_factors_ += std::size_t(gyro);
  if (full > 0) acc_bias_ = Vec3(ba[0], ba[1], ba[2]), g_W_ = Vec3(gw[0], gw[1], gw[2]), imu_factors_ += std::size_t(full);
  for (const auto& [id, v] : vel) velocity_[id] = Vec3(v[0], v[1], v[2]);
  for (auto& [id, p] : poses) {
    if (id == window_.front() || !problem.HasParameterBlock(p.q)) continue;
    const Transform T = fromParameters(p.q, p.t);
    graph_.setPose(id, T);
    moved.emplace(id, T);
  }
  for (std::size_t k = 1; k < window_.size(); ++k)
    graph_.setOdometryMeasurement(window_[k - 1], window_[k], graph_.pose(window_[k - 1]).inverse() * graph_.pose(window_[k]));
  return moved;
}

void RgbdSlam::addImu(const ImuSample& s) {
  if (!imu_cfg_.enabled) return;
  if (!imu_.empty() && s.timestamp < imu_.back().timestamp)
    throw std::invalid_argument("RgbdSlam::addImu: IMU samples out of time order");
  imu_.push_back(s);
}

SlamResult RgbdSlam::track(const cv::Mat& colour, const cv::Mat& depth, double timestamp) {
  struct Reset {  // the time belongs to this frame only, also when tracking throws
    double& t;
    ~Reset() { t = -1; }
  } reset{frame_time_};
  if (previous_frame_time_ >= 0 && !(timestamp > previous_frame_time_))
    throw std::invalid_argument(fmt::format("RgbdSlam::track: frame timestamps must increase ({} s after {} s)", timestamp,
                                            previous_frame_time_));
  frame_time_ = timestamp;
  return track(colour, depth);
}

SlamResult RgbdSlam::track(const cv::Mat& colour, const cv::Mat& depth) {
  SlamResult out;
  // With the IMU covering the time since the previous frame: its rotation predicts the
  // frontend's motion (and poses frames through a tracking loss); after the inertial
  // initialisation, its translation too (from the previous frame's velocity and gravity).
  std::optional<Mat3> R_prev_curr;
  std::optional<Vec3> t_prev_curr;
  if (frame_time_ >= 0 && previous_frame_time_ >= 0 && !imu_.empty()) {
    const ImuPreintegration p = preintegrateImu(imu_, previous_frame_time_, frame_time_, gyr_bias_, acc_bias_);
    if (covers(p)) R_prev_curr = R_SC_.transpose() * p.dR * R_SC_;  // C_prev <- C_curr
    if (covers(p) && inertial_ && imu_cfg_.accelerometer && has_frame_state_) {
      const Transform T_SC = T_CS_.inverse();
      const ImuState next = predictImu(frame_state_, p, g_W_);
      t_prev_curr = ((frame_state_.T_WS * T_SC).inverse() * (next.T_WS * T_SC)).translation();
    }
  }
  previous_frame_time_ = frame_time_;
  out.odometry = odometry_.track(colour, depth, R_prev_curr ? &*R_prev_curr : nullptr, t_prev_curr ? &*t_prev_curr : nullptr);
  out.frontend_ms = out.odometry.ms;
  const auto t0 = std::chrono::steady_clock::now();
  const std::uint64_t kf = odometry_.keyframeId();
  if (out.odometry.keyframe) {
    // 0. With IMU samples and a time for this keyframe and the previous: the gyroscope's
    // rotation between them (at the current bias estimate), for the bundle adjustment.
    if (frame_time_ >= 0) {
      keyframe_time_[kf] = frame_time_;
      const auto prev = keyframe_time_.find(previous_id_);
      ImuPreintegration link;
      if (has_previous_ && prev != keyframe_time_.end() && !imu_.empty())
        link = preintegrateImu(imu_, prev->second, frame_time_, gyr_bias_, acc_bias_, {imu_cfg_.gyr_noise, imu_cfg_.acc_noise});
      if (covers(link)) {  // no link across an IMU dropout
        imu_link_[kf] = {previous_id_, link};
        // After the initialisation: the keyframe's velocity predicted from the previous one
        // (the bundle adjustment's initial value; through a loss, the dead reckoning).
        if (inertial_ && velocity_.contains(previous_id_))
          velocity_[kf] = predictImu(keyframeState(previous_id_), link, g_W_).v_W;
      }
      // Past the frontend's dead-reckoning limit the pose stops: so does the velocity's
      // integration (it is estimated again from the poses when tracking returns).
      lost_streak_ = out.odometry.tracked ? 0 : lost_streak_ + 1;
      if (lost_streak_ > max_dead_reckoning_) velocity_.erase(kf);
      // Keep the samples from just before this keyframe on (the next link starts here).
      const auto keep = std::upper_bound(imu_.begin(), imu_.end(), frame_time_, [](double t, const ImuSample& s) { return t < s.timestamp; });
      if (keep - imu_.begin() > 1) imu_.erase(imu_.begin(), keep - 1);
    }
    // 1. The node and its odometry edge.
    const Transform T_WK = odometry_.keyframePose();
    graph_.addNode(kf, T_WK);
    if (has_previous_) {
      PoseGraphEdge e;
      e.from = previous_id_, e.to = kf;
      e.T_from_to = previous_T_WK_.inverse() * T_WK;
      const double scale = out.odometry.tracked ? 1.0 : cfg_.lost_sigma_scale;
      e.sigma_t = cfg_.odom_sigma_t * scale, e.sigma_r = cfg_.odom_sigma_r * scale;
      // After a loss the frontend dead-reckoned this keyframe's rotation with the gyroscope:
      // the rotation keeps a normal sigma, only the translation is weak.
      if (!out.odometry.tracked && imu_link_.contains(kf)) e.sigma_r = cfg_.odom_sigma_r;
      graph_.addEdge(e);
    }
    if (!out.odometry.tracked) lost_keyframes_.insert(kf);
    // A keyframe without a predicted velocity after the initialisation (the previous one had
    // none): the mean velocity since the previous keyframe, refined by the bundle adjustment.
    if (const auto link = imu_link_.find(kf); inertial_ && link != imu_link_.end() && !velocity_.contains(kf))
      velocity_[kf] = (keyframeState(kf).T_WS.translation() - keyframeState(link->second.from).T_WS.translation()) / link->second.p.dt();
    Keyframe& k = keyframes_[kf];
    k.id = kf;
    k.points_K = odometry_.keyframePoints();
    k.descriptors = odometry_.keyframeDescriptors().clone();
    k.pixels.clear();
    for (const auto& p : k.points_K) k.pixels.emplace_back(float(cam_.fx * p.x / p.z + cam_.cx), float(cam_.fy * p.y / p.z + cam_.cy));
    // Landmark tracks: this keyframe's points linked to the previous keyframe's.
    std::vector<int>& lm = landmark_of_[kf];
    lm.assign(k.points_K.size(), -1);
    if (has_previous_ && odometry_.linkedKeyframeId() == previous_id_) {
      std::vector<int>& prev = landmark_of_.at(previous_id_);
      for (const auto& [from, to] : odometry_.keyframeLinks()) {
        if (prev[std::size_t(from)] < 0) prev[std::size_t(from)] = next_landmark_++;
        lm[std::size_t(to)] = prev[std::size_t(from)];
      }
    }
    // 1b. The local bundle adjustment over the newest keyframes.
    if (ba_.enabled) {
      window_.push_back(kf);
      if (window_.size() > std::size_t(ba_.window)) window_.erase(window_.begin());
      // A keyframe started after a loss, or by the depth fallback, shares no landmark with the
      // window: restart it there.
      if (!out.odometry.tracked || out.odometry.depth_tracked) window_.assign(1, kf);
      const auto tb = std::chrono::steady_clock::now();
      for (const auto& [id, T] : bundleAdjust()) out.updated[id] = T;
      out.ba_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - tb).count();
      odometry_.correctKeyframePose(graph_.pose(kf));
    }
    // 1b'. The inertial initialisation, on the refined poses (only with the bundle
    // adjustment: it keeps the velocities and biases observed afterwards).
    if (!inertial_ && imu_cfg_.accelerometer && ba_.enabled && imu_link_.contains(kf)) tryInertialInit(kf);
    // 1c. Relocalisation: after a loss, the first keyframes (the one a lost frame started
    // included: it may see the scene again) try to match the keyframes before the loss; a
    // verified match ties the two sides of the loss (optimised in step 3).
    if (!out.odometry.tracked) {
      if (relocalise_left_ == 0 && !tracked_keyframes_.empty()) before_loss_ = tracked_keyframes_;  // the first lost keyframe of a loss
      relocalise_left_ = cfg_.relocalise_keyframes;
    }
    if (relocalise_left_ > 0) {
      if (out.odometry.tracked) --relocalise_left_;
      for (auto c = before_loss_.rbegin(); c != before_loss_.rend(); ++c) {
        Transform T_cq;
        LoopClosure lc;
        lc.from = *c, lc.to = kf;
        // All features, not the verification's subset: the two sides of a loss may overlap little.
        const bool okv = verify(k, keyframes_.at(*c), T_cq, lc, k.descriptors.rows);
        if (!okv) continue;
        PoseGraphEdge e;
        e.from = *c, e.to = kf, e.T_from_to = T_cq;
        e.sigma_t = cfg_.loop_sigma_t, e.sigma_r = cfg_.loop_sigma_r, e.loop = true;
        graph_.addEdge(e);
        out.loops.push_back(lc);
        out.relocalised = true;
        ++relocalisations_;
        relocalise_left_ = 0;
        break;
      }
    }
    if (out.odometry.tracked) {
      tracked_keyframes_.push_back(kf);
      if (tracked_keyframes_.size() > std::size_t(std::max(0, cfg_.relocalise_candidates)))
        tracked_keyframes_.erase(tracked_keyframes_.begin());
    }
    // 2. Loop detection against keyframes at least min_separation older.
    const bool cooling = any_loop_ && kf - last_loop_keyframe_ <= std::uint64_t(cfg_.cooldown);
    if (cfg_.enabled && !cooling && kf >= std::uint64_t(cfg_.min_separation)) {
      const auto candidates =
          database_.query(k.descriptors, kf - std::uint64_t(cfg_.min_separation), std::size_t(cfg_.candidates), cfg_.min_score);
      for (const auto& c : candidates) {
        if (c.score < cfg_.relative_score * candidates.front().score) break;
        Transform T_cq;
        LoopClosure lc;
        lc.from = c.id, lc.to = kf;
        if (!verify(k, keyframes_.at(c.id), T_cq, lc)) continue;
        PoseGraphEdge e;
        e.from = c.id, e.to = kf, e.T_from_to = T_cq;
        e.sigma_t = cfg_.loop_sigma_t, e.sigma_r = cfg_.loop_sigma_r, e.loop = true;
        graph_.addEdge(e);
        out.loops.push_back(lc);
        loops_.push_back(lc);
        any_loop_ = true, last_loop_keyframe_ = kf;
      }
    }
    database_.add(kf, k.descriptors);
    // 3. Optimise after a closure; publish what moved; the frontend continues from there.
    if (!out.loops.empty()) {
      const auto before = graph_.poses();
      const auto summary = graph_.optimise(cfg_.iterations);
      out.optimise_ms = summary.ms, out.optimise_iterations = summary.iterations;
      if (summary.usable) {
        out.loop_closed = true;
        for (const auto& [id, T] : graph_.poses()) {
          const Transform& old = before.at(id);
          if ((old.matrix() - T.matrix()).cwiseAbs().maxCoeff() > 1e-12) {
            out.updated[id] = T;
            // The velocity turns with its keyframe (the pose graph has no IMU edges).
            if (const auto v = velocity_.find(id); v != velocity_.end()) v->second = T.linear() * old.linear().transpose() * v->second;
          }
        }
        odometry_.correctKeyframePose(graph_.pose(kf));
        // Gravity turns with the newest keyframe: it is gravity relative to the window.
        if (inertial_) g_W_ = graph_.pose(kf).linear() * before.at(kf).linear().transpose() * g_W_;
      }
    }
    has_previous_ = true;
    previous_id_ = kf;
    previous_T_WK_ = odometry_.keyframePose();
  }
  // The frame's pose relative to its keyframe, from the frontend's estimates (consistent with
  // each other: a correction moves both); a keyframe has T_KC = I.
  const Transform T_WK = odometry_.keyframePose();
  const Transform T_KC = out.odometry.keyframe ? Transform::Identity() : Transform(T_WK.inverse() * out.odometry.T_WC);
  frames_.push_back({kf, T_KC});
  out.keyframe_id = kf;
  out.T_WK = T_WK;
  out.T_WC = T_WK * T_KC;
  // The IMU state of this frame for the next frame's prediction: its pose, and its
  // keyframe's velocity carried forward by the IMU.
  has_frame_state_ = false;
  if (inertial_ && frame_time_ >= 0) {
    const auto v = velocity_.find(kf);
    const auto t_kf = keyframe_time_.find(kf);
    if (v != velocity_.end() && t_kf != keyframe_time_.end() && !imu_.empty()) {
      frame_state_.T_WS = out.T_WC * T_CS_;
      if (out.odometry.keyframe) {
        frame_state_.v_W = v->second;
        has_frame_state_ = true;
      } else if (const ImuPreintegration p = preintegrateImu(imu_, t_kf->second, frame_time_, gyr_bias_, acc_bias_); covers(p)) {
        frame_state_.v_W = predictImu(keyframeState(kf), p, g_W_).v_W;
        has_frame_state_ = true;
      }
    }
  }
  out.backend_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

ImuState RgbdSlam::keyframeState(std::uint64_t id) const {
  ImuState s;
  s.T_WS = graph_.pose(id) * T_CS_;
  if (const auto v = velocity_.find(id); v != velocity_.end()) s.v_W = v->second;
  return s;
}

void RgbdSlam::tryInertialInit(std::uint64_t kf) {
  // The chain of consecutive, tracked keyframes linked by the IMU, ending at kf.
  std::vector<std::uint64_t> chain{kf};
  while (chain.size() < std::size_t(imu_cfg_.init_keyframes)) {
    if (lost_keyframes_.contains(chain.front())) return;
    const auto link = imu_link_.find(chain.front());
    if (link == imu_link_.end() || lost_keyframes_.contains(link->second.from)) return;
    chain.insert(chain.begin(), link->second.from);
  }
  if (keyframe_time_.at(chain.back()) - keyframe_time_.at(chain.front()) < imu_cfg_.init_time) return;
  std::vector<Transform> T_WS;
  std::vector<ImuPreintegration> links;
  for (std::size_t k = 0; k < chain.size(); ++k) {
    T_WS.push_back(graph_.pose(chain[k]) * T_CS_);
    if (k == 0) continue;
    ImuPreintegration l = imu_link_.at(chain[k]).p;  // at the current bias estimates
    l.dv = l.correctedV(gyr_bias_, acc_bias_), l.dp = l.correctedP(gyr_bias_, acc_bias_), l.dR = l.corrected(gyr_bias_);
    links.push_back(l);
  }
  init_ = initialiseInertial(T_WS, links, imu_cfg_.gravity, imu_cfg_.init_max_gravity_error);
  if (!init_.ok) return;
  inertial_ = true;
  g_W_ = init_.g_W;
  init_keyframe_ = kf;
  for (std::size_t k = 0; k < chain.size(); ++k) velocity_[chain[k]] = init_.v_W[k];
}

std::vector<Transform> RgbdSlam::trajectory() const {
  const auto poses = graph_.poses();
  std::vector<Transform> out;
  out.reserve(frames_.size());
  for (const FramePose& f : frames_) out.push_back(poses.at(f.keyframe_id) * f.T_KC);
  return out;
}

}  // namespace fa::slam
