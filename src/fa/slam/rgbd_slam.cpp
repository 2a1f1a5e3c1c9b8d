#include "fa/slam/rgbd_slam.hpp"

#include <chrono>
#include <stdexcept>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

namespace fa::slam {

void LoopClosureConfig::validate() const {
  if (min_separation < 1) throw std::invalid_argument("loop.min_separation must be at least 1");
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

RgbdSlam::RgbdSlam(const OdometryConfig& odometry, const LoopClosureConfig& loop, const PinholeCamera& cam)
    : cfg_(loop), cam_(cam), odometry_(odometry, cam) {
  cfg_.validate();
  K_ = (cv::Mat_<double>(3, 3) << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
}

bool RgbdSlam::verify(const Keyframe& query, const Keyframe& candidate, Transform& T_candidate_query, LoopClosure& lc) {
  if (query.descriptors.empty() || candidate.descriptors.empty()) return false;
  // An evenly spaced subset of the query's features: brute-force matching costs about 12 ns
  // per descriptor pair here, and a true loop has inliers to spare.
  const int n = query.descriptors.rows, keep = std::min(n, cfg_.verify_features);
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

SlamResult RgbdSlam::track(const cv::Mat& colour, const cv::Mat& depth) {
  SlamResult out;
  out.odometry = odometry_.track(colour, depth);
  out.frontend_ms = out.odometry.ms;
  const auto t0 = std::chrono::steady_clock::now();
  const std::uint64_t kf = odometry_.keyframeId();
  if (out.odometry.keyframe) {
    // 1. The node and its odometry edge.
    const Transform T_WK = odometry_.keyframePose();
    graph_.addNode(kf, T_WK);
    if (has_previous_) {
      PoseGraphEdge e;
      e.from = previous_id_, e.to = kf;
      e.T_from_to = previous_T_WK_.inverse() * T_WK;
      const double scale = out.odometry.tracked ? 1.0 : cfg_.lost_sigma_scale;
      e.sigma_t = cfg_.odom_sigma_t * scale, e.sigma_r = cfg_.odom_sigma_r * scale;
      graph_.addEdge(e);
    }
    Keyframe& k = keyframes_[kf];
    k.id = kf;
    k.points_K = odometry_.keyframePoints();
    k.descriptors = odometry_.keyframeDescriptors().clone();
    k.pixels.clear();
    for (const auto& p : k.points_K) k.pixels.emplace_back(float(cam_.fx * p.x / p.z + cam_.cx), float(cam_.fy * p.y / p.z + cam_.cy));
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
          if ((old.matrix() - T.matrix()).cwiseAbs().maxCoeff() > 1e-12) out.updated.emplace(id, T);
        }
        odometry_.correctKeyframePose(graph_.pose(kf));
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
  out.backend_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

std::vector<Transform> RgbdSlam::trajectory() const {
  const auto poses = graph_.poses();
  std::vector<Transform> out;
  out.reserve(frames_.size());
  for (const FramePose& f : frames_) out.push_back(poses.at(f.keyframe_id) * f.T_KC);
  return out;
}

}  // namespace fa::slam
