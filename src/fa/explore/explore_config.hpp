#pragma once
// Every tunable of the exploration planner and the simulated MAV (fa explore), with default
// and unit. The reference planner's values (reference-notes.md, "Exploration") are the defaults.
#include <cstdint>
#include <string>

namespace fa::explore {

/// The simulated multirotor (mav.hpp) and its camera.
struct MavConfig {
  double v_max = 1.5;          ///< m/s, speed limit
  double a_max = 1.0;          ///< m/s^2, acceleration limit (trapezoidal speed profile)
  double yaw_rate_max = 0.75;  ///< rad/s, yaw-rate limit
  double radius = 0.25;        ///< m, robot radius (the simulator's doors are 0.78 m clear)
  double safety_margin = 0.0;  ///< m, added to the radius in every collision check (which already covers every 10 cm cell within reach, map_view.hpp)
  /// m, with the SLAM in the loop: extra clearance paths and candidate goals keep where there
  /// is room (the estimate's drift moves the map against the world by centimetres); the bare
  /// radius where there is not (a 0.78 m door, a goal by a table) and near a path's start
  /// (path_planner.hpp, ExplorationPlanner::roomier).
  double slam_clearance = 0.2;  // about the p90 of the estimate's live error in the SLAM benches (0.18-0.20 m)
  double camera_rate_hz = 5;   ///< Hz, frames rendered with ground-truth poses (the mapping rate)
  double slam_camera_rate_hz = 10;  ///< Hz, frames rendered when the SLAM is in the loop
  double pitch_deg = -8;       ///< camera pitch (negative looks down)
  double z_min = 0.7;          ///< m, lowest flight height (centre)
  double z_max = 1.9;          ///< m, highest flight height (centre)
  /// m, sphere around the start taken as free at launch: the camera never sees the space just
  /// above and below itself (its vertical field of view) while it turns in place, so the robot
  /// could not leave a smaller one.
  double start_free_radius = 1.0;

