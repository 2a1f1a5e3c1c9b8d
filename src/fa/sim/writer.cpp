#include "fa/sim/writer.hpp"

#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <random>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_invoke.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/depth_noise.hpp"
#include "fa/sim/imu.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/texture.hpp"
#include "fa/sim/trajectory.hpp"

namespace fa::sim {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr double kReplicaDepthScale = 6553.5;  // depth PNG units per metre (Replica layout)

std::string frameName(const char* prefix, std::size_t i, const char* ext) {
  return fmt::format("{}{:06d}{}", prefix, i, ext);
}

void appendLE(std::string& buf, const void* p, std::size_t n) { buf.append(static_cast<const char*>(p), n); }
template <class T>
void put(std::string& buf, T v) { appendLE(buf, &v, sizeof(T)); }

json boxJson(const Eigen::AlignedBox3d& b) {
  return {{"min", {b.min().x(), b.min().y(), b.min().z()}}, {"max", {b.max().x(), b.max().y(), b.max().z()}}};
}

// Deterministic colour per id for label previews.
cv::Vec3b idColour(std::uint32_t id) {
  if (id == 0) return {0, 0, 0};
  std::uint32_t h = id * 2654435761u;
  return {std::uint8_t(64 + (h & 0xBF)), std::uint8_t(64 + ((h >> 8) & 0xBF)), std::uint8_t(64 + ((h >> 16) & 0xBF))};
}

cv::Mat preview(const cv::Mat& colour, const cv::Mat& depth, const cv::Mat& instance, double depth_max) {
  cv::Mat d8, dcol, lab(instance.size(), CV_8UC3);
  depth.convertTo(d8, CV_8U, 255.0 / depth_max);
  cv::applyColorMap(d8, dcol, cv::COLORMAP_TURBO);
  dcol.setTo(cv::Scalar(0, 0, 0), depth == 0);
  for (int v = 0; v < instance.rows; ++v)
    for (int u = 0; u < instance.cols; ++u) lab.at<cv::Vec3b>(v, u) = idColour(instance.at<std::uint16_t>(v, u));
  cv::Mat out;
  cv::hconcat(std::vector<cv::Mat>{colour, dcol, lab}, out);
  return out;
}

}  // namespace

