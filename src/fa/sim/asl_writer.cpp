#include "fa/sim/asl_writer.hpp"

#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_invoke.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/imu.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"

namespace fa::sim {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

// Radial-tangential (OpenCV k1, k2, p1, p2) distortion of normalised coordinates, and its
// Jacobian.
void distort(const std::array<double, 4>& k, double x, double y, double& xd, double& yd, Eigen::Matrix2d* J = nullptr) {
  const double k1 = k[0], k2 = k[1], p1 = k[2], p2 = k[3];
  const double r2 = x * x + y * y, radial = 1 + k1 * r2 + k2 * r2 * r2;
  xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
  yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  if (J) {
    const double dr = 2 * (k1 + 2 * k2 * r2);  // d radial / dx = x * dr, d radial / dy = y * dr
    (*J)(0, 0) = radial + x * x * dr + 2 * p1 * y + 6 * p2 * x;
    (*J)(0, 1) = x * y * dr + 2 * p1 * x + 2 * p2 * y;
    (*J)(1, 0) = x * y * dr + 2 * p1 * x + 2 * p2 * y;
    (*J)(1, 1) = radial + y * y * dr + 6 * p1 * y + 2 * p2 * x;
  }
}

// The ideal normalised point whose distortion is (xd, yd).
Eigen::Vector2d undistort(const std::array<double, 4>& k, double xd, double yd) {
  Eigen::Vector2d p(xd, yd);
  for (int it = 0; it < 50; ++it) {
    double fx = 0, fy = 0;
    Eigen::Matrix2d J;
    distort(k, p.x(), p.y(), fx, fy, &J);
    const Eigen::Vector2d r(fx - xd, fy - yd);
    if (r.norm() < 1e-14) break;
    p -= J.partialPivLu().solve(r);
  }
  double fx = 0, fy = 0;
  distort(k, p.x(), p.y(), fx, fy);
  if (!(std::hypot(fx - xd, fy - yd) < 1e-9))
    throw std::invalid_argument(fmt::format("the distortion model cannot be inverted at ({}, {}); use a narrower sim.hfov_deg", xd, yd));
  return p;
}

std::string tbsYaml(const Transform& T) {
  const Mat4 M = T.matrix();
  std::string s = "T_BS:\n  cols: 4\n  rows: 4\n  data: [";
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c)
      s += fmt::format("{:.15g}{}", M(r, c), c < 3 ? ", " : (r < 3 ? ",\n         " : "]\n"));
  return s;
}

std::string cameraYaml(const char* name, const AslCamera& c, double rate) {
  return fmt::format(
      "%YAML:1.0\n"
      "# General sensor definitions.\n"
      "sensor_type: camera\n"
      "comment: FindAnything simulated camera {} (fa sim --layout asl)\n"
      "\n"
      "# Sensor extrinsics wrt. the body-frame.\n"
      "{}\n"
      "# Camera specific definitions.\n"
      "rate_hz: {}\n"
      "resolution: [{}, {}]\n"
      "camera_model: pinhole\n"
      "intrinsics: [{:.10g}, {:.10g}, {:.10g}, {:.10g}] #fu, fv, cu, cv\n"
      "distortion_model: radial-tangential\n"
      "distortion_coefficients: [{:.10g}, {:.10g}, {:.10g}, {:.10g}]\n",
      name, tbsYaml(c.T_BS), rate, c.K.width, c.K.height, c.K.fx, c.K.fy, c.K.cx, c.K.cy, c.distortion[0],
      c.distortion[1], c.distortion[2], c.distortion[3]);
}

std::string imuYaml(const SimConfig& cfg) {
  return fmt::format(
      "%YAML:1.0\n"
      "# General sensor definitions.\n"
      "sensor_type: imu\n"
      "comment: FindAnything simulated IMU (fa sim --layout asl)\n"
      "\n"
      "# Sensor extrinsics wrt. the body-frame.\n"
      "{}rate_hz: {}\n"
      "\n"
      "# inertial sensor noise model parameters (static)\n"
      "gyroscope_noise_density: {}     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )\n"
      "gyroscope_random_walk: {}       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )\n"
      "accelerometer_noise_density: {} # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )\n"
      "accelerometer_random_walk: {}   # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )\n",
      tbsYaml(Transform::Identity()), cfg.imu_rate, cfg.gyr_noise, cfg.gyr_bias_walk, cfg.acc_noise, cfg.acc_bias_walk);
}

