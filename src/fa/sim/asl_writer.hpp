#pragma once
// Writes the simulator's world and trajectory in the EuRoC MAV / ASL layout (fa sim --layout
// asl), so that the EuRoC reader (fa/dataset/euroc.hpp) and every EuRoC tool read it, with
// what real EuRoC data has: distorted grey images (radial-tangential), non-identity camera
// extrinsics, cam1 rows without a cam0 partner or without an image, integer nanosecond
// timestamps at an epoch. docs/euroc-layout.md describes the layout.
//
//   mav0/cam0/data/<ns>.png, mav0/cam1/data/<ns>.png   8-bit grey, distorted
//   mav0/cam{0,1}/data.csv, sensor.yaml                 (sensor.yaml starts with %YAML:1.0)
//   mav0/imu0/data.csv, sensor.yaml                     the same samples as the replica layout's imu.csv
//   mav0/state_groundtruth_estimate0/data.csv, sensor.yaml   T_WS of the body = IMU at 200 Hz
//   mav0/body.yaml
//   mav0/fa_labels/data.csv, {instance,class,part,room}/<ns>.png, scene.json   (our extension:
//                   16-bit ids in cam0's distorted geometry, the tables of the replica layout)
//   mesh.ply, gt_points.ply                             as the replica layout (for fa eval)
#include <array>
#include <cstdint>
#include <filesystem>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/transform.hpp"
#include "fa/sim/sim_config.hpp"
#include "fa/sim/writer.hpp"

namespace fa::sim {

/// The timestamp of simulator time 0 in the export (EuRoC MH_01's first camera frame).
inline constexpr std::int64_t kAslTimeOriginNs = 1403636579763555584;

/// One exported camera, as its sensor.yaml states it.
struct AslCamera {
  PinholeCamera K;  ///< fu, fv, cu, cv of the distorted image (its width and height)
  std::array<double, 4> distortion{};      ///< radial-tangential k1, k2, p1, p2
  Transform T_BS = Transform::Identity();  ///< camera to body B (= the IMU sensor frame S)
};

/// The exported sensor rig. Body B = the simulator's IMU frame S (imu0's T_BS is identity),
/// so the IMU samples and the ground truth are those of sim::Trajectory.
struct AslRig {
  AslCamera cam0, cam1;
  std::int64_t t0_ns = kAslTimeOriginNs;  ///< timestamp of simulator time 0
  double ground_truth_rate = 200;         ///< Hz
  /// Nanosecond timestamp of simulator time t (seconds).
  std::int64_t ns(double t) const;
};

/// The rig the export uses for cfg: cam0 with EuRoC cam0's distortion, fu from
/// sim.hfov_deg, principal point off centre, T_BS = Trajectory::T_SC() tilted by about
/// 1.5 degrees, 3 cm ahead of, 1 cm above and sim.baseline / 2 to the left of the IMU; cam1
/// with EuRoC cam1's distortion, at cam0 * (sim.baseline along x, a fraction of a mm off
/// axis, rotated by 0.2 degrees). Throws std::invalid_argument for a bad camera or baseline.
AslRig aslRig(const SimConfig& cfg);

/// Maps a pinhole render to one distorted camera's image: for every distorted pixel, the
/// ideal (undistorted) normalised coordinate by Newton's method on the radial-tangential
/// model, looked up in a pinhole render whose field of view covers them all.
class AslDistorter {
 public:
  explicit AslDistorter(const AslCamera& cam);
  /// The pinhole camera to render (same orientation as the distorted camera).
  const PinholeCamera& renderCamera() const { return render_; }
  /// Resamples a render of renderCamera() into the distorted image: bilinear for images,
  /// nearest neighbour (nearest = true) for label ids.
  void apply(const cv::Mat& render, cv::Mat& distorted, bool nearest) const;

 private:
  PinholeCamera render_;
  cv::Mat map_x_, map_y_;  // CV_32FC1, distorted pixel -> render pixel
};

/// Generates the world for cfg (as writeSyntheticDataset does: the same world, trajectory,
/// IMU samples and ground-truth points) and writes it to `out` in the ASL layout (created if
/// needed; files are replaced atomically). sim.stereo is ignored (the layout is a stereo
/// pair); depth is not written. Shows progress on stderr when `progress`.
SimSummary writeAslDataset(const SimConfig& cfg, const std::filesystem::path& out, bool progress = true);

}  // namespace fa::sim
