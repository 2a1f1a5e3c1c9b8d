#pragma once
// Every tunable of the simulator (fa sim), with default and unit.
#include <cstdint>
#include <string>

namespace fa::sim {

struct SimConfig {
  // World
  std::uint64_t seed = 0;   ///< 0 = the embedded demo scene (office floor with kitchen and bathroom)
  int rooms = 0;            ///< rooms besides the corridor; 0 = the scene's own choice
  // Camera and sequence
  int width = 640;          ///< px
  int height = 480;         ///< px
  double hfov_deg = 80;     ///< horizontal field of view, degrees (fx = fy)
  double fps = 10;          ///< Hz
  int frames = 0;           ///< frames to write; 0 = the whole loop back to the start
  double speed = 0.6;       ///< m/s along the path
  double camera_height = 1.35;   ///< m above the floor
  double pitch_deg = -8;         ///< camera pitch, negative looks down
  double yaw_sweep_deg = 30;     ///< amplitude of the look-around yaw oscillation
  double yaw_sweep_period = 9;   ///< s, period of that oscillation
  double clearance = 0.4;        ///< m kept free of furniture around the camera path
  // Depth sensor
  std::string depth_noise = "kinect";  ///< none, kinect, realsense
  double depth_min = 0.3;        ///< m, nearer returns are invalid
  double depth_max = 8.0;        ///< m, farther returns are invalid
  double kinect_sigma_a = 0.0012, kinect_sigma_b = 0.0019, kinect_sigma_c = 0.4;  ///< sigma = a + b (z - c)^2 [m]
  double realsense_subpixel = 0.08;  ///< px, disparity error (sigma = z^2 subpixel / (f B))
  double realsense_baseline = 0.05;  ///< m, projector-camera baseline of the RealSense model
  double disparity_step = 0.125;     ///< px, disparity quantisation step (1/8 px)
  double kinect_baseline = 0.075;    ///< m, Kinect projector baseline used for quantisation
  double sensor_focal = 580;         ///< px, focal length of the physical depth sensor (disparity)
  double grazing_dropout_deg = 78;   ///< incidence angle beyond which returns start to drop
  double edge_dropout = 0.5;         ///< probability of dropping a pixel at a depth edge
  double edge_jump = 0.08;           ///< m, neighbour depth jump that makes an edge
  double random_dropout = 0.003;     ///< probability of a random missing pixel
  // Stereo
  bool stereo = true;         ///< also render the right image of a stereo pair
  double baseline = 0.11;     ///< m, stereo baseline along +x of the camera
  // IMU (sensor frame S: x forward, y left, z up; at the camera centre)
  double imu_rate = 200;             ///< Hz
  double gravity = 9.81;             ///< m/s^2 along -z of the world
  double acc_noise = 2.0e-3;         ///< m/s^2/sqrt(Hz), accelerometer white noise density
  double gyr_noise = 1.7e-4;         ///< rad/s/sqrt(Hz), gyroscope white noise density
  double acc_bias_walk = 3.0e-3;     ///< m/s^3/sqrt(Hz), accelerometer bias random walk
  double gyr_bias_walk = 2.0e-5;     ///< rad/s^2/sqrt(Hz), gyroscope bias random walk
  double acc_bias_init = 0.02;       ///< m/s^2, sigma of the initial accelerometer bias
  double gyr_bias_init = 0.002;      ///< rad/s, sigma of the initial gyroscope bias
  // Output
  int jpeg_quality = 95;             ///< colour JPEG quality
  int gt_points_per_m2 = 400;        ///< density of the labelled ground-truth surface points
  int threads = 0;                   ///< render threads; 0 = all cores

  template <class V>
  void visit(V&& v) {
    v("seed", seed, "", "world and noise seed; 0 = embedded demo scene");
    v("rooms", rooms, "", "rooms besides the corridor (0 = scene default)");
    v("width", width, "px", "image width");
    v("height", height, "px", "image height");
    v("hfov_deg", hfov_deg, "deg", "horizontal field of view");
    v("fps", fps, "Hz", "frame rate");
    v("frames", frames, "", "frames to write (0 = full loop)");
    v("speed", speed, "m/s", "camera speed along the path");
    v("camera_height", camera_height, "m", "camera height above the floor");
    v("pitch_deg", pitch_deg, "deg", "camera pitch (negative = down)");
    v("yaw_sweep_deg", yaw_sweep_deg, "deg", "look-around yaw amplitude");
    v("yaw_sweep_period", yaw_sweep_period, "s", "look-around yaw period");
    v("clearance", clearance, "m", "free radius around the camera path");
    v("depth_noise", depth_noise, "", "depth noise model: none, kinect, realsense");
    v("depth_min", depth_min, "m", "minimum valid depth");
    v("depth_max", depth_max, "m", "maximum valid depth");
    v("kinect_sigma_a", kinect_sigma_a, "m", "Kinect axial noise: constant term");
    v("kinect_sigma_b", kinect_sigma_b, "1/m", "Kinect axial noise: quadratic term");
    v("kinect_sigma_c", kinect_sigma_c, "m", "Kinect axial noise: depth offset");
    v("realsense_subpixel", realsense_subpixel, "px", "RealSense disparity error");
    v("realsense_baseline", realsense_baseline, "m", "RealSense baseline");
    v("disparity_step", disparity_step, "px", "disparity quantisation step");
    v("kinect_baseline", kinect_baseline, "m", "Kinect baseline for quantisation");
    v("sensor_focal", sensor_focal, "px", "depth sensor focal length for disparity");
    v("grazing_dropout_deg", grazing_dropout_deg, "deg", "incidence angle where dropouts start");
    v("edge_dropout", edge_dropout, "", "dropout probability at depth edges");
    v("edge_jump", edge_jump, "m", "depth jump that makes an edge");
    v("random_dropout", random_dropout, "", "random dropout probability");
    v("stereo", stereo, "", "render the right stereo image");
    v("baseline", baseline, "m", "stereo baseline");
    v("imu_rate", imu_rate, "Hz", "IMU sample rate");
    v("gravity", gravity, "m/s^2", "gravity magnitude");
    v("acc_noise", acc_noise, "m/s^2/sqrt(Hz)", "accelerometer noise density");
    v("gyr_noise", gyr_noise, "rad/s/sqrt(Hz)", "gyroscope noise density");
    v("acc_bias_walk", acc_bias_walk, "m/s^3/sqrt(Hz)", "accelerometer bias random walk");
    v("gyr_bias_walk", gyr_bias_walk, "rad/s^2/sqrt(Hz)", "gyroscope bias random walk");
    v("acc_bias_init", acc_bias_init, "m/s^2", "initial accelerometer bias sigma");
    v("gyr_bias_init", gyr_bias_init, "rad/s", "initial gyroscope bias sigma");
    v("jpeg_quality", jpeg_quality, "", "colour JPEG quality (0-100)");
    v("gt_points_per_m2", gt_points_per_m2, "1/m^2", "ground-truth surface point density");
    v("threads", threads, "", "render threads (0 = all cores)");
  }
};

}  // namespace fa::sim
