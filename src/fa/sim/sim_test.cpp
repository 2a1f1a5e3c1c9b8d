// Tests of the simulator against independent, slow references.
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "fa/sim/building.hpp"
#include "fa/sim/catalogue.hpp"
#include "fa/sim/depth_noise.hpp"
#include "fa/sim/imu.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace fa::sim {
namespace {

namespace fs = std::filesystem;

struct DemoWorld {
  SimConfig cfg;
  Scene scene;
  std::unique_ptr<Trajectory> traj;
  std::unique_ptr<Renderer> renderer;
  DemoWorld() {
    cfg.width = 160;
    cfg.height = 120;
    scene = generateBuilding(cfg);
    traj = std::make_unique<Trajectory>(scene.path_xy, cfg);
    renderer = std::make_unique<Renderer>(scene, 1);
  }
};
DemoWorld& demo() {
  static DemoWorld w;
  return w;
}

// Slow reference: Moller-Trumbore against every triangle of the scene.
double bruteForceRay(const Scene& s, const Vec3& o, const Vec3& d, std::uint32_t* instance) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < s.triangles.size(); ++i) {
    const auto& t = s.triangles[i];
    const Vec3 a = s.vertices_W[t[0]].cast<double>(), b = s.vertices_W[t[1]].cast<double>(),
               c = s.vertices_W[t[2]].cast<double>();
    const Vec3 e1 = b - a, e2 = c - a, p = d.cross(e2);
    const double det = e1.dot(p);
    if (std::abs(det) < 1e-12) continue;
    const Vec3 tv = o - a;
    const double u = tv.dot(p) / det;
    if (u < 0 || u > 1) continue;
    const Vec3 q = tv.cross(e1);
    const double v = d.dot(q) / det;
    if (v < 0 || u + v > 1) continue;
    const double dist = e2.dot(q) / det;
    if (dist > 1e-6 && dist < best) {
      best = dist;
      *instance = s.tri_instance[i];
    }
  }
  return best;
}

TEST(SimCatalogue, HasAtLeastThirtyClassesWithNamedParts) {
  EXPECT_GE(catalogue().size(), 30u);
  for (const char* c : {"fire extinguisher", "exit sign", "first-aid kit", "fire alarm", "defibrillator", "bed", "chair",
                        "table", "sofa", "sink", "toilet", "bathtub", "fridge", "oven", "monitor", "plant", "lamp", "shelf",
                        "cabinet"})
    EXPECT_NO_THROW(catalogueEntry(c)) << c;
  Scene s;
  Rng rng(1);
  s.instances.push_back({1, s.classId("chair"), 0, {}, {}});
  ObjectBuilder b(s, 1, Transform::Identity(), "chair", rng);
  catalogueEntry("chair").build(b, Vec3(0.45, 0.45, 0.9));
  std::set<std::string> parts;
  for (std::size_t i = 1; i < s.parts.size(); ++i) parts.insert(s.parts[i].name);
  EXPECT_TRUE(parts.count("seat") && parts.count("backrest") && parts.count("leg"));
}

TEST(SimBuilding, DemoSceneHasRoomsAndFirstResponderItems) {
  const Scene& s = demo().scene;
  std::set<std::string> types, classes;
  for (std::size_t r = 1; r < s.rooms.size(); ++r) types.insert(s.rooms[r].type);
  for (std::size_t i = 1; i < s.instances.size(); ++i) classes.insert(s.class_names[s.instances[i].class_id]);
  for (const char* t : {"corridor", "office", "kitchen", "bathroom"}) EXPECT_TRUE(types.count(t)) << t;
  for (const char* c : {"fire extinguisher", "exit sign", "first-aid kit", "fire alarm", "defibrillator", "wall", "floor",
                        "ceiling", "window", "door"})
    EXPECT_TRUE(classes.count(c)) << c;
}

TEST(SimBuilding, EveryRoomTypeAppearsOverSeeds) {
  std::set<std::string> types;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    SimConfig cfg;
    cfg.seed = seed;
    cfg.rooms = 5;
    const Scene s = generateBuilding(cfg);
    for (std::size_t r = 1; r < s.rooms.size(); ++r) types.insert(s.rooms[r].type);
  }
  for (const char* t : kRoomTypes) EXPECT_TRUE(types.count(t)) << t;
}

