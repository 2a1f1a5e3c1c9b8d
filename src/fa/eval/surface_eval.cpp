#include "fa/eval/surface_eval.hpp"

#include <cmath>

#include <nanoflann.hpp>

namespace fa::eval {
namespace {

struct Cloud {
  const std::vector<Vec3>& pts;
  std::size_t kdtree_get_point_count() const { return pts.size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return pts[i][int(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const { return false; }
};
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Cloud>, Cloud, 3>;

double nearest(const KdTree& tree, const Vec3& p) {
  std::size_t idx = 0;
  double d2 = 0;
  nanoflann::KNNResultSet<double> res(1);
  res.init(&idx, &d2);
  tree.findNeighbors(res, p.data(), nanoflann::SearchParams());
  return std::sqrt(d2);
}

}  // namespace

SurfaceScore scoreSurface(const std::vector<Vec3>& vertices_W, const std::vector<Vec3>& samples_W, const MeshDistance& surface,
                          double tol) {
  SurfaceScore s;
  s.vertices = vertices_W.size();
  if (samples_W.empty()) return s;
  std::size_t covered = 0;
  if (!vertices_W.empty()) {
    const Cloud c{vertices_W};
    KdTree tree(3, c, nanoflann::KDTreeSingleIndexAdaptorParams(10));
    tree.buildIndex();
    for (const auto& p : samples_W) covered += nearest(tree, p) <= tol;
  }
  s.completeness_pct = 100.0 * double(covered) / double(samples_W.size());
  const Cloud g{samples_W};
  KdTree gt(3, g, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  gt.buildIndex();
  double se = 0, se_samples = 0;
  std::size_t n_samples = 0;
  for (const auto& v : vertices_W) {
    const double d = surface.distance(v, 2 * tol);
    if (d <= tol) se += d * d, ++s.vertices_scored;
    const double ds = nearest(gt, v);
    if (ds <= tol) se_samples += ds * ds, ++n_samples;
  }
  if (s.vertices_scored) s.rmse_m = std::sqrt(se / double(s.vertices_scored));
  if (n_samples) s.rmse_to_samples_m = std::sqrt(se_samples / double(n_samples));
  return s;
}

}  // namespace fa::eval
