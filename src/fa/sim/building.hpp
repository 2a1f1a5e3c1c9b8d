#pragma once
// Procedural multi-room buildings: an office-floor plan (a corridor with rooms on both
// sides, joined by doorways), walls, floors, ceilings, windows, furniture from the
// catalogue, and the closed camera path the furniture is kept clear of.
#include "fa/sim/scene.hpp"
#include "fa/sim/sim_config.hpp"

namespace fa::sim {

/// Room types the generator knows.
inline constexpr const char* kRoomTypes[] = {"office", "kitchen", "bathroom", "bedroom", "living room", "corridor"};

/// Builds the world for cfg.seed (0 = the embedded demo scene: an office floor with two
/// offices, a kitchen, a bathroom and a meeting room, and the first-responder items).
/// Deterministic: the same config gives the same scene. Fills scene.path_xy with the
/// closed waypoint path (x, y) through every room, starting and ending in the corridor.
Scene generateBuilding(const SimConfig& cfg);

/// Distance from point p to the closed polyline `path`.
double distanceToPath(const std::vector<Eigen::Vector2d>& path, const Eigen::Vector2d& p);

}  // namespace fa::sim