TEST(SimTrajectory, ClosedCollisionFreeAndSmooth) {
  auto& w = demo();
  const auto& traj = *w.traj;
  const Transform a = traj.T_WC(0), b = traj.T_WC(traj.period());
  EXPECT_LT((a.translation() - b.translation()).norm(), 1e-9);
  EXPECT_LT(rotationAngle(a, b), 1e-9);
  // Keep at least 15 cm from any surface in 24 horizontal directions and up/down.
  double min_clear = 1e9;
  for (double t = 0; t < traj.period(); t += 0.25) {
    const Vec3 p = traj.state(t).T_WS.translation();
    for (int k = 0; k < 24; ++k) {
      const double ang = 2 * M_PI * k / 24;
      min_clear = std::min(min_clear, w.renderer->castRay(p, Vec3(std::cos(ang), std::sin(ang), 0)).distance);
    }
    EXPECT_LT(w.renderer->castRay(p, Vec3(0, 0, -1)).distance, 2.0);  // floor below: inside the building
  }
  EXPECT_GT(min_clear, 0.15);
  // Mean speed close to the configured one (corners are a little slower), and never zero.
  double arc = 0, min_speed = 1e9;
  Vec3 prev = traj.state(0).T_WS.translation();
  for (double t = 0.01; t <= traj.period(); t += 0.01) {
    const auto st = traj.state(t);
    arc += (st.T_WS.translation() - prev).norm();
    prev = st.T_WS.translation();
    min_speed = std::min(min_speed, st.v_W.norm());
  }
  EXPECT_NEAR(arc / traj.period(), w.cfg.speed, 0.15 * w.cfg.speed);
  EXPECT_GT(min_speed, 0.2 * w.cfg.speed);
}

TEST(SimRenderer, DepthMatchesBruteForceRayCasts) {
  auto& w = demo();
  const auto cam = simCamera(w.cfg);
  RenderBuffers buf;
  std::mt19937 rng(3);
  int checked = 0;
  for (double t : {2.0, 17.0, 41.0}) {
    const Transform T_WC = w.traj->T_WC(t);
    w.renderer->render(cam, T_WC, buf);
    for (int k = 0; k < 40; ++k) {
      const int u = rng() % cam.width, v = rng() % cam.height;
      const Vec3 d_W = T_WC.linear() * cam.ray(u, v);
      std::uint32_t inst = 0;
      const double dist = bruteForceRay(w.scene, T_WC.translation(), d_W.normalized(), &inst);
      const double z_ref = dist / d_W.norm();  // ray with camera z = 1 has length |d_W|
      const float z = buf.depth.at<float>(v, u);
      ASSERT_TRUE(std::isfinite(dist));
      EXPECT_NEAR(z, z_ref, 1e-3 * z_ref + 1e-4) << "pixel " << u << "," << v;
      if (std::abs(z - z_ref) < 1e-3) EXPECT_EQ(buf.instance.at<std::uint16_t>(v, u), inst);
      ++checked;
    }
  }
  EXPECT_EQ(checked, 120);
}

TEST(SimRenderer, LabelsConsistentAcrossViews) {
  auto& w = demo();
  const auto cam = simCamera(w.cfg);
  RenderBuffers a, b;
  const double t0 = 20.0, t1 = 20.5;
  const Transform T_WA = w.traj->T_WC(t0), T_WB = w.traj->T_WC(t1);
  w.renderer->render(cam, T_WA, a);
  w.renderer->render(cam, T_WB, b);
  int agree = 0, total = 0;
  const Transform T_BA = T_WB.inverse() * T_WA;
  for (int v = 0; v < cam.height; v += 2)
    for (int u = 0; u < cam.width; u += 2) {
      const float z = a.depth.at<float>(v, u);
      if (z <= 0) continue;
      const Vec3 p_B = T_BA * cam.backProject(u, v, z);
      const auto uv = cam.project(p_B);
      if (!uv || !cam.inImage(*uv)) continue;
      const int ub = int(std::lround(uv->x())), vb = int(std::lround(uv->y()));
      if (ub < 0 || vb < 0 || ub >= cam.width || vb >= cam.height) continue;
      if (std::abs(b.depth.at<float>(vb, ub) - p_B.z()) > 0.02) continue;  // occluded or at an edge
      ++total;
      agree += a.instance.at<std::uint16_t>(v, u) == b.instance.at<std::uint16_t>(vb, ub);
    }
  ASSERT_GT(total, 500);
  EXPECT_GT(double(agree) / total, 0.98);
}

TEST(SimImu, IntegrationReproducesPoses) {
  auto& w = demo();
  for (double t0 : {3.0, 30.0}) {
    const auto samples = simulateImu(*w.traj, w.cfg, t0, t0 + 5.0, false, 1);
    const auto st = w.traj->state(t0);
    const auto poses = integrateImu(samples, st.T_WS, st.v_W, w.cfg.gravity);
    ASSERT_EQ(poses.size(), samples.size());
    const auto truth = w.traj->state(samples.back().timestamp).T_WS;
    EXPECT_LT((poses.back().translation() - truth.translation()).norm(), 0.05);
    EXPECT_LT(rotationAngle(poses.back(), truth) * 180 / M_PI, 0.5);
  }
  // At rest on a level pose the accelerometer reads +g along the world's up axis.
  const auto s = simulateImu(*w.traj, w.cfg, 1.0, 1.0, false, 1).front();
  const auto st = w.traj->state(1.0);
  EXPECT_NEAR((st.T_WS.linear() * s.acc_S - st.a_W).z(), w.cfg.gravity, 1e-9);
}

