#pragma once
// Information gain of a candidate view (reference-notes.md, "Exploration", after
// semanticeight): a fan of gain_azimuth x gain_polar rays around the vertical (azimuth steps
// of 360 / gain_azimuth degrees; the polar angles span the camera's vertical field of view
// about its pitch). Per ray, the sum of the cell entropies
//   H(p) = -p log2 p - (1 - p) log2 (1 - p),   p = 1 / (1 + exp(-l)),   unknown = 1 bit,
// stepping gain_step at a time from the near plane up to the first occupied cell or
// gain_range, divided by the number of steps of a full-length ray (so in [0, 1]). With
// settled_bits > 0 a cell's entropy counts from that of a cell observed as well as the map
// allows (the entropy at log_odd_min: 0.057 bits at -5.015), rescaled so that unknown space is
// 1 and settled free space 0 (the planner's semantic cubes: planner.cube_gain_from_settled).
// A column's gain is its rays' mean; the
// view's gain is the best mean over a window of columns as wide as the camera's horizontal
// field of view, whose centre is the goal yaw.
#include <functional>
#include <optional>
#include <vector>

#include "fa/explore/map_view.hpp"

namespace fa::explore {

struct GainConfig {
  int azimuth = 36, polar = 10;
  double step = 0.1, range = 4.0;
  double near = 0.4;  ///< m, the sensor's near plane: space closer is never observed from here, so not counted
  double hfov = 80 * M_PI / 180, vfov = 60 * M_PI / 180;  ///< rad, the camera's
  double pitch = 0;                                        ///< rad, camera pitch (negative = down)
  double settled_bits = 0;  ///< bits, entropy counted as nothing (0: the raw entropy)
};

struct Gain {
  double gain = 0;   ///< best window mean, [0, 1]
  double yaw = 0;    ///< rad, azimuth of that window's centre
  std::vector<double> columns;  ///< per azimuth column
};

/// Entropy of a cell with log-odds l, bits.
double entropyBits(double log_odds);

/// The map as the gain reads it: log-odds at p_W at `scale` (nullopt = unknown), `occupied`
/// set where a ray stops.
using OccupancyField = std::function<std::optional<float>(const Vec3& p_W, int scale, bool& occupied)>;

/// The gain of a view from p_W, reading the view's cells (MapView::cellLogOdds).
Gain informationGain(const MapView& view, const Vec3& p_W, const GainConfig& cfg);
/// The same over any field (the tests' analytic ones); `voxel` is the field's finest cell.
Gain informationGain(const OccupancyField& field, double voxel, const Vec3& p_W, const GainConfig& cfg);

}  // namespace fa::explore
