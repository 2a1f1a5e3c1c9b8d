#pragma once
// Procedural surface textures: solid (3-D) patterns evaluated at the world point, so that
// every surface has trackable visual structure and texture stays fixed to the geometry.
// Patterns: Paint (fine grain and soft stains), Wood (rings), Tiles (grout grid), Fabric and
// Carpet (high-frequency noise), Metal (brushed), Screen (dark with bright blocks), Glass,
// Stone (fractal noise), Sign (bold blocks), Poster (coloured blobs).
#include <Eigen/Core>

#include "fa/sim/scene.hpp"

namespace fa::sim {

/// Albedo (linear RGB, [0, 1]) of material m at point p_W with unit normal n_W.
Eigen::Vector3f albedo(const Material& m, const Eigen::Vector3f& p_W, const Eigen::Vector3f& n_W);

/// Smooth value noise in [0, 1] (trilinear interpolation of hashed lattice values).
float valueNoise(const Eigen::Vector3f& p, std::uint32_t seed);
/// Fractal sum of 3 octaves of valueNoise, in [0, 1].
float fbm(const Eigen::Vector3f& p, std::uint32_t seed);

}  // namespace fa::sim