std::string groundTruthYaml() {
  return "%YAML:1.0\n"
         "# General sensor definitions.\n"
         "sensor_type: visual-inertial\n"
         "comment: The simulator's exact state of the body (= IMU) frame, pose and velocity; the biases are written as 0.\n"
         "\n"
         "# Sensor extrinsics wrt. the body-frame.\n" +
         tbsYaml(Transform::Identity());
}

}  // namespace

std::int64_t AslRig::ns(double t) const { return t0_ns + std::llround(t * 1e9); }

AslRig aslRig(const SimConfig& cfg) {
  const PinholeCamera pin = simCamera(cfg);  // checks the size and field of view
  if (!(cfg.baseline > 0.01)) throw std::invalid_argument("sim.baseline must be above 1 cm for the ASL layout (a stereo pair)");
  const double f = pin.fx, w = cfg.width, h = cfg.height;
  AslRig rig;
  // Intrinsics and distortion close to EuRoC's VI-sensor (cam0: k1 -0.283, k2 0.074).
  rig.cam0.K = {cfg.width, cfg.height, f, 0.997 * f, pin.cx - 0.011 * w, pin.cy + 0.018 * h};
  rig.cam0.distortion = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  rig.cam1.K = {cfg.width, cfg.height, 1.002 * f, 0.999 * f, pin.cx + 0.006 * w, pin.cy + 0.012 * h};
  rig.cam1.distortion = {-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05};
  // cam0: the simulator's camera axes tilted by 1.5 degrees, offset from the IMU (body x
  // forward, y left, z up) so that the pair straddles it.
  const Mat3 tilt0 = Eigen::AngleAxisd(0.026, Vec3(0.5, 0.8, 0.3).normalized()).toRotationMatrix();
  rig.cam0.T_BS = makeTransform(Trajectory::T_SC().linear() * tilt0, Vec3(0.03, 0.5 * cfg.baseline, 0.01));
  // cam1: to the right along cam0's x, slightly off axis and rotated (rectification has
  // work to do).
  const Mat3 rot01 = Eigen::AngleAxisd(0.0035, Vec3(0.2, 1.0, -0.4).normalized()).toRotationMatrix();
  rig.cam1.T_BS = rig.cam0.T_BS * makeTransform(rot01, Vec3(cfg.baseline, 0.0004, -0.0006));
  return rig;
}

AslDistorter::AslDistorter(const AslCamera& cam) {
  const PinholeCamera& K = cam.K;
  cv::Mat x(K.height, K.width, CV_64F), y(K.height, K.width, CV_64F);
  double xmin = std::numeric_limits<double>::infinity(), xmax = -xmin, ymin = xmin, ymax = -xmin;
  for (int v = 0; v < K.height; ++v)
    for (int u = 0; u < K.width; ++u) {
      const Eigen::Vector2d p = undistort(cam.distortion, (u - K.cx) / K.fx, (v - K.cy) / K.fy);
      x.at<double>(v, u) = p.x();
      y.at<double>(v, u) = p.y();
      xmin = std::min(xmin, p.x()), xmax = std::max(xmax, p.x());
      ymin = std::min(ymin, p.y()), ymax = std::max(ymax, p.y());
    }
  // Same focal length as the distorted camera's centre; a 2 px margin for bilinear lookups.
  const double fr = std::max(K.fx, K.fy), margin = 2;
  render_.fx = render_.fy = fr;
  render_.cx = margin - xmin * fr;
  render_.cy = margin - ymin * fr;
  render_.width = int(std::ceil((xmax - xmin) * fr + 2 * margin)) + 1;
  render_.height = int(std::ceil((ymax - ymin) * fr + 2 * margin)) + 1;
  map_x_.create(K.height, K.width, CV_32F);
  map_y_.create(K.height, K.width, CV_32F);
  for (int v = 0; v < K.height; ++v)
    for (int u = 0; u < K.width; ++u) {
      map_x_.at<float>(v, u) = float(fr * x.at<double>(v, u) + render_.cx);
      map_y_.at<float>(v, u) = float(fr * y.at<double>(v, u) + render_.cy);
    }
}