PinholeCamera simCamera(const SimConfig& cfg) {
  if (cfg.width <= 0 || cfg.height <= 0) throw std::invalid_argument("sim.width and sim.height must be positive");
  if (cfg.hfov_deg <= 1 || cfg.hfov_deg >= 170) throw std::invalid_argument("sim.hfov_deg must be in (1, 170)");
  const double f = 0.5 * cfg.width / std::tan(0.5 * cfg.hfov_deg * M_PI / 180);
  return {cfg.width, cfg.height, f, f, (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0};
}

std::size_t writeSceneMesh(const Scene& scene, const fs::path& file) {
  // Vertices are written per triangle corner with the shaded albedo as colour, so each
  // face carries its own colour and labels.
  const std::size_t nf = scene.triangles.size();
  std::string buf = fmt::format(
      "ply\nformat binary_little_endian 1.0\ncomment FindAnything synthetic ground truth, frame W (z up), metres\n"
      "element vertex {}\nproperty float x\nproperty float y\nproperty float z\n"
      "property uchar red\nproperty uchar green\nproperty uchar blue\n"
      "element face {}\nproperty list uchar int vertex_indices\nproperty int instance\nproperty int class\n"
      "property int part\nproperty int room\nend_header\n",
      3 * nf, nf);
  buf.reserve(buf.size() + nf * (3 * 15 + 13 + 16));
  for (std::size_t i = 0; i < nf; ++i) {
    const auto& t = scene.triangles[i];
    const Eigen::Vector3f a = scene.vertices_W[t[0]], b = scene.vertices_W[t[1]], c = scene.vertices_W[t[2]];
    const Eigen::Vector3f n = (b - a).cross(c - a).normalized();
    const Eigen::Vector3f alb = albedo(scene.materials[scene.tri_material[i]], (a + b + c) / 3, n);
    for (const auto* p : {&a, &b, &c}) {
      for (int k = 0; k < 3; ++k) put<float>(buf, (*p)[k]);
      for (int k = 0; k < 3; ++k) put<std::uint8_t>(buf, std::uint8_t(std::clamp(alb[k], 0.f, 1.f) * 255));
    }
  }
  for (std::size_t i = 0; i < nf; ++i) {
    const auto inst = scene.tri_instance[i];
    put<std::uint8_t>(buf, 3);
    for (int k = 0; k < 3; ++k) put<std::int32_t>(buf, std::int32_t(3 * i + k));
    put<std::int32_t>(buf, std::int32_t(inst));
    put<std::int32_t>(buf, scene.instances[inst].class_id);
    put<std::int32_t>(buf, scene.tri_part[i]);
    put<std::int32_t>(buf, scene.instances[inst].room_id);
  }
  writeFileAtomic(file, buf);
  return nf;
}

std::size_t writeGtPoints(const Scene& scene, double per_m2, std::uint64_t seed, const fs::path& file) {
  std::mt19937_64 rng(seed ^ 0xC0FFEEULL);
  std::uniform_real_distribution<double> U(0, 1);
  std::string body;
  std::size_t count = 0;
  for (std::size_t i = 0; i < scene.triangles.size(); ++i) {
    const auto& t = scene.triangles[i];
    const Vec3 a = scene.vertices_W[t[0]].cast<double>(), b = scene.vertices_W[t[1]].cast<double>(),
               c = scene.vertices_W[t[2]].cast<double>();
    const double expected = 0.5 * (b - a).cross(c - a).norm() * per_m2;
    const auto n = static_cast<std::size_t>(expected + U(rng));
    const auto inst = scene.tri_instance[i];
    for (std::size_t k = 0; k < n; ++k) {
      double r1 = U(rng), r2 = U(rng);
      if (r1 + r2 > 1) r1 = 1 - r1, r2 = 1 - r2;
      const Vec3 p = a + r1 * (b - a) + r2 * (c - a);
      for (int j = 0; j < 3; ++j) put<float>(body, float(p[j]));
      put<std::int32_t>(body, std::int32_t(inst));
      put<std::int32_t>(body, scene.instances[inst].class_id);
      put<std::int32_t>(body, scene.tri_part[i]);
      put<std::int32_t>(body, scene.instances[inst].room_id);
      ++count;
    }
  }
  std::string buf = fmt::format(
      "ply\nformat binary_little_endian 1.0\ncomment FindAnything labelled ground-truth surface points, frame W\n"
      "element vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty int instance\n"
      "property int class\nproperty int part\nproperty int room\nend_header\n",
      count);
  buf += body;
  writeFileAtomic(file, buf);
  return count;
}

json sceneTablesJson(const Scene& scene) {
  json j;
  json classes = json::array();
  for (std::size_t c = 0; c < scene.class_names.size(); ++c) classes.push_back({{"id", c}, {"name", scene.class_names[c]}});
  j["classes"] = classes;
  json parts = json::array();
  for (const auto& p : scene.parts) parts.push_back({{"id", p.id}, {"class", p.class_name}, {"name", p.name}});
  j["parts"] = parts;
  json rooms = json::array();
  for (std::size_t r = 1; r < scene.rooms.size(); ++r) {
    const auto& room = scene.rooms[r];
    rooms.push_back({{"id", room.id}, {"type", room.type}, {"name", room.name}, {"bbox", boxJson(room.box)}});
  }
  j["rooms"] = rooms;
  json insts = json::array();
  for (std::size_t i = 1; i < scene.instances.size(); ++i) {
    const auto& in = scene.instances[i];
    insts.push_back({{"id", in.id},
                     {"class", scene.class_names[in.class_id]},
                     {"class_id", in.class_id},
                     {"room", in.room_id},
                     {"parts", in.part_ids},
                     {"bbox", boxJson(in.box)}});
  }
  j["instances"] = insts;
  return j;
}

void summariseScene(const Scene& scene, SimSummary& sum) {
  sum.scene_name = scene.name;
  sum.rooms_list.clear();
  sum.classes_list.clear();
  for (std::size_t r = 1; r < scene.rooms.size(); ++r)
    sum.rooms_list.push_back(scene.rooms[r].name + " (" + scene.rooms[r].type + ")");
  std::map<std::uint16_t, int> class_count;
  for (std::size_t i = 1; i < scene.instances.size(); ++i) ++class_count[scene.instances[i].class_id];
  sum.rooms = scene.rooms.size() - 1;
  sum.instances = scene.instances.size() - 1;
  sum.classes_present = class_count.size();
  for (const auto& [c, n] : class_count) sum.classes_list.push_back(fmt::format("{} x{}", scene.class_names[c], n));
}

SimSummary writeSyntheticDataset(const SimConfig& cfg, const fs::path& out, bool progress) {
  const auto t_start = std::chrono::steady_clock::now();
  if (cfg.fps <= 0) throw std::invalid_argument("sim.fps must be positive");
  if (cfg.depth_max * kReplicaDepthScale > 65535) throw std::invalid_argument("sim.depth_max must be below 10 m (16-bit depth at 6553.5/m)");
  const PinholeCamera cam = simCamera(cfg);
  const Scene scene = generateBuilding(cfg);
  const Trajectory traj(scene.path_xy, cfg);
  const std::size_t n_frames =
      cfg.frames > 0 ? std::size_t(cfg.frames) : std::size_t(std::floor(traj.period() * cfg.fps + 1e-9));

  std::error_code ec;
  for (const char* d : {"results", "semantic"}) fs::create_directories(out / d, ec);
  if (cfg.stereo) fs::create_directories(out / "right", ec);
  if (ec || !fs::is_directory(out / "results")) throw InputError(out, "cannot create the output folder");

  Renderer renderer(scene, cfg.threads);
  RenderBuffers buf, right;
  cv::Mat depth_noisy, depth16;
  const std::vector<int> jpg{cv::IMWRITE_JPEG_QUALITY, cfg.jpeg_quality};
  const std::vector<int> png{cv::IMWRITE_PNG_COMPRESSION, 1};
  const Transform T_CR = makeTransform(Mat3::Identity(), Vec3(cfg.baseline, 0, 0));  // right camera in left
  std::string traj_txt, stamps_txt;
  Progress bar("sim", n_frames);
  double render_s = 0;
  cv::Mat preview_img;
  for (std::size_t i = 0; i < n_frames; ++i) {
    const double t = i / cfg.fps;
    const Transform T_WC = traj.T_WC(t);
    const auto r0 = std::chrono::steady_clock::now();
    renderer.render(cam, T_WC, buf);
    if (cfg.stereo) renderer.render(cam, T_WC * T_CR, right, false, true);
    render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - r0).count();
    applyDepthNoise(cfg, buf.depth, buf.cos_incidence, cfg.seed * 1000003ULL + i, depth_noisy);
    depth_noisy.convertTo(depth16, CV_16U, kReplicaDepthScale);
    tbb::parallel_invoke(
        [&] { writeImage(out / "results" / frameName("frame", i, ".jpg"), buf.colour, jpg); },
        [&] { writeImage(out / "results" / frameName("depth", i, ".png"), depth16, png); },
        [&] { writeImage(out / "semantic" / frameName("instance", i, ".png"), buf.instance, png); },
        [&] { writeImage(out / "semantic" / frameName("class", i, ".png"), buf.cls, png); },
        [&] { writeImage(out / "semantic" / frameName("part", i, ".png"), buf.part, png); },
        [&] { writeImage(out / "semantic" / frameName("room", i, ".png"), buf.room, png); },
        [&] {
          if (cfg.stereo) writeImage(out / "right" / frameName("frame", i, ".jpg"), right.colour, jpg);
        });
    // Contact sheet: four frames spread over the sequence, half size.
    if (n_frames >= 4 && i % (n_frames / 4) == n_frames / 8 && i / (n_frames / 4) < 4) {
      cv::Mat row, small;
      row = preview(buf.colour, depth_noisy, buf.instance, cfg.depth_max);
      cv::resize(row, small, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
      if (preview_img.empty()) preview_img = small;
      else cv::vconcat(preview_img, small, preview_img);
    }
    const Mat4 M = T_WC.matrix();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) traj_txt += fmt::format("{:.17g}{}", M(r, c), (r == 3 && c == 3) ? "\n" : " ");
    stamps_txt += fmt::format("{} {:.9f}\n", i, t);
    if (progress) bar.update(i + 1);
  }
  if (progress) bar.finish();
  writeFileAtomic(out / "traj.txt", traj_txt);
  writeFileAtomic(out / "timestamps.txt", stamps_txt);
  if (!preview_img.empty()) writeImage(out / "preview.png", preview_img);

  // IMU over the whole sequence (EuRoC columns, nanosecond timestamps).
  const double t_end = n_frames > 0 ? (n_frames - 1) / cfg.fps : 0.0;
  const auto imu = simulateImu(traj, cfg, 0.0, t_end, true, cfg.seed);
  std::string imu_csv =
      "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],"
      "a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";
  for (const auto& s : imu)
    imu_csv += fmt::format("{},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g}\n", std::llround(s.timestamp * 1e9),
                           s.gyr_S.x(), s.gyr_S.y(), s.gyr_S.z(), s.acc_S.x(), s.acc_S.y(), s.acc_S.z());
  writeFileAtomic(out / "imu.csv", imu_csv);

  json cam_params = {{"camera",
                      {{"w", cam.width}, {"h", cam.height}, {"fx", cam.fx}, {"fy", cam.fy}, {"cx", cam.cx}, {"cy", cam.cy},
                       {"scale", kReplicaDepthScale}}}};
  writeFileAtomic(out / "cam_params.json", cam_params.dump(2) + "\n");

  // scene.json: the ground-truth tables.
  json j;
  j["generator"] = "fa sim";
  j["name"] = scene.name;
  j["seed"] = cfg.seed;
  j["frames"] = n_frames;
  j["fps"] = cfg.fps;
  j["depth_scale"] = kReplicaDepthScale;
  j["depth_noise"] = cfg.depth_noise;
  j["path_length_m"] = traj.length();
  j["loop_period_s"] = traj.period();
  j["camera"] = cam_params["camera"];
  j["stereo"] = {{"enabled", cfg.stereo}, {"baseline_m", cfg.baseline}, {"right_in_left", "x = +baseline"}};
  const Mat4 T_SC = Trajectory::T_SC().matrix();
  j["imu"] = {{"rate_hz", cfg.imu_rate},
              {"gravity", cfg.gravity},
              {"T_SC", std::vector<double>(T_SC.data(), T_SC.data() + 16)},
              {"T_SC_layout", "column-major 4x4, camera to IMU sensor frame S (x forward, y left, z up)"},
              {"acc_noise_density", cfg.acc_noise},
              {"gyr_noise_density", cfg.gyr_noise},
              {"acc_bias_walk", cfg.acc_bias_walk},
              {"gyr_bias_walk", cfg.gyr_bias_walk}};
  j["generator_config"] = simConfigJson(cfg);
  j.update(sceneTablesJson(scene));  // classes, parts, rooms, instances
  writeFileAtomic(out / "scene.json", j.dump(1) + "\n");

  SimSummary sum = finishSequence(scene, cfg, out, traj, n_frames, imu.size(), t_end, render_s, cam);
  sum.total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return sum;
}

