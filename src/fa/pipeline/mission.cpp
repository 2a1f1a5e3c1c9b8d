#include "fa/pipeline/mission.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <numeric>
#include <random>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/dataset/trajectory_io.hpp"
#include "fa/eval/mesh_distance.hpp"
#include "fa/eval/semantic_eval.hpp"
#include "fa/eval/surface_eval.hpp"
#include "fa/explore/frontiers.hpp"
#include "fa/explore/mav.hpp"
#include "fa/explore/map_view.hpp"
#include "fa/explore/planner.hpp"
#include "fa/features/encoders.hpp"
#include "fa/map/mesher.hpp"
#include "fa/pipeline/frame_source.hpp"
#include "fa/pipeline/id_sources.hpp"
#include "fa/pipeline/map_folder.hpp"
#include "fa/pipeline/pose_sources.hpp"
#include "fa/pipeline/scheduler.hpp"
#include "fa/pipeline/semantic_mapper.hpp"
#include "fa/query/query.hpp"
#include "fa/segments/segmenters.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/depth_noise.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/writer.hpp"

namespace fa::pipeline {

using json = nlohmann::json;
using explore::MapView;

namespace {

using SteadyClock = std::chrono::steady_clock;
double msSince(SteadyClock::time_point t0) { return std::chrono::duration<double, std::milli>(SteadyClock::now() - t0).count(); }

std::string lower(std::string s) {
  for (auto& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

dataset::GroundTruthTables tablesOf(const sim::Scene& s) {
  dataset::GroundTruthTables t;
  t.class_names = s.class_names;
  for (const auto& i : s.instances) {
    t.instance_class.push_back(i.class_id);
    t.instance_room.push_back(i.room_id);
  }
  for (const auto& p : s.parts) {
    t.part_names.push_back(p.name);
    int cls = 0;
    for (std::size_t c = 0; c < s.class_names.size(); ++c)
      if (s.class_names[c] == p.class_name) cls = int(c);
    t.part_class.push_back(cls);
  }
  for (const auto& r : s.rooms) {
    t.room_names.push_back(r.name);
    t.room_types.push_back(r.type);
  }
  return t;
}

json stats(std::vector<double> v) {
  if (v.empty()) return {{"median", nullptr}, {"p90", nullptr}, {"n", 0}};
  std::sort(v.begin(), v.end());
  auto q = [&](double f) { return v[std::min(v.size() - 1, std::size_t(f * double(v.size())))]; };
  return {{"median", q(0.5)}, {"p90", q(0.9)}, {"max", v.back()}, {"n", v.size()}};
}

/// What a query is about in the simulator's ground truth: the instances of that class, or
/// the rooms of that type, with area-uniform samples of their surface.
struct Target {
  std::string query;
  bool room = false;
  std::vector<std::uint32_t> instances;
  std::vector<Eigen::AlignedBox3d> boxes;  ///< the objects' or rooms' boxes (W)
  std::vector<Vec3> points;                ///< surface samples (W)
  std::vector<Eigen::Vector3f> tri_vertices;  ///< the target's triangles (W), three vertices each
  std::vector<Eigen::Vector3i> triangles;
  Eigen::AlignedBox3d region;              ///< union of the boxes, grown by 5 cm
  std::optional<double> first_seen_s, found_s;
  std::optional<bool> found_on_target;
  int queued_index = 0;
};

Target makeTarget(const sim::Scene& scene, const std::string& query, double per_m2, std::uint64_t seed) {
  Target t;
  t.query = query;
  const std::string q = lower(query);
  std::vector<char> member(scene.instances.size(), 0);
  for (std::size_t i = 1; i < scene.instances.size(); ++i)
    if (lower(scene.class_names[scene.instances[i].class_id]) == q) member[i] = 1;
  if (std::none_of(member.begin(), member.end(), [](char c) { return c; })) {
    for (const auto& r : scene.rooms)
      if (r.id && lower(r.type) == q) {
        t.room = true;
        t.boxes.push_back(r.box);
        for (std::size_t i = 1; i < scene.instances.size(); ++i)
          if (scene.instances[i].room_id == r.id) member[i] = 1;
      }
  } else {
    for (std::size_t i = 1; i < scene.instances.size(); ++i)
      if (member[i]) t.boxes.push_back(scene.instances[i].box);
  }
  for (std::size_t i = 1; i < member.size(); ++i)
    if (member[i]) t.instances.push_back(std::uint32_t(i));
  for (const auto& b : t.boxes) t.region.extend(b);
  if (!t.region.isEmpty()) t.region = Eigen::AlignedBox3d(t.region.min() - Vec3::Constant(0.05), t.region.max() + Vec3::Constant(0.05));
  // Area-uniform surface samples (stochastic rounding of area x density per triangle).
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0, 1);
  for (std::size_t k = 0; k < scene.triangles.size(); ++k) {
    const auto inst = scene.tri_instance[k];
    if (inst >= member.size() || !member[inst]) continue;
    const auto& tri = scene.triangles[k];
    const Vec3 a = scene.vertices_W[std::size_t(tri[0])].cast<double>(), b = scene.vertices_W[std::size_t(tri[1])].cast<double>(),
               c = scene.vertices_W[std::size_t(tri[2])].cast<double>();
    if (t.room) {  // a room's own shell may reach into the walls: keep what lies in its box
      const Vec3 m = (a + b + c) / 3;
      bool inside = false;
      for (const auto& box : t.boxes) inside |= Eigen::AlignedBox3d(box.min() - Vec3::Constant(0.06), box.max() + Vec3::Constant(0.06)).contains(m);
      if (!inside) continue;
    }
    const int first = int(t.tri_vertices.size());
    for (const Vec3* q : {&a, &b, &c}) t.tri_vertices.push_back(q->cast<float>());
    t.triangles.emplace_back(first, first + 1, first + 2);
    const double area = 0.5 * (b - a).cross(c - a).norm();
    const double want = area * per_m2;
    std::size_t n = std::size_t(want);
    if (U(rng) < want - double(n)) ++n;
    for (std::size_t s = 0; s < n; ++s) {
      double u = U(rng), v = U(rng);
      if (u + v > 1) u = 1 - u, v = 1 - v;
      t.points.push_back(a + u * (b - a) + v * (c - a));
    }
  }
  return t;
}

/// Completeness and accuracy of the reconstruction in the target's region (eval/surface_eval.hpp).
void scoreTarget(const Target& t, const std::vector<Vec3>& mesh_W, double tol, json& out) {
  out["completeness"] = nullptr;
  out["rmse_m"] = nullptr;
  out["rmse_to_samples_m"] = nullptr;
  out["gt_points"] = t.points.size();
  if (t.points.empty()) return;
  std::vector<Vec3> local;
  for (const auto& v : mesh_W)
    if (t.region.contains(v))
      for (const auto& b : t.boxes)
        if (Eigen::AlignedBox3d(b.min() - Vec3::Constant(tol), b.max() + Vec3::Constant(tol)).contains(v)) {
          local.push_back(v);
          break;
        }
  const eval::MeshDistance surface(t.tri_vertices, t.triangles);
  const auto score = eval::scoreSurface(local, t.points, surface, tol);
  const auto opt = [](const std::optional<double>& v) { return v ? json(*v) : json(nullptr); };
  out["completeness"] = opt(score.completeness_pct);
  out["rmse_m"] = opt(score.rmse_m);
  out["rmse_to_samples_m"] = opt(score.rmse_to_samples_m);
  out["mesh_vertices_in_region"] = local.size();
  out["mesh_vertices_scored"] = score.vertices_scored;
}

/// The simulated MAV as a frame source (and the sim backends' per-frame labels).
class MissionSource : public FrameSource, public dataset::GroundTruth {
 public:
  MissionSource(const MissionOptions& o, const sim::Scene& scene, const sim::SimConfig& simcfg)
      : o_(o), scene_(scene), sim_(simcfg), renderer_(scene, 1), cam_(sim::simCamera(simcfg)),
        mav_(o.mav, startPosition(scene, simcfg, o.mav), startYaw(scene)),
        imu_(sim_.imu_rate, sim_.gravity, sim_.acc_noise, sim_.gyr_noise, sim_.acc_bias_walk, sim_.gyr_bias_walk, o.seed),
        frontiers_(o.map.voxel_size, o.planner.frontier_cell, o.planner.frontier_margin),
        planner_(o.planner, o.mav, gainConfig(o, simcfg), o.seed, o.poses == "slam"), distance_(scene.vertices_W, scene.triangles) {
    tables_ = tablesOf(scene);
    slam_in_loop_ = o.poses == "slam";
    rate_ = slam_in_loop_ ? o.mav.slam_camera_rate_hz : o.mav.camera_rate_hz;
    t_end_ = o.minutes * 60;
    start_ = mav_.state().p_W;
    text_ = features::makeTextEncoder("sim", o.sem.sim_encoder, &tables_);
    for (const auto& q : o.queries) addQuery(q);
    for (std::size_t i = 0; i < o.scored.size(); ++i) {
      targets_.push_back(makeTarget(scene, o.scored[i], 400, 1000 + 17 * (i + o.queries.size())));
      targets_.back().queued_index = -1;
    }
    buildCoverageGrid();
    if (slam_in_loop_) levelNavigationFrame();
  }

  // ---- FrameSource ----
  const PinholeCamera& camera() const override { return cam_; }
  SensorRig rig() const override {
    SensorRig r;
    r.depth = true, r.imu = true, r.poses = true, r.instances = true;
    r.T_SC = mav_.T_BC();  // the IMU sits at the body's centre, axes along the body's (ImuSynth)
    return r;
  }
  std::size_t size() const override { return std::size_t(std::floor(t_end_ * rate_)) + 1; }
  bool next(SensorFrame& f) override;

  // ---- GroundTruth (labels of the frames still held) ----
  void load(std::size_t i, dataset::FrameLabels& out) const override {
    const auto& slot = labels_[i % labels_.size()];
    if (slot.index != i || slot.labels.instance.empty())
      throw std::logic_error(fmt::format("MissionSource: labels of frame {} are no longer held", i));
    slot.labels.instance.copyTo(out.instance);
    slot.labels.part.copyTo(out.part);
  }

  void attach(SemanticMapper* m) { mapper_ = m; }
  /// The SLAM in the loop: its belief of each frame's pose (in N) moves T_TN.
  void attachNavigation(const LiveSlamPoses* nav) { nav_ = nav; }
  /// The first frame's camera pose in N as the MAV knows it at launch: the datum's position and
  /// heading, levelled by the accelerometer at rest.
  const Transform& launchPose() const { return launch_T_NC0_; }
  /// True world from the navigation frame (identity with ground-truth poses).
  const Transform& T_TN() const { return T_TN_; }
  json report(const MapBuildResult& r, double wall_s) const;
  const explore::Mav& mav() const { return mav_; }
  void drawTopDown(const submap::SubmapManager& m, const std::filesystem::path& file) const;
  std::vector<Target>& targets() { return targets_; }
  const dataset::GroundTruthTables& tables() const { return tables_; }

 private:
  static Vec3 startPosition(const sim::Scene& s, const sim::SimConfig& c, const explore::MavConfig& m) {
    const auto& p = s.path_xy.empty() ? Eigen::Vector2d(1, 1) : s.path_xy.front();
    return {p.x(), p.y(), std::clamp(c.camera_height, m.z_min, m.z_max)};
  }
  static double startYaw(const sim::Scene& s) {
    if (s.path_xy.size() < 2) return 0;
    const Eigen::Vector2d d = s.path_xy[1] - s.path_xy[0];
    return std::atan2(d.y(), d.x());
  }
  static explore::GainConfig gainConfig(const MissionOptions& o, const sim::SimConfig& c) {
    explore::GainConfig g;
    g.azimuth = o.planner.gain_azimuth, g.polar = o.planner.gain_polar;
    g.step = o.planner.gain_step, g.range = std::min(o.planner.gain_range, o.map.far_plane);
    g.hfov = c.hfov_deg * M_PI / 180;
    const auto cam = sim::simCamera(c);
    g.vfov = 2 * std::atan(cam.height / (2 * cam.fy));
    g.pitch = o.mav.pitch_deg * M_PI / 180;
    g.near = o.map.near_plane;
    g.settled_bits = explore::entropyBits(o.map.log_odd_min);  // the planner decides where it counts
    return g;
  }
  void replan();
  /// False when the rest of the segment being flown is no longer free in the latest snapshot
  /// seen through the latest estimate (T_NT).
  bool segmentStillFree();
  /// The planner's view of the snapshot in N from where the MAV is (body_N): the start or
  /// relaunch sphere, the trusted submaps, the memo; and the robot's own body, when the map
  /// does not hold it free (a SLAM correction moved a submap's surface into it, or noise),
  /// passable moving away (MapView::assumeBodyFree). Returns whether the body was freed.
  /// exact: every lookup at the current poses (a static table that keeps small moves is
  /// refreshed but not read; an exact one is read: the same answers, faster).
  MapView planningView(const submap::SubmapManager& m, const Vec3& body_N, bool* body_freed = nullptr, bool exact = false);
  /// Explore (replan), return (planReturn) or nothing, as the mode says.
  void act();
  void publishStatus();
  void render(SensorFrame& f);
  void levelNavigationFrame();
  /// Follows the SLAM's stretches: a new one starts a relaunch, a loop closure back to older
  /// keyframes ends it. Returns true while the relaunch turns.
  bool followStretches();
  void followEstimate();
  /// What a frame taken from p_W can change: the sensor's range around it (and half a metre).
  void extendReach(const Vec3& p_W) {
    reach_.extend(p_W - Vec3::Constant(o_.map.far_plane + 0.5));
    reach_.extend(p_W + Vec3::Constant(o_.map.far_plane + 0.5));
  }
  void buildCoverageGrid();
  void sampleCoverage();
  void updateFirstSeen(const Transform& T_WC, const cv::Mat& true_depth);
  void checkFound(const submap::SubmapManager& m);
  void checkpoint();
  /// Records an event (explore.json) and tells MissionOptions::on_event at once.
  void pushEvent(json e) {
    if (o_.on_event) o_.on_event(e);
    events_.push_back(std::move(e));
  }
  /// A query of the schedule or the operator: its target (ground truth found by name in the
  /// scene, seeded by its place among the targets) and its text feature. Returns its index.
  std::size_t addQuery(const std::string& text) {
    targets_.push_back(makeTarget(scene_, text, 400, 1000 + 17 * targets_.size()));
    targets_.back().queued_index = int(query_features_.size());
    query_target_.push_back(targets_.size() - 1);
    query_features_.push_back(query::embedQuery(*text_, text, eval::imagenetTemplates()));
    return query_features_.size() - 1;
  }
  /// The operator's commands (MissionOptions::control), taken at each frame.
  void applyCommands();
  /// Mode::Returning: a path back to the launch point, when the MAV is idle.
  void planReturn();
  const std::vector<float>* currentQuery() const {
    return current_ < query_features_.size() && mode_ == Mode::Exploring ? &query_features_[current_] : nullptr;
  }
  Target& currentTarget() { return targets_[query_target_[current_]]; }
  const Target& currentTarget() const { return targets_[query_target_[current_]]; }
  static const char* toString(int m) {
    static const char* names[] = {"exploring", "hovering", "returning", "home"};
    return names[m];
  }

  const MissionOptions& o_;
  const sim::Scene& scene_;
  sim::SimConfig sim_;
  sim::Renderer renderer_;
  PinholeCamera cam_;
  explore::Mav mav_;
  explore::ImuSynth imu_;
  explore::FrontierMap frontiers_;
  explore::ExplorationPlanner planner_;
  eval::MeshDistance distance_;
  dataset::GroundTruthTables tables_;
  std::unique_ptr<features::TextEncoder> text_;
  SemanticMapper* mapper_ = nullptr;
  // The SLAM in the loop (poses = slam).
  bool slam_in_loop_ = false;
  const LiveSlamPoses* nav_ = nullptr;
  Transform launch_T_NC0_ = Transform::Identity();
  Transform T_TN_ = Transform::Identity();       // true world from N
  Transform T_NT_ = Transform::Identity();       // T_TN_^-1, kept with it
  Transform last_true_T_WC_ = Transform::Identity();  // the last frame's true camera pose
  std::vector<double> nav_error_m_;              // per frame: the estimate's position error as the planner sees it (unaligned)
  std::vector<Vec3> flown_nav_;                  // the flight as the MAV believes it (N)
  double rate_ = 5, t_end_ = 300;
  Vec3 start_;
  std::size_t index_ = 0;
  bool started_ = false, done_ = false;
  std::string end_reason_ = "time limit";
  double next_replan_t_ = 0, next_stats_t_ = 0, next_progress_t_ = 0, next_checkpoint_t_ = 0, next_clearance_t_ = 0;
  int no_candidate_ = 0;
  // Targets and the query schedule.
  std::vector<Target> targets_;
  std::vector<std::vector<float>> query_features_;
  std::vector<std::size_t> query_target_;  // per query: its entry of targets_
  std::size_t current_ = 0;
  // What the MAV does: explore (the planner), hover (an operator's stop), return to the
  // launch point (an operator's return), or rest there after the return.
  enum Mode { Exploring, Hovering, Returning, Home };
  Mode mode_ = Exploring;
  std::optional<double> next_return_t_;  // Returning: when to (re)try a path home
  bool return_blocked_ = false;
  json events_ = json::array();
  // Render buffers, kept across frames.
  sim::RenderBuffers buf_;
  struct LabelSlot {
    std::size_t index = std::size_t(-1);
    dataset::FrameLabels labels;
  };
  std::array<LabelSlot, 8> labels_;
  // Measurements.
  std::vector<double> planning_ms_, frontier_ms_, frontier_ms_per_frame_, render_ms_, sample_ms_, gain_ms_, path_ms_, clear_ms_, gains_;
  std::vector<double> frontier_cells_examined_;
  double min_clearance_ = 1e9, path_m_ = 0, min_clearance_t_ = 0;
  Vec3 min_clearance_at_ = Vec3::Zero();
  std::size_t collisions_ = 0, replans_ = 0, frames_since_update_ = 0, body_freed_ = 0, brakes_ = 0;
  // Tracking losses (the SLAM in the loop): lost since lost_since_, braked after
  // mission.lost_brake_s, turning in place after mission.lost_search_s.
  std::optional<double> lost_since_;
  std::size_t lost_brakes_ = 0, lost_turns_ = 0;
  double lost_s_ = 0;
  // A relaunch after a loss that opened a stretch (LiveSlamPoses::connectedSince): the MAV
  // turns a full circle where it tracked again, then plans as at launch, the sphere of
  // mav.start_free_radius around that point (N) taken as free where unknown.
  std::uint64_t trusted_since_ = 0;
  std::optional<Vec3> relaunch_N_;
  int relaunch_turns_ = 0;
  bool relaunching_ = false;
  std::size_t relaunches_ = 0;
  std::vector<double> revalidate_ms_;
  explore::CellCache cell_cache_{19};  // the planner's lookups, memoised per view (kept: allocated once)
  explore::StaticCells static_cells_{20, 10, o_.planner.static_move_tolerance};  // the lookups of the submaps that stopped changing, across views
  std::vector<double> cache_hit_rate_;
  std::vector<double> static_hit_rate_, static_members_;  // per replanning (explore::StaticCells)
  std::size_t static_hits_ = 0, static_misses_ = 0, static_resets_ = 0;  // the table's counts at the last replanning
  // The last re-check that passed: the same snapshot, estimate and segment need no other.
  const submap::SubmapManager* checked_map_ = nullptr;
  Transform checked_T_NT_ = Transform::Identity();
  Vec3 checked_end_ = Vec3::Constant(std::nan(""));
  bool in_collision_ = false;
  Vec3 last_p_ = Vec3::Zero();
  std::vector<Vec3> flown_;
  json volume_ = json::array();
  std::vector<Vec3> coverage_pts_;     // cell centres of the building's bounds
  std::vector<char> coverage_free_;    // truly free (no surface within half a cell diagonal)
  std::size_t true_free_ = 0;
  std::optional<double> t90_;
  double coverage_ = 0, explored_m3_ = 0;
  Eigen::AlignedBox3d reach_;  // what the frames since the last frontier update could change
  std::vector<explore::Candidate> last_candidates_;
  std::vector<explore::SemanticCube> last_cubes_;
  std::vector<std::pair<double, std::size_t>> rss_;  // (sim s, current RSS)
  std::vector<std::pair<double, std::size_t>> map_bytes_;
};

/// The box of the building's rooms (room 0 is the outside).
Eigen::AlignedBox3d buildingBox(const sim::Scene& scene) {
  Eigen::AlignedBox3d b;
  for (const auto& r : scene.rooms)
    if (r.id) b.extend(r.box);
  return b;
}

void MissionSource::buildCoverageGrid() {
  const Eigen::AlignedBox3d b = buildingBox(scene_);
  const double c = o_.mission.coverage_cell;
  const double half_diag = c * std::sqrt(3.0) / 2;
  for (double z = b.min().z() + c / 2; z < b.max().z(); z += c)
    for (double y = b.min().y() + c / 2; y < b.max().y(); y += c)
      for (double x = b.min().x() + c / 2; x < b.max().x(); x += c) {
        const Vec3 p(x, y, z);
        bool in_room = false;
        for (const auto& r : scene_.rooms) in_room |= r.id && r.box.contains(p);
        if (!in_room) continue;
        coverage_pts_.push_back(p);
        const bool free = distance_.distance(p, half_diag) >= half_diag;
        coverage_free_.push_back(free);
        true_free_ += free;
      }
}

void MissionSource::sampleCoverage() {
  const auto snap = mapper_->latest();
  if (!snap) return;
  const MapView view(*snap->submaps);
  const int scale = 0;
  std::size_t known = 0, known_free = 0;
  for (std::size_t i = 0; i < coverage_pts_.size(); ++i) {
    const auto s = view.state(T_NT_ * coverage_pts_[i], scale);  // the true cells in the map's frame
    if (s == map::Occupancy::Unknown) continue;
    ++known;
    known_free += coverage_free_[i] && s == map::Occupancy::Free;
  }
  const double cv3 = std::pow(o_.mission.coverage_cell, 3);
  explored_m3_ = double(known) * cv3;
  coverage_ = true_free_ ? double(known_free) / double(true_free_) : 0;
  const double t = mav_.state().t;
  if (!t90_ && coverage_ >= 0.9) t90_ = t;
  volume_.push_back({{"t_s", t}, {"explored_m3", explored_m3_}, {"coverage", coverage_}});
  rss_.push_back({t, currentRssBytes()});
  map_bytes_.push_back({t, snap->submaps->mapBytes()});
}

void MissionSource::updateFirstSeen(const Transform& T_WC, const cv::Mat& true_depth) {
  const Transform T_CW = T_WC.inverse();
  const double t = mav_.state().t;
  for (auto& tg : targets_) {
    if (tg.first_seen_s || tg.points.empty()) continue;
    std::size_t seen = 0;
    for (const auto& p : tg.points) {
      const Vec3 q = T_CW * p;
      if (q.z() < o_.map.near_plane || q.z() > o_.map.far_plane) continue;
      const int u = int(std::floor(cam_.fx * q.x() / q.z() + cam_.cx)), v = int(std::floor(cam_.fy * q.y() / q.z() + cam_.cy));
      if (u < 0 || v < 0 || u >= cam_.width || v >= cam_.height) continue;
      const float d = true_depth.at<float>(v, u);
      seen += d > 0 && std::abs(double(d) - q.z()) < 0.05;
    }
    if (double(seen) >= o_.mission.first_seen_share * double(tg.points.size())) tg.first_seen_s = t;
  }
}

void MissionSource::checkFound(const submap::SubmapManager& m) {
  const auto* q = currentQuery();
  if (!q) return;
  Target& tg = currentTarget();
  if (tg.found_s) return;
  // The best-scoring segment above beta with enough voxels, over every submap.
  float best = -1;
  std::size_t best_i = 0, best_r = 0;
  for (std::size_t i = 0; i < m.size(); ++i) {
    const auto& s = m.submap(i);
    const auto act = query::activations(s.segments, *q);
    for (std::size_t r = 0; r < act.size(); ++r)
      if (act[r] >= o_.planner.beta && s.segments.segments()[r].voxels >= std::uint32_t(o_.planner.found_min_voxels) && act[r] > best)
        best = act[r], best_i = i, best_r = r;
  }
  if (best < 0) return;
  const auto& s = m.submap(best_i);
  const auto& info = s.segments.segments()[best_r];
  const Vec3 c_W = T_TN_ * (s.T_WK * info.centroid_K);  // where it truly is
  bool on = false;
  for (const auto& b : tg.boxes) on |= Eigen::AlignedBox3d(b.min() - Vec3::Constant(0.2), b.max() + Vec3::Constant(0.2)).contains(c_W);
  tg.found_s = mav_.state().t;
  tg.found_on_target = on;
  pushEvent({{"event", "found"}, {"t_s", *tg.found_s}, {"query", tg.query}, {"score", best}, {"segment", info.id},
                     {"submap", best_i}, {"centroid_W", {c_W.x(), c_W.y(), c_W.z()}}, {"voxels", info.voxels}, {"on_target", on}});
  if (o_.progress)
    fmt::print(stderr, "explore: t={:.1f}s found '{}' (score {:.3f}, {} voxels, {} the true object)\n", *tg.found_s, tg.query, best,
               info.voxels, on ? "on" : "NOT on");
  if (o_.until_found && current_ + 1 < query_features_.size()) {
    ++current_;
    pushEvent({{"event", "query"}, {"t_s", mav_.state().t}, {"query", currentTarget().query}, {"source", "schedule"}});
    if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s now exploring under '{}'\n", mav_.state().t, currentTarget().query);
  }
}

void MissionSource::replan() {
  mapper_->publish();
  const auto snap = mapper_->latest();
  const auto fs = frontiers_.update(*snap->submaps, snap->changes, reach_);
  reach_.setEmpty();
  extendReach(T_NT_ * mav_.state().p_W);  // in the map's frame
  frontier_ms_.push_back(fs.ms);
  frontier_ms_per_frame_.push_back(fs.ms / double(std::max<std::size_t>(1, frames_since_update_)));
  frontier_cells_examined_.push_back(double(fs.cells_examined));
  frames_since_update_ = 0;
  checkFound(*snap->submaps);
  // The planner works in the map's frame N: where the MAV will rest and its yaw as the
  // estimate has them; the chosen path goes back to the controller through the same T_TN.
  const double yaw_TN = std::atan2(T_TN_.linear()(1, 0), T_TN_.linear()(0, 0));
  const Vec3 from_T = mav_.nextStop();
  const Vec3 from = T_NT_ * from_T;
  bool freed = false;
  MapView view = planningView(*snap->submaps, from, &freed);
  body_freed_ += freed;
  const auto global = frontiers_.global(*snap->submaps, view.trustedFrom());
  const auto plan = planner_.plan(view, global, from, mav_.state().yaw - yaw_TN, currentQuery());
  ++replans_;
  if (const auto n = cell_cache_.hits() + cell_cache_.misses()) cache_hit_rate_.push_back(double(cell_cache_.hits()) / double(n));
  {
    // The static table's counts run on until a reset (which zeroes them).
    const auto& t = static_cells_.cells();
    const bool was_reset = static_cells_.resets() != static_resets_;
    static_resets_ = static_cells_.resets();
    const std::size_t h0 = was_reset ? 0 : static_hits_, m0 = was_reset ? 0 : static_misses_;
    if (const auto n = (t.hits() - h0) + (t.misses() - m0)) static_hit_rate_.push_back(double(t.hits() - h0) / double(n));
    static_hits_ = t.hits(), static_misses_ = t.misses();
    static_members_.push_back(double(static_cells_.members().size()));
  }
  planning_ms_.push_back(plan.stats.total_ms);
  sample_ms_.push_back(plan.stats.sample_ms);
  gain_ms_.push_back(plan.stats.gain_ms);
  gains_.push_back(double(plan.stats.gains));
  path_ms_.push_back(plan.stats.path_ms);
  clear_ms_.push_back(plan.stats.clear_ms);
  last_candidates_ = plan.candidates;
  last_cubes_ = plan.cubes;
  if (plan.best) {
    no_candidate_ = 0;
    std::vector<Vec3> path_T{from_T};
    if (!plan.best->in_place)
      for (std::size_t k = 1; k < plan.best->path.size(); ++k) path_T.push_back(T_TN_ * plan.best->path[k]);
    mav_.setPath(path_T, plan.best->yaw + yaw_TN);
  } else {
    ++no_candidate_;
    mav_.stopAtNextVertex();
    if (no_candidate_ >= o_.planner.explored_after) {
      done_ = true;
      end_reason_ = "explored";
    }
  }
  next_replan_t_ = mav_.state().t + o_.planner.replan_period;
  publishStatus();
}

void MissionSource::publishStatus() {
  if (o_.on_status) {
    const auto& p = mav_.state().p_W;
    const Vec3 g = mav_.remainingPath().back();
    json st = {{"t_s", mav_.state().t}, {"query", current_ < query_features_.size() ? json(currentTarget().query) : json(nullptr)},
               {"mode", toString(mode_)},
               {"position_W", {p.x(), p.y(), p.z()}}, {"goal_W", {g.x(), g.y(), g.z()}}, {"explored_m3", explored_m3_},
               {"coverage", coverage_}, {"replans", replans_}, {"collisions", collisions_}, {"done", done_}};
    json found = json::array();
    for (const auto& tg : targets_)
      if (tg.found_s) found.push_back({{"query", tg.query}, {"t_s", *tg.found_s}, {"on_target", tg.found_on_target.value_or(false)}});
    st["found"] = found;
    o_.on_status(st);
  }
}

MapView MissionSource::planningView(const submap::SubmapManager& m, const Vec3& body_N, bool* body_freed, bool exact) {
  MapView view(m);
  cell_cache_.clear();  // a new snapshot, estimate or trust: nothing memoised holds
  if (o_.planner.memo) view.setCache(&cell_cache_);
  // The sphere taken as free where unknown: at the launch point, or after a loss that opened
  // a stretch, at the point of the relaunch (the free space from before it is not trusted).
  view.assumeFree(relaunch_N_ ? *relaunch_N_ : start_, o_.mav.start_free_radius);
  if (nav_) view.trustFreeFrom(trusted_since_);
  if (o_.planner.memo && o_.planner.static_memo) {
    static_cells_.refresh(m, view.trustedFrom());
    if (!exact || static_cells_.exact()) view.setStatic(&static_cells_);
  }
  Eigen::AlignedBox3d bounds = frontiers_.observedBounds();
  bounds.extend(start_ - Vec3::Constant(1)), bounds.extend(start_ + Vec3::Constant(1));
  view.setBounds(bounds);
  const double body_r = o_.mav.radius + o_.mav.safety_margin;
  const bool freed = !view.freeSphere(body_N, body_r);
  if (freed) view.assumeBodyFree(body_N, body_r);
  if (body_freed) *body_freed = freed;
  return view;
}

bool MissionSource::segmentStillFree() {
  // The segment was free when it was planned; since then the map has grown (a surface seen
  // late, a thin board) and, with the SLAM in the loop, the estimate and the submaps have
  // moved. What is left of it, from where the MAV is, is checked like a planned path, in the
  // map's frame through today's T_NT.
  if (!mav_.flying() || mav_.braking()) return true;
  const auto snap = mapper_->latest();
  if (!snap) return true;
  const Vec3 end_T = mav_.nextStop();
  if (snap->submaps.get() == checked_map_ && T_NT_.isApprox(checked_T_NT_, 0) && end_T == checked_end_) return true;
  const auto t0 = SteadyClock::now();
  const double body_r = o_.mav.radius + o_.mav.safety_margin;
  const Vec3 from = T_NT_ * mav_.state().p_W, to = T_NT_ * end_T;
  // The body freed as a replanning does; at the current poses (with
  // planner.static_move_tolerance the static table's kept lookups may lag a member's moves).
  MapView view = planningView(*snap->submaps, from, nullptr, true);
  const bool ok = view.freeSegment(from, to, body_r);
  revalidate_ms_.push_back(msSince(t0));
  if (ok) checked_map_ = snap->submaps.get(), checked_T_NT_ = T_NT_, checked_end_ = end_T;
  return ok;
}

void MissionSource::act() {
  if (mode_ == Exploring) replan();
  else if (mode_ == Returning) planReturn();
}

void MissionSource::applyCommands() {
  if (!o_.control) return;
  const auto c = o_.control->take();
  const double t = mav_.state().t;
  if (c.query) {
    // Explore under the operator's query from now on: a target scored like the scheduled
    // ones (its ground truth found by name in the scene, when it is there).
    current_ = addQuery(*c.query);
    mode_ = Exploring;
    no_candidate_ = 0;
    next_replan_t_ = t;  // at once
    pushEvent({{"event", "query"}, {"t_s", t}, {"query", *c.query}, {"source", "operator"}});
    if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s the operator asks for '{}'\n", t, *c.query);
  }
  if (c.motion != MissionControl::Motion::None) {
    const bool stop = c.motion == MissionControl::Motion::Stop;
    mode_ = stop ? Hovering : Returning;
    if (mav_.flying() && !mav_.braking()) mav_.brake();
    next_return_t_ = t;
    pushEvent({{"event", stop ? "stop" : "return"}, {"t_s", t}, {"source", "operator"}});
    if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s the operator asks to {}\n", t, stop ? "stop: hovering" : "return to the launch point");
  }
  if (c.query || c.motion != MissionControl::Motion::None) publishStatus();
}

void MissionSource::planReturn() {
  // Back to the launch point (N's origin datum: start_) along known free space, the same
  // checks as any path; when there is none yet (the way back not trusted after a loss, or
  // blocked), tried again every replanning period while hovering.
  const double t = mav_.state().t;
  const Vec3 from_T = mav_.nextStop(), from = T_NT_ * from_T;
  if ((from - start_).norm() <= planner_.paths().config().goal_radius + o_.planner.goal_tolerance) {  // where a path there ends
    mode_ = Home;
    next_return_t_.reset();
    pushEvent({{"event", "home"}, {"t_s", t}});
    if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s back at the launch point: hovering\n", t);
    publishStatus();
    return;
  }
  mapper_->publish();
  const auto snap = mapper_->latest();
  MapView view = planningView(*snap->submaps, from);
  const auto path = planner_.pathTo(view, from, start_);
  if (path) {
    std::vector<Vec3> path_T{from_T};
    for (std::size_t k = 1; k < path->size(); ++k) path_T.push_back(T_TN_ * (*path)[k]);
    mav_.setPath(path_T, mav_.state().yaw);
    next_return_t_ = t;  // at the end of this path: home, or the rest of the way
    pushEvent({{"event", "return_path"}, {"t_s", t}, {"length_m", explore::pathLength(*path)}});
  } else {
    next_return_t_ = t + o_.planner.replan_period;
    if (!return_blocked_) pushEvent({{"event", "return_blocked"}, {"t_s", t}});
  }
  return_blocked_ = !path;
  publishStatus();
}

bool MissionSource::followStretches() {
  if (!nav_) return false;
  const double t = mav_.state().t;
  if (nav_->connectedSince() != trusted_since_) {
    trusted_since_ = nav_->connectedSince();
    if (trusted_since_ > 0) {
      // What was mapped before the loss may be off by its drift. Where the MAV is now is the
      // new stretch's launch point: turn a full circle there (mav.yaw_rate_max), so the map
      // holds what is around it, and plan as at launch.
      relaunch_N_ = T_NT_ * mav_.state().p_W;
      relaunch_turns_ = 4;
      relaunching_ = true;
      ++relaunches_;
      if (mav_.flying() && !mav_.braking()) mav_.brake();
      pushEvent({{"event", "relaunch"}, {"t_s", t}, {"trusted_from_keyframe", trusted_since_}});
      if (o_.progress)
        fmt::print(stderr, "explore: t={:.1f}s the SLAM did not relocalise after the loss: relaunching here (free space from keyframe {} on)\n", t,
                   trusted_since_);
    } else {
      relaunch_N_.reset();
      relaunch_turns_ = 0;
      pushEvent({{"event", "rejoined"}, {"t_s", t}});
      if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s a loop closure tied the map from before the loss again\n", t);
    }
  }
  if (!relaunching_) return false;
  if (mav_.idle()) {
    if (relaunch_turns_ == 0) {
      relaunching_ = false;
      return false;
    }
    mav_.setPath({mav_.state().p_W}, mav_.state().yaw + M_PI / 2);  // a quarter turn in place
    --relaunch_turns_;
  }
  return true;
}

void MissionSource::levelNavigationFrame() {
  // The MAV rests rest_s before launch: the accelerometer's mean reading is the specific
  // force -g in S (acc_S = R_WS^T (a_W - g_W) with a_W = 0), i.e. "up". N is the launch
  // datum's position and heading with z along that up: the minimal rotation taking up_S to
  // N's z, then the heading about it. The samples are the same sensor's (same noise, same
  // biases) but go to the levelling only, not to the SLAM.
  Vec3 acc = Vec3::Zero();
  const int n = std::max(1, int(std::lround(o_.mission.rest_s * imu_.rate())));
  for (int k = 0; k < n; ++k) acc += imu_.sample(mav_.state()).acc_S;
  const Vec3 up_S = acc.normalized();
  const Mat3 R_level = Eigen::Quaterniond::FromTwoVectors(up_S, Vec3::UnitZ()).toRotationMatrix();
  const Mat3 R_NS = Eigen::AngleAxisd(mav_.state().yaw, Vec3::UnitZ()).toRotationMatrix() * R_level;
  const Transform T_SC = mav_.T_BC();
  launch_T_NC0_ = makeTransform(R_NS * T_SC.linear(), mav_.state().p_W + R_NS * T_SC.translation());
}

void MissionSource::followEstimate() {
  // The SLAM has just placed the previous frame (the mapper places a frame before asking for
  // the next): its belief T_NC of that frame, taken at the true pose T_WC, gives the error
  // T_TN = T_WC T_NC^-1 the next replanning sees the world through.
  if (!nav_ || !nav_->lastEstimate()) return;
  const Transform& T_NC = *nav_->lastEstimate();
  if (!T_NC.matrix().allFinite()) return;
  T_TN_ = last_true_T_WC_ * T_NC.inverse();
  T_NT_ = T_TN_.inverse();
  nav_error_m_.push_back((T_NC.translation() - last_true_T_WC_.translation()).norm());
}

void MissionSource::render(SensorFrame& f) {
  const auto t0 = SteadyClock::now();
  const Transform T_WC = mav_.cameraPose();  // the true camera (W = the true world)
  const Transform T_NC = T_NT_ * T_WC;  // as the MAV believes it
  last_true_T_WC_ = T_WC;
  renderer_.render(cam_, T_WC, buf_, true, true);
  sim::applyDepthNoise(sim_, buf_.depth, buf_.cos_incidence, o_.seed * 1000003ULL + index_, f.depth);
  buf_.colour.copyTo(f.colour);
  auto& slot = labels_[index_ % labels_.size()];
  slot.index = index_;
  buf_.instance.convertTo(slot.labels.instance, CV_32S);
  buf_.part.convertTo(slot.labels.part, CV_32S);
  f.index = index_;
  f.timestamp = mav_.state().t;
  f.T_WC = T_WC;
  render_ms_.push_back(msSince(t0));
  extendReach(T_NC.translation());  // in the map's frame
  updateFirstSeen(T_WC, buf_.depth);
}

bool MissionSource::next(SensorFrame& f) {
  if (!mapper_) throw std::logic_error("MissionSource: no mapper attached");
  f.imu.clear();
  if (!started_) {
    started_ = true;
    mapper_->publish();  // the first snapshot: change tracking on from the very first frame
    flown_.push_back(mav_.state().p_W);
    flown_nav_.push_back(mav_.state().p_W);
    last_p_ = mav_.state().p_W;
    render(f);
    f.imu.push_back(imu_.sample(mav_.state()));
    ++index_;
    return true;
  }
  ++frames_since_update_;
  if (done_) return false;
  followEstimate();
  const double t = mav_.state().t;
  if (t >= next_stats_t_) {
    sampleCoverage();
    next_stats_t_ = t + o_.mission.stats_every_s;
  }
  applyCommands();
  // The SLAM lost track: where the MAV is and what its map says around it are dead
  // reckoning now. No replanning; the MAV flies on along its segment (checked free before the
  // loss) for lost_brake_s, then brakes and hovers, and after lost_search_s turns in place to
  // show the camera something to track; it replans once the SLAM tracks again.
  const bool lost = o_.mission.hold_when_lost && nav_ && nav_->lastEstimate() && !nav_->lastTracked();
  if (lost) {
    if (!lost_since_) {
      lost_since_ = t;
      pushEvent({{"event", "lost"}, {"t_s", t}});
      if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s the SLAM lost track: no replanning\n", t);
    }
    if (t - *lost_since_ >= o_.mission.lost_brake_s && mav_.flying() && !mav_.braking()) {
      mav_.brake();
      ++lost_brakes_;
      if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s lost for {:.1f} s: braking, holding position\n", t, t - *lost_since_);
    } else if (mav_.idle() && t - *lost_since_ >= o_.mission.lost_search_s) {
      mav_.setPath({mav_.state().p_W}, mav_.state().yaw + o_.mission.lost_search_deg * M_PI / 180);  // a turn in place moves no part of the body
      ++lost_turns_;
    }
  } else if (lost_since_) {
    lost_s_ += t - *lost_since_;
    pushEvent({{"event", "tracking"}, {"t_s", t}, {"lost_s", t - *lost_since_}});
    if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s tracking again after {:.1f} s\n", t, t - *lost_since_);
    lost_since_.reset();
    if (!followStretches()) act();
  } else if (followStretches()) {
    // Relaunching: turning in place.
  } else if (o_.mission.revalidate && !segmentStillFree()) {
    // The segment being flown no longer free: stop on it at once and replan from the rest point.
    mav_.brake();
    ++brakes_;
    pushEvent({{"event", "brake"}, {"t_s", t}});
    if (o_.progress) fmt::print(stderr, "explore: t={:.1f}s the segment ahead is no longer free: braking\n", t);
    act();
  } else if (mode_ == Exploring && ((mav_.idle() && no_candidate_ == 0) || t >= next_replan_t_)) {
    // Replan when the goal is reached (after a replanning that found nothing: when its period is up).
    replan();
  } else if (mode_ == Returning && mav_.idle() && next_return_t_ && t >= *next_return_t_) {
    planReturn();
  }
  if (done_) return false;
  if (o_.mission.checkpoint_s > 0 && o_.write_map && t >= next_checkpoint_t_) {
    if (t > 0) checkpoint();
    next_checkpoint_t_ = t + o_.mission.checkpoint_s;
  }
  if (o_.progress && t >= next_progress_t_) {
    const auto& p = mav_.state().p_W;
    const Vec3 g = mav_.remainingPath().back();
    fmt::print(stderr, "explore: t={:6.1f}s explored {:6.1f} m3 coverage {:5.1f}% at ({:.1f} {:.1f} {:.1f}) goal ({:.1f} {:.1f} {:.1f}) query '{}' frames {}\n", t,
               explored_m3_, 100 * coverage_, p.x(), p.y(), p.z(), g.x(), g.y(), g.z(),
               current_ < query_features_.size() ? currentTarget().query : std::string("-"), index_);
    next_progress_t_ = t + o_.mission.progress_every_s;
  }
  // Fly one camera period at the IMU rate.
  const double period = 1 / rate_;
  const int steps = std::max(1, int(std::lround(period * imu_.rate())));
  const double dt = period / steps;
  for (int k = 0; k < steps; ++k) {
    mav_.advance(dt);
    const auto& s = mav_.state();
    f.imu.push_back(imu_.sample(s));
    path_m_ += (s.p_W - last_p_).norm();
    last_p_ = s.p_W;
    if (s.t >= next_clearance_t_) {
      const double d = distance_.distance(s.p_W, 1.0);
      if (d < min_clearance_) min_clearance_ = d, min_clearance_at_ = s.p_W, min_clearance_t_ = s.t;
      const bool hit = d < o_.mav.radius;
      if (hit && !in_collision_) ++collisions_;
      in_collision_ = hit;
      flown_.push_back(s.p_W);
      flown_nav_.push_back(T_NT_ * s.p_W);
      next_clearance_t_ = s.t + o_.mission.clearance_every_s;
    }
  }
  if (mav_.state().t >= t_end_ - 1e-9) done_ = true;  // this frame is the last
  render(f);
  ++index_;
  return true;
}

void MissionSource::checkpoint() {
  // The map as the last snapshot holds it, written beside the final folder and swapped in.
  const auto snap = mapper_->latest();
  if (!snap) return;
  // The snapshot's own save (every file atomic) into a fresh folder, renamed over the previous
  // checkpoint: a crash leaves the old checkpoint or the new one, never half of one.
  const auto dir = o_.out / "checkpoint", tmp = o_.out / "checkpoint.tmp";
  std::error_code ec;
  std::filesystem::remove_all(tmp, ec);
  snap->submaps->save(tmp);
  std::filesystem::remove_all(dir, ec);
  std::filesystem::rename(tmp, dir);
  pushEvent({{"event", "checkpoint"}, {"t_s", mav_.state().t}, {"frames", snap->frames}});
}

json MissionSource::report(const MapBuildResult& r, double wall_s) const {
  json j;
  j["sim_s"] = mav_.state().t;
  j["wall_s"] = wall_s;
  j["realtime_factor"] = wall_s > 0 ? mav_.state().t / wall_s : 0;
  j["end"] = end_reason_;
  j["frames"] = index_;
  j["camera_rate_hz"] = rate_;
  j["collisions"] = collisions_;
  j["min_clearance_m"] = min_clearance_ < 1e8 ? json(min_clearance_) : json(nullptr);
  j["min_clearance_at"] = {{"t_s", min_clearance_t_}, {"p_W", {min_clearance_at_.x(), min_clearance_at_.y(), min_clearance_at_.z()}}};
  j["robot_radius_m"] = o_.mav.radius;
  j["failed"] = collisions_ > 0;
  j["explored_m3"] = explored_m3_;
  j["coverage"] = coverage_;
  j["time_to_90_coverage_s"] = t90_ ? json(*t90_) : json(nullptr);
  j["path_m"] = path_m_;
  j["replans"] = replans_;
  j["replans_body_freed"] = body_freed_;  // replannings whose start the map did not hold free (MapView::assumeBodyFree)
  const Vec3& p_end = mav_.state().p_W;
  j["start_W"] = {start_.x(), start_.y(), start_.z()};  // the launch point and where the MAV ended (the true world)
  j["end_W"] = {p_end.x(), p_end.y(), p_end.z()};
  j["mode"] = toString(mode_);  // at the end: exploring, hovering (an operator's stop), returning, home
  j["brakes"] = brakes_;  // segments found no longer free while flown (mission.revalidate)
  j["revalidate_ms"] = stats(revalidate_ms_);
  if (slam_in_loop_) {
    // Tracking losses: brakes to a hover (mission.hold_when_lost), turns in place, sim time spent lost,
    // and the keyframe from which free space was still trusted at the end (0: all of it).
    j["lost"] = {{"brakes", lost_brakes_}, {"turns", lost_turns_},
                 {"lost_s", lost_s_ + (lost_since_ ? mav_.state().t - *lost_since_ : 0.0)},
                 {"trusted_from_keyframe", trusted_since_}, {"losses_tracked_out_of", nav_ ? nav_->stretches().losses() : 0},
                 {"relaunches", relaunches_}};
  }
  j["planning_ms"] = stats(planning_ms_);
  j["planning_cache_hit_rate"] = stats(cache_hit_rate_);  // the memo of the planner's lookups (explore::CellCache), per replanning
  // The lookups kept across replannings for the submaps that stopped changing (explore::StaticCells).
  j["planning_static"] = {{"hit_rate", stats(static_hit_rate_)}, {"members", stats(static_members_)}, {"resets", static_cells_.resets()}, {"moves_kept", static_cells_.movesKept()}};
  j["planning_split_ms"] = {{"sample", stats(sample_ms_)}, {"gain", stats(gain_ms_)}, {"paths", stats(path_ms_)}, {"clear", stats(clear_ms_)}};
  j["planning_gains"] = stats(gains_);  // candidates whose gain was computed, per replanning (planner.lazy_gain)
  // Paths that kept mav.slam_clearance (SLAM in the loop), and those that had to fall back to the bare radius.
  j["paths_clearance"] = {{"preferred", planner_.paths().preferredPaths()}, {"fallback", planner_.paths().fallbackPaths()}};
  if (const auto* cl = planner_.clearer())
    j["paths_refined"] = {{"refined", cl->counts().refined}, {"unchanged", cl->counts().unchanged}, {"not_clearer", cl->counts().not_clearer}, {"invalid", cl->counts().invalid}};
  const auto& pc = planner_.paths().counts();
  j["path_searches"] = {{"straight", pc.straight}, {"searched", pc.searched}, {"found", pc.found}, {"on_kept_tree", pc.on_kept_tree}};
  j["frontier_ms"] = stats(frontier_ms_per_frame_);
  j["frontier_update_ms"] = stats(frontier_ms_);
  j["frontier_cells_examined"] = stats(frontier_cells_examined_);
  j["render_ms"] = stats(render_ms_);
  if (slam_in_loop_) j["nav_error_m"] = stats(nav_error_m_);
  for (const char* k : {"integrate", "segment", "encode", "track", "fuse", "render_ids", "publish", "geometry"})
    if (r.timing_ms.count(k)) j["map_ms"][k] = stats(r.timing_ms.at(k));
  // Where the wall time went: rendering the camera (the simulator), the per-frame mapper's
  // stages, the planner (frontier updates included); the rest is the loop itself, the IMU,
  // clearance and coverage bookkeeping.
  auto total_s = [](const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0) / 1000; };
  double map_s = 0;
  for (const auto& [stage, v] : r.timing_ms) map_s += total_s(v);
  const double plan_s = total_s(planning_ms_) + total_s(frontier_ms_);
  j["split_s"] = {{"render", total_s(render_ms_)}, {"map", map_s}, {"plan", plan_s},
                  {"other", std::max(0.0, wall_s - total_s(render_ms_) - map_s - plan_s)}};
  j["peak_rss_bytes"] = peakRssBytes();
  json over = json::array();
  for (std::size_t i = 0; i < rss_.size(); ++i)
    over.push_back({{"t_s", rss_[i].first}, {"rss_bytes", rss_[i].second}, {"map_bytes", map_bytes_[i].second}});
  j["memory_over_time"] = over;
  j["volume_over_time"] = volume_;
  j["events"] = events_;
  json cands = json::array();
  for (const auto& c : last_candidates_)
    cands.push_back({{"p_W", {c.p_W.x(), c.p_W.y(), c.p_W.z()}}, {"gain", c.evaluated ? json(c.gain) : json(nullptr)},
                     {"weight", c.weight}, {"utility", c.utility}, {"reachable", c.reachable}, {"in_place", c.in_place},
                     {"semantic", c.semantic}, {"yaw", c.evaluated ? json(c.yaw) : json(nullptr)}});
  j["last_candidates"] = cands;
  return j;
}

cv::Point toPx(const Vec3& p, const Eigen::AlignedBox3d& b, double ppm, int h) {
  return {int((p.x() - b.min().x()) * ppm), h - 1 - int((p.y() - b.min().y()) * ppm)};
}

void MissionSource::drawTopDown(const submap::SubmapManager& m, const std::filesystem::path& file) const {
  Eigen::AlignedBox3d b = buildingBox(scene_);
  b = Eigen::AlignedBox3d(b.min() - Vec3(0.5, 0.5, 0), b.max() + Vec3(0.5, 0.5, 0));
  const double ppm = 40;  // px per metre
  const int w = int(b.sizes().x() * ppm) + 1, h = int(b.sizes().y() * ppm) + 1;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(40, 40, 40));  // unknown: dark grey
  // Per pixel column, from the map: occupied anywhere in the flight band -> black, free -> white.
  const MapView view(m);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const double x = b.min().x() + (u + 0.5) / ppm, y = b.min().y() + (h - 1 - v + 0.5) / ppm;
      bool occ = false, fr = false;
      for (double z = o_.mav.z_min - 0.3; z <= o_.mav.z_max + 0.3; z += 0.2) {
        const auto s = view.state(T_NT_ * Vec3(x, y, z), 1);  // the true world's points in the map's frame
        occ |= s == map::Occupancy::Occupied;
        fr |= s == map::Occupancy::Free;
      }
      if (occ)
        img.at<cv::Vec3b>(v, u) = {20, 20, 20};
      else if (fr)
        img.at<cv::Vec3b>(v, u) = {235, 235, 235};
    }
  // True walls (thin blue lines): the rooms' boxes.
  for (const auto& r : scene_.rooms)
    if (r.id) cv::rectangle(img, toPx(r.box.min(), b, ppm, h), toPx(r.box.max(), b, ppm, h), cv::Scalar(200, 120, 40), 1);
  for (const auto& r : scene_.rooms)
    if (r.id) cv::putText(img, r.name, toPx(Vec3(r.box.min().x() + 0.1, r.box.max().y() - 0.35, 0), b, ppm, h), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(200, 120, 40), 1);
  // Targets' true boxes (green), the query cubes (magenta), candidates (orange), path (red).
  for (const auto& tg : targets_)
    for (const auto& box : tg.boxes) cv::rectangle(img, toPx(box.min(), b, ppm, h), toPx(box.max(), b, ppm, h), cv::Scalar(60, 200, 60), 2);
  // What the planner knows is in N: drawn where it truly is (T_TN, the final error).
  for (const auto& c : last_cubes_)
    cv::rectangle(img, toPx(T_TN_ * c.box_W.min(), b, ppm, h), toPx(T_TN_ * c.box_W.max(), b, ppm, h), cv::Scalar(220, 60, 220), 1);
  if (slam_in_loop_)  // the flight as the MAV believed it (yellow): its distance to the red line is the drift
    for (std::size_t i = 1; i < flown_nav_.size(); ++i)
      cv::line(img, toPx(flown_nav_[i - 1], b, ppm, h), toPx(flown_nav_[i], b, ppm, h), cv::Scalar(0, 200, 230), 1);
  for (std::size_t i = 1; i < flown_.size(); ++i) cv::line(img, toPx(flown_[i - 1], b, ppm, h), toPx(flown_[i], b, ppm, h), cv::Scalar(40, 40, 230), 2);
  for (const auto& c : last_candidates_) cv::circle(img, toPx(T_TN_ * c.p_W, b, ppm, h), 3, cv::Scalar(0, 165, 255), -1);
  cv::circle(img, toPx(start_, b, ppm, h), 6, cv::Scalar(0, 200, 0), 2);
  cv::circle(img, toPx(mav_.state().p_W, b, ppm, h), 6, cv::Scalar(40, 40, 230), -1);
  cv::Mat canvas(h + 40, w, CV_8UC3, cv::Scalar(255, 255, 255));
  img.copyTo(canvas(cv::Rect(0, 40, w, h)));
  cv::putText(canvas, "map: white free, black occupied, grey unknown; blue: true rooms", {4, 15}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  cv::putText(canvas, slam_in_loop_ ? "red: true path, yellow: SLAM's path; orange: last candidates; magenta: query cubes; green: true target"
                                    : "red: flown path; orange: last candidates; magenta: query cubes; green: true target",
              {4, 33}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  writeImage(file, canvas);
}

}  // namespace

nlohmann::json runMission(const MissionOptions& o_in) {
  MissionOptions o = o_in;
  o.mav.validate();
  o.planner.validate();
  o.sem.pipeline.validate();
  if (o.queries.empty() && o.planner.planner == "semantic")
    throw std::invalid_argument("the semantic planner needs a --query (or use --planner geometric)");
  if (!(o.minutes > 0)) throw std::invalid_argument("--minutes must be positive");
  if (!(o.mission.lost_search_s >= 0) || !(o.mission.lost_brake_s >= 0) || !(o.mission.distrust_loss_s >= 0) || !std::isfinite(o.mission.lost_search_deg))
    throw std::invalid_argument("mission.lost_search_s, lost_brake_s and distrust_loss_s must be >= 0, mission.lost_search_deg finite");
  if (o.poses != "gt" && o.poses != "slam") throw std::invalid_argument(fmt::format("--poses '{}': gt or slam", o.poses));
  const bool slam_in_loop = o.poses == "slam";
  if (slam_in_loop && o.slam.odometry.input != "rgbd")
    throw std::invalid_argument("the mission's SLAM runs on the MAV's RGB-D camera and IMU: slam.input must be rgbd");
  if (o.sim_from_scene) {
    const auto from_scene = sim::readSceneConfig(o.scene_dir);
    o.sim = from_scene;
  }
  const sim::Scene scene = sim::generateBuilding(o.sim);
  std::filesystem::create_directories(o.out);
  const auto wall0 = SteadyClock::now();

  MissionSource source(o, scene, o.sim);
  auto seg = segments::makeSegmenter("sim", o.sem.sim_segmenter, o.sem.graph_segmenter, &source.tables());
  auto enc = features::makeImageEncoder("sim", o.sem.sim_encoder, &source.tables());
  TrackedIds ids("sim", std::move(seg), std::move(enc), o.sem.tracking, &source);
  // The pose source: the frames' true poses, or the SLAM in the loop re-expressed in N.
  std::unique_ptr<SlamRunner> slam;
  std::unique_ptr<PoseSource> poses;
  if (slam_in_loop) {
    slam = std::make_unique<SlamRunner>(source.camera(), source.rig(), o.slam, o.scene_dir);
    auto live = std::make_unique<LiveSlamPoses>(*slam, [&o](const std::string& n) {
      if (o.progress) fmt::print(stderr, "explore: {}\n", n);
    });
    live->anchorWorld(source.launchPose());
    live->setMinLoss(o.mission.distrust_loss_s);
    source.attachNavigation(live.get());
    poses = std::move(live);
  } else {
    poses = std::make_unique<DatasetPoses>();
  }
  MapperOptions mo;
  mo.snapshot_every = 0;  // the mission publishes when its planner needs a snapshot
  SemanticMapper mapper(source.camera(), o.map, o.submap, o.sem.fusion, *poses, ids, mo);
  source.attach(&mapper);
  if (o.on_mapper) o.on_mapper(&mapper);
  try {
    runSchedule(source, mapper, o.sem.pipeline, false);
  } catch (...) {
    if (o.on_mapper) o.on_mapper(nullptr);
    throw;
  }
  if (o.on_mapper) o.on_mapper(nullptr);
  auto result = mapper.takeResult();
  result->segmenter = "sim";
  result->encoder = "sim";
  const double wall_s = std::chrono::duration<double>(SteadyClock::now() - wall0).count();

  json j = source.report(*result, wall_s);
  j["scene"] = o.scene_dir.string();
  j["planner"] = o.planner.planner;
  j["seed"] = o.seed;
  j["poses"] = o.poses;
  j["minutes"] = o.minutes;
  j["settings"] = {{"threads", o.map.threads}, {"voxel_size_m", o.map.voxel_size}, {"far_plane_m", o.map.far_plane},
                   {"width", source.camera().width}, {"height", source.camera().height}, {"beta", o.planner.beta},
                   {"candidates", o.planner.candidates}, {"pipeline_mode", o.sem.pipeline.mode}};
  // Per target: completeness and accuracy of the final mesh, first observation, found.
  const auto mesh = result->submaps.mesh();
  // The mesh in the true world: as it is with ground-truth poses; with the SLAM through the
  // Sim(3) that aligns its trajectory to the truth (point_gt = S_gt_W T_WN point_N).
  Eigen::Matrix4d S_gt_N = Eigen::Matrix4d::Identity();
  json extra = {{"explore", "explore.json"}};
  if (slam) {
    const auto rep = reportSlamTrajectory(*slam);
    const auto* live = static_cast<const LiveSlamPoses*>(poses.get());
    if (rep.S_gt_W) S_gt_N = *rep.S_gt_W * live->T_NW().inverse().matrix();
    json& js = j["slam"];
    js = slam->stats().toJson(false);
    js["ate_rmse_m"] = rep.has_ate ? json(rep.ate_rmse_m) : json(nullptr);
    js["sim3_scale"] = rep.scale;
    js["trajectory_m"] = rep.path_length_m;
    js["submaps"] = result->submaps.size();
    js["pose_updates"] = result->pose_updates;
    js["frames_left_out"] = result->skipped_no_pose;
    js["summary"] = slam->stats().summary();
    // The SLAM's wall time is in the split's "other" (it runs in the pose source): move it out.
    double slam_s = 0;
    for (double ms : slam->stats().frontend_ms) slam_s += ms / 1000;
    for (double ms : slam->stats().backend_ms) slam_s += ms / 1000;
    j["split_s"]["slam"] = slam_s;
    j["split_s"]["other"] = std::max(0.0, j["split_s"]["other"].get<double>() - slam_s);
    // The estimated trajectory (in N) and the true one, TUM format, beside explore.json.
    std::vector<dataset::StampedPose> est, truth;
    for (std::size_t k = 0; k < rep.T_WC.size() && k < slam->frames().size(); ++k) {
      est.push_back({rep.timestamps[k], live->T_NW() * rep.T_WC[k]});
      if (slam->frames()[k].ground_truth) truth.push_back({rep.timestamps[k], *slam->frames()[k].ground_truth});
    }
    dataset::writeTumTrajectory(o.out / "trajectory.txt", est);
    dataset::writeTumTrajectory(o.out / "trajectory_true.txt", truth);
    // map.json keeps the alignment from the map's frame (N) to the truth, as fa map does.
    auto in_N = rep;
    if (rep.S_gt_W) in_N.S_gt_W = S_gt_N;
    in_N.addTo(extra);
  }
  std::vector<Vec3> mesh_W;
  mesh_W.reserve(mesh.vertices_K.size());
  for (const auto& v : mesh.vertices_K) mesh_W.push_back((S_gt_N * v.cast<double>().homogeneous()).hnormalized());
  j["targets"] = json::array();
  for (const auto& tg : source.targets()) {
    json t;
    t["query"] = tg.query;
    t["kind"] = tg.room ? "room" : "object";
    t["queried"] = tg.queued_index >= 0;
    t["instances"] = tg.instances.size();
    scoreTarget(tg, mesh_W, 0.05, t);
    t["first_seen_s"] = tg.first_seen_s ? json(*tg.first_seen_s) : json(nullptr);
    t["found_s"] = tg.found_s ? json(*tg.found_s) : json(nullptr);
    t["found_on_target"] = tg.found_on_target ? json(*tg.found_on_target) : json(nullptr);
    j["targets"].push_back(t);
  }
  if (o.write_map) {
    writeMapOutputs(*result, MapOrigin{source.camera(), o.scene_dir.string(), "fa explore"}, o.out / "map", extra);
    std::error_code ec;
    std::filesystem::remove_all(o.out / "checkpoint", ec);  // the final map supersedes it
  }
  source.drawTopDown(result->submaps, o.out / "topdown.png");
  writeFileAtomic(o.out / "explore.json", j.dump(1) + "\n");
  return j;
}

}  // namespace fa::pipeline