void AslDistorter::apply(const cv::Mat& render, cv::Mat& distorted, bool nearest) const {
  if (render.cols != render_.width || render.rows != render_.height)
    throw std::invalid_argument("AslDistorter::apply: the image is not a render of renderCamera()");
  cv::remap(render, distorted, map_x_, map_y_, nearest ? cv::INTER_NEAREST : cv::INTER_LINEAR, cv::BORDER_REPLICATE);
}

SimSummary writeAslDataset(const SimConfig& cfg, const fs::path& out, bool progress) {
  const auto t_start = std::chrono::steady_clock::now();
  if (cfg.fps <= 0) throw std::invalid_argument("sim.fps must be positive");
  const AslRig rig = aslRig(cfg);
  const Scene scene = generateBuilding(cfg);
  const Trajectory traj(scene.path_xy, cfg);
  const std::size_t n_frames =
      cfg.frames > 0 ? std::size_t(cfg.frames) : std::size_t(std::floor(traj.period() * cfg.fps + 1e-9));
  const double t_end = n_frames > 0 ? (n_frames - 1) / cfg.fps : 0.0;

  const fs::path mav0 = out / "mav0";
  const char* kinds[] = {"instance", "class", "part", "room"};
  std::error_code ec;
  for (const char* d : {"cam0/data", "cam1/data", "imu0", "state_groundtruth_estimate0"}) fs::create_directories(mav0 / d, ec);
  for (const char* k : kinds) fs::create_directories(mav0 / "fa_labels" / k, ec);
  if (ec || !fs::is_directory(mav0 / "cam0" / "data")) throw InputError(out, "cannot create the output folder");

  const AslDistorter d0(rig.cam0), d1(rig.cam1);
  Renderer renderer(scene, cfg.threads);
  RenderBuffers buf0, buf1;
  const std::vector<int> png{cv::IMWRITE_PNG_COMPRESSION, 1};
  auto greyDistorted = [](const AslDistorter& d, const cv::Mat& colour, cv::Mat& grey_render, cv::Mat& out_img) {
    cv::cvtColor(colour, grey_render, cv::COLOR_BGR2GRAY);
    d.apply(grey_render, out_img, false);
  };
  cv::Mat grey0, grey1, img0, img1, lab[4];
  const std::string csv_header = "#timestamp [ns],filename\n";
  std::string cam0_csv = csv_header, cam1_csv = csv_header, labels_csv = csv_header;
  auto pngName = [](std::int64_t ns) { return fmt::format("{}.png", ns); };

  // cam1 started one frame earlier (a cam1 image without a cam0 partner, as in EuRoC).
  {
    const double t = -1.0 / cfg.fps;
    const std::int64_t ns = rig.ns(t);
    renderer.render(d1.renderCamera(), traj.state(t).T_WS * rig.cam1.T_BS, buf1, false, true);
    greyDistorted(d1, buf1.colour, grey1, img1);
    writeImage(mav0 / "cam1" / "data" / pngName(ns), img1, png);
    cam1_csv += fmt::format("{},{}\n", ns, pngName(ns));
  }
  Progress bar("sim asl", n_frames);
  double render_s = 0;
  for (std::size_t i = 0; i < n_frames; ++i) {
    const double t = i / cfg.fps;
    const std::int64_t ns = rig.ns(t);
    const std::string name = pngName(ns);
    const Transform T_WS = traj.state(t).T_WS;
    const auto r0 = std::chrono::steady_clock::now();
    renderer.render(d0.renderCamera(), T_WS * rig.cam0.T_BS, buf0);
    renderer.render(d1.renderCamera(), T_WS * rig.cam1.T_BS, buf1, false, true);
    render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - r0).count();
    greyDistorted(d0, buf0.colour, grey0, img0);
    greyDistorted(d1, buf1.colour, grey1, img1);
    d0.apply(buf0.instance, lab[0], true);
    d0.apply(buf0.cls, lab[1], true);
    d0.apply(buf0.part, lab[2], true);
    d0.apply(buf0.room, lab[3], true);
    tbb::parallel_invoke([&] { writeImage(mav0 / "cam0" / "data" / name, img0, png); },
                         [&] { writeImage(mav0 / "cam1" / "data" / name, img1, png); },
                         [&] { writeImage(mav0 / "fa_labels" / kinds[0] / name, lab[0], png); },
                         [&] { writeImage(mav0 / "fa_labels" / kinds[1] / name, lab[1], png); },
                         [&] { writeImage(mav0 / "fa_labels" / kinds[2] / name, lab[2], png); },
                         [&] { writeImage(mav0 / "fa_labels" / kinds[3] / name, lab[3], png); });
    const std::string row = fmt::format("{},{}\n", ns, name);
    cam0_csv += row;
    cam1_csv += row;
    labels_csv += row;
    if (progress) bar.update(i + 1);
  }
  if (progress) bar.finish();
  // cam1 lists two more frames whose images were never written (as in EuRoC).
  for (int k = 1; k <= 2; ++k) {
    const std::int64_t ns = rig.ns(t_end + k / cfg.fps);
    cam1_csv += fmt::format("{},{}\n", ns, pngName(ns));
  }
  writeFileAtomic(mav0 / "cam0" / "data.csv", cam0_csv);
  writeFileAtomic(mav0 / "cam1" / "data.csv", cam1_csv);
  writeFileAtomic(mav0 / "fa_labels" / "data.csv", labels_csv);
  writeFileAtomic(mav0 / "cam0" / "sensor.yaml", cameraYaml("cam0", rig.cam0, cfg.fps));
  writeFileAtomic(mav0 / "cam1" / "sensor.yaml", cameraYaml("cam1", rig.cam1, cfg.fps));
  writeFileAtomic(mav0 / "body.yaml",
                  "%YAML:1.0\n# Body frame definitions.\n"
                  "comment: The body frame B is the IMU sensor frame S (x forward, y left, z up) of the simulator.\n");

  // IMU: the replica layout's samples (same call, same seed), at the body origin.
  const auto imu = simulateImu(traj, cfg, 0.0, t_end, true, cfg.seed);
  std::string imu_csv =
      "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],"
      "a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";
  for (const auto& s : imu)
    imu_csv += fmt::format("{},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g}\n", rig.ns(s.timestamp), s.gyr_S.x(), s.gyr_S.y(),
                           s.gyr_S.z(), s.acc_S.x(), s.acc_S.y(), s.acc_S.z());
  writeFileAtomic(mav0 / "imu0" / "data.csv", imu_csv);
  writeFileAtomic(mav0 / "imu0" / "sensor.yaml", imuYaml(cfg));

  // Ground truth: T_WS of the body (= IMU) at 200 Hz, covering every frame.
  std::string gt_csv =
      "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
      "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
      "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n";
  const auto gt_rows = long(std::ceil(t_end * rig.ground_truth_rate - 1e-9));
  for (long k = 0; k <= gt_rows; ++k) {
    const double t = double(k) / rig.ground_truth_rate;
    const auto st = traj.state(t);
    Quat q(st.T_WS.linear());
    if (q.w() < 0) q.coeffs() *= -1;
    const Vec3 p = st.T_WS.translation();
    gt_csv += fmt::format("{},{:.12f},{:.12f},{:.12f},{:.15f},{:.15f},{:.15f},{:.15f},{:.12f},{:.12f},{:.12f},0,0,0,0,0,0\n",
                          rig.ns(t), p.x(), p.y(), p.z(), q.w(), q.x(), q.y(), q.z(), st.v_W.x(), st.v_W.y(), st.v_W.z());
  }
  writeFileAtomic(mav0 / "state_groundtruth_estimate0" / "data.csv", gt_csv);
  writeFileAtomic(mav0 / "state_groundtruth_estimate0" / "sensor.yaml", groundTruthYaml());

  // fa_labels/scene.json: the replica layout's tables, and how to map the timestamps back.
  json j;
  j["generator"] = "fa sim --layout asl";
  j["name"] = scene.name;
  j["seed"] = cfg.seed;
  j["frames"] = n_frames;
  j["fps"] = cfg.fps;
  j["time_origin_ns"] = rig.t0_ns;
  j["time_origin_note"] = "simulator time t = (timestamp - time_origin_ns) / 1e9";
  j["labels_geometry"] = "cam0's distorted image (mav0/cam0/sensor.yaml), nearest neighbour";
  j["path_length_m"] = traj.length();
  j["loop_period_s"] = traj.period();
  j.update(sceneTablesJson(scene));
  writeFileAtomic(mav0 / "fa_labels" / "scene.json", j.dump(1) + "\n");

  SimSummary sum = finishSequence(scene, cfg, out, traj, n_frames, imu.size(), t_end, render_s, rig.cam0.K);
  sum.total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return sum;
}

}  // namespace fa::sim