TEST(SimImu, NoiseHasTheConfiguredDensity) {
  auto& w = demo();
  const auto clean = simulateImu(*w.traj, w.cfg, 0, 20, false, 7);
  const auto noisy = simulateImu(*w.traj, w.cfg, 0, 20, true, 7);
  double sum = 0, sum2 = 0;
  for (std::size_t i = 1; i < clean.size(); ++i) {
    // Differences of consecutive errors cancel the slowly varying bias.
    const double e = (noisy[i].gyr_S - clean[i].gyr_S).x() - (noisy[i - 1].gyr_S - clean[i - 1].gyr_S).x();
    sum += e, sum2 += e * e;
  }
  const double n = double(clean.size() - 1);
  const double sigma = std::sqrt(sum2 / n - (sum / n) * (sum / n)) / std::sqrt(2.0);
  EXPECT_NEAR(sigma, w.cfg.gyr_noise * std::sqrt(w.cfg.imu_rate), 0.1 * w.cfg.gyr_noise * std::sqrt(w.cfg.imu_rate));
}

TEST(SimDepthNoise, KinectSigmaAndDropouts) {
  SimConfig cfg;
  cv::Mat truth(200, 200, CV_32F, cv::Scalar(2.0f)), cosi(200, 200, CV_32F, cv::Scalar(1.0f)), out;
  cfg.random_dropout = 0;
  cfg.disparity_step = 0;  // axial noise alone first
  applyDepthNoise(cfg, truth, cosi, 5, out);
  double sum = 0, sum2 = 0;
  int n = 0;
  for (int v = 0; v < 200; ++v)
    for (int u = 0; u < 200; ++u) {
      const float z = out.at<float>(v, u);
      if (z <= 0) continue;
      sum += z - 2.0, sum2 += (z - 2.0) * (z - 2.0), ++n;
    }
  const double sigma = std::sqrt(sum2 / n);
  const double expected = cfg.kinect_sigma_a + cfg.kinect_sigma_b * (2.0 - cfg.kinect_sigma_c) * (2.0 - cfg.kinect_sigma_c);
  EXPECT_NEAR(sigma, expected, 0.25 * expected);  // quantisation adds a little
  EXPECT_GT(n, 200 * 200 - 1000);                  // only border pixels may drop
  // Disparity quantisation: depths take discrete levels f B / (k step).
  cfg.disparity_step = 0.125;
  applyDepthNoise(cfg, truth, cosi, 5, out);
  const double fB = cfg.sensor_focal * cfg.kinect_baseline;
  for (int k = 0; k < 50; ++k) {
    const float z = out.at<float>(100, 50 + k);
    if (z <= 0) continue;
    const double levels = fB / z / cfg.disparity_step;
    EXPECT_NEAR(levels, std::round(levels), 1e-3);
  }
  // Grazing incidence (85 degrees) drops most returns.
  cosi.setTo(std::cos(85 * M_PI / 180));
  applyDepthNoise(cfg, truth, cosi, 5, out);
  EXPECT_LT(cv::countNonZero(out), 200 * 200 / 2);
  // "none" is exact; an unknown model is an error.
  cfg.depth_noise = "none";
  applyDepthNoise(cfg, truth, cosi, 5, out);
  EXPECT_EQ(cv::countNonZero(out != 2.0f), 0);
  cfg.depth_noise = "lidar";
  EXPECT_THROW(applyDepthNoise(cfg, truth, cosi, 5, out), std::invalid_argument);
}

std::vector<char> slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

TEST(SimWriter, SameSeedGivesByteIdenticalOutput) {
  SimConfig cfg;
  cfg.seed = 11;
  cfg.rooms = 2;
  cfg.width = 96;
  cfg.height = 72;
  cfg.frames = 4;
  cfg.gt_points_per_m2 = 20;
  const fs::path base = fs::temp_directory_path() / ("fa_sim_det_" + std::to_string(::getpid()));
  fs::remove_all(base);
  const auto s1 = writeSyntheticDataset(cfg, base / "a", false);
  writeSyntheticDataset(cfg, base / "b", false);
  EXPECT_EQ(s1.frames, 4u);
  std::size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(base / "a")) {
    if (!e.is_regular_file()) continue;
    const auto rel = fs::relative(e.path(), base / "a");
    ASSERT_TRUE(fs::exists(base / "b" / rel)) << rel;
    EXPECT_EQ(slurp(e.path()), slurp(base / "b" / rel)) << rel;
    ++files;
  }
  EXPECT_GE(files, 4u * 7 + 8);  // 7 images per frame plus the sequence files
  for (const char* f : {"traj.txt", "cam_params.json", "scene.json", "imu.csv", "timestamps.txt", "mesh.ply",
                        "gt_points.ply", "preview.png", "results/frame000000.jpg", "results/depth000003.png",
                        "semantic/instance000000.png", "semantic/part000000.png", "right/frame000000.jpg"})
    EXPECT_TRUE(fs::exists(base / "a" / f)) << f;
  // A different seed gives a different world.
  cfg.seed = 12;
  writeSyntheticDataset(cfg, base / "c", false);
  EXPECT_NE(slurp(base / "a" / "scene.json"), slurp(base / "c" / "scene.json"));
  fs::remove_all(base);
}

}  // namespace
}  // namespace fa::sim