  template <class V>
  void visit(V&& v) {
    v("v_max", v_max, "m/s", "speed limit");
    v("a_max", a_max, "m/s^2", "acceleration limit");
    v("yaw_rate_max", yaw_rate_max, "rad/s", "yaw-rate limit");
    v("radius", radius, "m", "robot radius (a run closer than this to the true geometry has collided)");
    v("safety_margin", safety_margin, "m", "added to the radius in collision checks");
    v("slam_clearance", slam_clearance, "m", "with the SLAM in the loop, extra clearance paths keep where there is room");
    v("camera_rate_hz", camera_rate_hz, "Hz", "camera rate with ground-truth poses (mapping rate)");
    v("slam_camera_rate_hz", slam_camera_rate_hz, "Hz", "camera rate with the SLAM in the loop");
    v("pitch_deg", pitch_deg, "deg", "camera pitch (negative = down)");
    v("z_min", z_min, "m", "lowest flight height of the robot's centre");
    v("z_max", z_max, "m", "highest flight height of the robot's centre");
    v("start_free_radius", start_free_radius, "m", "sphere around the start that is free at launch");
  }
  void validate() const;
};

/// The planner (planner.hpp): frontiers, candidates, gain, utility, paths, semantics.
struct PlannerConfig {
  std::string planner = "semantic";  ///< semantic (FindAnything), geometric (the reference), nearest-frontier
  int candidates = 20;         ///< n_c, candidate views per replanning (plus turning in place)
  int max_tries_factor = 3;    ///< candidates tried at most: max_tries_factor x n_c
  double frontier_cell = 0.2;  ///< m, edge of a frontier cell (4 voxels at 5 cm; a map scale)
  double frontier_margin = 1.0;///< m, margin around the updated region re-examined for frontiers
  int gain_azimuth = 36;       ///< rays around (10 degree steps)
  int gain_polar = 10;         ///< rays over the vertical field of view
  double gain_step = 0.1;      ///< m, ray step of the entropy sum
  double gain_range = 4.0;     ///< m, ray length (the map's far plane)
  double goal_tolerance = 0.15;///< m, the goal is reached within this distance
  double replan_period = 1.0;  ///< s of sim time between replannings while flying to a goal
  int rrt_iterations = 1000;   ///< OMPL iterations per path (the search is bounded by count: deterministic)
  double rrt_time = 0.2;       ///< s (wall), safety bound per path
  /// One replanning's path searches share one RRT* tree (PathPlanner::Session): a goal after
  /// one the tree did not reach grows it by rrt_reuse_share x rrt_iterations. Off by default
  /// (a fresh tree per goal, the reference): it cut the planning cost by half to two thirds,
  /// but the benches' flights with it did worse (collisions with the SLAM in the loop, the
  /// bed's targets missed with ground-truth poses; see the README).
  bool rrt_shared_tree = false;
  double rrt_reuse_share = 0.25;
  bool lazy_gain = true;       ///< compute a candidate's gain only when its bound could still win (the same winner; off: every gain, the reference)
  bool memo = true;            ///< memoise a replanning's map lookups (explore::CellCache); the same answers, faster
  bool static_memo = true;     ///< keep the lookups of the submaps that stopped changing across replannings (explore::StaticCells); the same answers
  /// m, with static_memo: a member submap that moved by less than half of this anywhere in
  /// its known box keeps its kept lookups; the answers may lag its pose by this much (0, the
  /// default: every move forgets them, the plain answers; 0.02 was measured and did not pay,
  /// see the README). The flown segment is re-checked at the current poses regardless.
  double static_move_tolerance = 0.0;
  int max_failed_paths = 6;    ///< per replanning: after this many unreachable candidates the best reachable one so far wins
  double path_step = 0.05;     ///< m, spacing of the collision samples along a path
  /// m, with the SLAM in the loop: the chosen path's first path_clear_reach metres move up to
  /// this far from where the search put them, away from what is not free, towards the
  /// preferred clearance (explore::PathClearer: a path that fell back to the bare radius
  /// grazes every corner; 0: off, the search's path as it is). Ground-truth flights: never.
  double path_clear_shift = 0.15;
  double path_clear_reach = 2.0;  ///< m, beginning of the chosen path that path_clear_shift refines
  int explored_after = 5;      ///< replannings without a valid candidate before the mission ends ("explored")
  /// Cosine above which a segment makes a semantic cube (eq. 2). 0.5 for the sim encoder: on
  /// the demo building the queried objects score 0.6-0.75 and the best other segments
  /// 0.30-0.40 (fa query on an exploration map); set it per encoder (see the README).
  double beta = 0.5;
  double cube_size = 1.0;      ///< m, edge of a semantic cube
  double cube_nms_iou = 0.3;   ///< 3-D NMS: a cube overlapping a better one by this IoU is dropped
  int found_min_voxels = 30;   ///< a query is found when a segment above beta holds this many voxels
  /// Beyond the paper: a cube seen from afar (through a door) is unknown inside, so no
  /// candidate can be sampled in it; up to this share of n_c frontier candidates are then
  /// drawn from the frontiers within cube_frontier_reach of a cube (0: the paper's sampling).
  double cube_frontier_share = 0.5;
  double cube_frontier_reach = 1.0;  ///< m, a frontier this close to a cube is one of its frontiers
  /// Beyond the paper: a candidate inside a semantic cube (eq. 2's weight above beta / 2) has
  /// its gain counted from the entropy of settled free space (GainConfig::settled_bits), so a
  /// cube whose surroundings are mapped as well as the map allows is retired by min_gain: with
  /// the raw entropy, known free space keeps such views at 0.05-0.09 and their doubled weight
  /// holds the robot by a false positive just above beta. Frontier candidates, and the
  /// geometric planner, keep the raw entropy. false: the paper's gain everywhere.
  bool cube_gain_from_settled = true;
  /// Beyond the paper: a segment makes a cube only with this many voxels (1: every segment
  /// above beta, the paper's). Segments of a few voxels are the tracker's fragments; their
  /// cubes held the robot by false positives (the "bed" bench, README).
  int cube_min_voxels = 30;
  double min_gain = 0.02;      ///< candidates with less information gain are not worth flying to
  double min_time = 1.0;       ///< s, least time of a candidate in the utility (turning in place by a hair is not free)