json simConfigJson(const SimConfig& cfg_in) {
  SimConfig cfg = cfg_in;
  json j = json::object();
  cfg.visit([&](const char* key, auto& value, const char*, const char*) { j[key] = value; });
  return j;
}

SimConfig readSceneConfig(const std::filesystem::path& scene_dir) {
  const auto file = scene_dir / "scene.json";
  std::ifstream in(file);
  if (!in) throw InputError(file, "cannot be read (not a scene folder written by fa sim?)");
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {
    throw InputError(file, fmt::format("not valid JSON ({})", e.what()));
  }
  if (!j.is_object() || j.value("generator", "") != "fa sim") throw InputError(file, "not a scene written by fa sim");
  if (!j.contains("generator_config") || !j["generator_config"].is_object())
    throw InputError(file, "records no generator_config (written by an older fa sim): run fa sim again for this scene");
  SimConfig cfg;
  const json& g = j["generator_config"];
  cfg.visit([&](const char* key, auto& value, const char*, const char*) {
    if (!g.contains(key)) return;  // a setting added later keeps its default
    try {
      value = g[key].get<std::decay_t<decltype(value)>>();
    } catch (const json::exception&) {
      throw InputError(file, fmt::format("generator_config.{} has the wrong type", key));
    }
  });
  return cfg;
}

SimSummary finishSequence(const Scene& scene, const SimConfig& cfg, const std::filesystem::path& out, const Trajectory& traj,
                          std::size_t n_frames, std::size_t imu_samples, double t_end, double render_s, const PinholeCamera& cam) {
  SimSummary sum;
  summariseScene(scene, sum);
  sum.triangles = writeSceneMesh(scene, out / "mesh.ply");
  sum.gt_points = writeGtPoints(scene, cfg.gt_points_per_m2, cfg.seed, out / "gt_points.ply");
  sum.out = out;
  sum.frames = n_frames;
  sum.imu_samples = imu_samples;
  sum.duration_s = t_end;
  sum.path_length_m = traj.length();
  sum.loop_period_s = traj.period();
  sum.render_ms_per_frame = n_frames ? 1000 * render_s / double(n_frames) : 0;
  sum.camera = cam;
  return sum;
}

}  // namespace fa::sim
