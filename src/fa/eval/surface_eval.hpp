#pragma once
// Completeness and accuracy of a reconstructed surface against the simulator's ground truth,
// the mesh-diff-tool definitions (issue 16, "Evaluation"):
//   completeness = % of the ground truth's area-uniform surface samples within tol of a
//                  reconstruction vertex (the simulator's meshes are too coarse for their
//                  vertices to sample a surface);
//   accuracy     = RMSE of the reconstruction vertices' distances to the true mesh (point to
//                  triangle, exact), over the vertices within tol of it.
// The accuracy used to be measured to the nearest surface sample instead (rmse_to_samples_m,
// kept for comparison with earlier numbers): at 400 samples per m^2 a vertex lying exactly on
// the surface is sqrt(1 / (pi 400)) = 2.8 cm from its nearest sample in RMS (a Poisson process
// in the plane), a floor that swamped the reconstruction's own error.
#include <cstddef>
#include <optional>
#include <vector>

#include "fa/core/transform.hpp"
#include "fa/eval/mesh_distance.hpp"

namespace fa::eval {

struct SurfaceScore {
  std::optional<double> completeness_pct;   ///< null without ground-truth samples
  std::optional<double> rmse_m;             ///< to the true mesh; null when no vertex is within tol
  std::optional<double> rmse_to_samples_m;  ///< to the nearest sample (the earlier definition)
  std::size_t vertices = 0;                 ///< reconstruction vertices given
  std::size_t vertices_scored = 0;          ///< of them within tol of the true mesh
};

/// `vertices_W`: the reconstruction's vertices in the target's region; `samples_W`: the
/// target's surface samples; `surface`: its triangles; `tol`: m (5 cm in the paper's tool).
SurfaceScore scoreSurface(const std::vector<Vec3>& vertices_W, const std::vector<Vec3>& samples_W, const MeshDistance& surface,
                          double tol);

}  // namespace fa::eval