  template <class V>
  void visit(V&& v) {
    v("planner", planner, "", "semantic (FindAnything), geometric (reference) or nearest-frontier (Yamauchi)");
    v("candidates", candidates, "", "n_c, candidate views per replanning");
    v("max_tries_factor", max_tries_factor, "", "candidate samples tried at most, as a multiple of n_c");
    v("frontier_cell", frontier_cell, "m", "edge of a frontier cell");
    v("frontier_margin", frontier_margin, "m", "margin around the updated region re-examined for frontiers");
    v("gain_azimuth", gain_azimuth, "", "rays of the gain fan around the vertical");
    v("gain_polar", gain_polar, "", "rays of the gain fan over the vertical field of view");
    v("gain_step", gain_step, "m", "ray step of the entropy sum");
    v("gain_range", gain_range, "m", "length of the gain rays");
    v("goal_tolerance", goal_tolerance, "m", "distance at which a goal is reached");
    v("replan_period", replan_period, "s", "sim time between replannings while flying");
    v("rrt_iterations", rrt_iterations, "", "OMPL iterations per path");
    v("rrt_time", rrt_time, "s", "OMPL's wall-time safety bound per path");
    v("rrt_shared_tree", rrt_shared_tree, "", "a replanning's path searches grow one RRT* tree (false: one tree per goal)");
    v("rrt_reuse_share", rrt_reuse_share, "", "share of rrt_iterations a later goal adds to the shared tree");
    v("lazy_gain", lazy_gain, "", "compute a candidate's gain only when it could still win (the same winner; off: every gain)");
    v("memo", memo, "", "memoise a replanning's map lookups per 10 cm cell (the same answers; off: the reference)");
    v("static_memo", static_memo, "", "keep the lookups of submaps that stopped changing across replannings (the same answers)");
    v("static_move_tolerance", static_move_tolerance, "m", "a static submap moved less than this keeps its kept lookups (0: every move forgets)");
    v("max_failed_paths", max_failed_paths, "", "unreachable candidates per replanning before the best so far wins");
    v("path_step", path_step, "m", "spacing of the collision samples along a path");
    v("path_clear_shift", path_clear_shift, "m", "SLAM in the loop: the chosen path's points move up to this far towards more clearance (0: off)");
    v("path_clear_reach", path_clear_reach, "m", "length of the chosen path's beginning so refined");
    v("explored_after", explored_after, "", "replannings without a candidate before the mission ends");
    v("beta", beta, "", "cosine threshold of the semantic cubes (eq. 2)");
    v("cube_size", cube_size, "m", "edge of a semantic cube");
    v("cube_nms_iou", cube_nms_iou, "", "3-D NMS IoU between semantic cubes");
    v("found_min_voxels", found_min_voxels, "voxels", "voxels of a segment above beta that make the query found");
    v("cube_frontier_share", cube_frontier_share, "", "share of n_c frontier candidates drawn near the semantic cubes first (0: the paper)");
    v("cube_frontier_reach", cube_frontier_reach, "m", "distance from a cube within which a frontier is a cube's frontier");
    v("cube_gain_from_settled", cube_gain_from_settled, "", "gain inside a semantic cube counted above settled free space (false: the raw entropy)");
    v("cube_min_voxels", cube_min_voxels, "voxels", "voxels of a segment above beta that make a semantic cube (1: the paper)");
    v("min_gain", min_gain, "", "least information gain of a candidate");
    v("min_time", min_time, "s", "least time of a candidate in the utility");
  }
  void validate() const;
};

}  // namespace fa::explore
