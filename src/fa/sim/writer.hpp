#pragma once
// Writes a synthetic dataset folder (the layout is documented in docs/synthetic-dataset.md):
//   results/frame%06d.jpg, results/depth%06d.png (metres x 6553.5), traj.txt (T_WC per line),
//   cam_params.json              -- the Replica/NICE-SLAM layout, so Replica tools read it
//   semantic/{instance,class,part,room}%06d.png (16-bit ids), right/frame%06d.jpg (stereo),
//   timestamps.txt, imu.csv (EuRoC columns), scene.json (classes, parts, rooms, instances),
//   mesh.ply (ground-truth mesh with labels), gt_points.ply (labelled surface samples),
//   preview.png (colour | depth | instances of four frames spread over the sequence).
#include <filesystem>
#include <string>

#include <nlohmann/json_fwd.hpp>

#include "fa/core/camera.hpp"
#include "fa/sim/scene.hpp"
#include "fa/sim/sim_config.hpp"

namespace fa::sim {

struct SimSummary {
  std::filesystem::path out;
  std::string scene_name;
  std::size_t frames = 0, rooms = 0, instances = 0, classes_present = 0, triangles = 0, gt_points = 0, imu_samples = 0;
  double duration_s = 0, path_length_m = 0, loop_period_s = 0;
  double render_ms_per_frame = 0;  ///< mean render time (colour, depth, labels, right image)
  double total_s = 0;
  PinholeCamera camera;
  std::vector<std::string> rooms_list;   ///< "office 1 (office)", ...
  std::vector<std::string> classes_list; ///< class names present with instance counts
};

/// The simulator's camera for cfg (fx = fy from the horizontal field of view, centred).
PinholeCamera simCamera(const SimConfig& cfg);

/// Generates the world for cfg and writes the whole dataset to `out` (created if needed;
/// existing files are replaced atomically). Shows progress on stderr when `progress`.
SimSummary writeSyntheticDataset(const SimConfig& cfg, const std::filesystem::path& out, bool progress = true);

/// scene.json's label tables, as the readers parse them: "classes" (id, name), "parts" (id,
/// class, name), "rooms" (id, type, name, bbox), "instances" (id, class, class_id, room,
/// parts, bbox).
nlohmann::json sceneTablesJson(const Scene& scene);

/// Fills the summary's scene description: scene_name, rooms, instances, classes_present,
/// rooms_list, classes_list.
void summariseScene(const Scene& scene, SimSummary& sum);

class Trajectory;
/// What both layouts write beside the frames (mesh.ply, gt_points.ply in `out`) and the
/// summary of a written sequence: `n_frames` frames rendered in `render_s` seconds over
/// [0, t_end] of `traj`, `imu_samples` IMU samples, images from `cam`.
SimSummary finishSequence(const Scene& scene, const SimConfig& cfg, const std::filesystem::path& out, const Trajectory& traj,
                          std::size_t n_frames, std::size_t imu_samples, double t_end, double render_s, const PinholeCamera& cam);

/// Every generator setting of cfg (SimConfig::visit's names), as scene.json records it under
/// "generator_config": what rebuilds the world (fa explore).
nlohmann::json simConfigJson(const SimConfig& cfg);
/// The settings a scene folder was generated with (scene.json's "generator_config"). Throws
/// fa::InputError naming the file when it is missing, foreign, or from an fa sim that did not
/// record them (generate the scene again).
SimConfig readSceneConfig(const std::filesystem::path& scene_dir);

/// Writes the ground-truth mesh (binary PLY: vertex x y z r g b; face with instance,
/// class, part, room) and returns the number of faces written.
std::size_t writeSceneMesh(const Scene& scene, const std::filesystem::path& file);

/// Area-weighted labelled samples of the surface (binary PLY: x y z instance class part room).
std::size_t writeGtPoints(const Scene& scene, double per_m2, std::uint64_t seed, const std::filesystem::path& file);

}  // namespace fa::sim
