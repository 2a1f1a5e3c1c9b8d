#include "fa/eval/surface_eval.hpp"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "fa/eval/mesh_distance.hpp"

namespace fa::eval {
namespace {

// A unit square at z = 0 (two triangles).
struct Square {
  std::vector<Eigen::Vector3f> v{{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
  std::vector<Eigen::Vector3i> t{{0, 1, 2}, {0, 2, 3}};
};

TEST(MeshDistance, PointTriangleDistanceByRegion) {
  const Vec3 a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  EXPECT_NEAR(pointTriangleDistance(Vec3(0.2, 0.2, 0.3), a, b, c), 0.3, 1e-12);  // above the face
  EXPECT_NEAR(pointTriangleDistance(Vec3(-1, -1, 0), a, b, c), std::sqrt(2.0), 1e-12);  // vertex a
  EXPECT_NEAR(pointTriangleDistance(Vec3(0.5, -2, 0), a, b, c), 2.0, 1e-12);  // edge ab
  EXPECT_NEAR(pointTriangleDistance(Vec3(1, 1, 0), a, b, c), std::sqrt(0.5), 1e-12);  // edge bc
}

TEST(MeshDistance, MatchesTheBruteForceMinimumOverAllTriangles) {
  // Random triangles and query points; the binned search against every triangle, capped.
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> U(-2, 2), S(-0.3, 0.3);
  std::vector<Eigen::Vector3f> v;
  std::vector<Eigen::Vector3i> t;
  for (int i = 0; i < 200; ++i) {
    const Vec3 o(U(rng), U(rng), U(rng));
    for (int k = 0; k < 3; ++k) v.push_back((o + Vec3(S(rng), S(rng), S(rng))).cast<float>());
    t.emplace_back(3 * i, 3 * i + 1, 3 * i + 2);
  }
  const MeshDistance mesh(v, t, 0.25);
  for (int q = 0; q < 500; ++q) {
    const Vec3 p(U(rng), U(rng), U(rng));
    double brute = 0.4;
    for (const auto& tri : t)
      brute = std::min(brute, pointTriangleDistance(p, v[std::size_t(tri[0])].cast<double>(), v[std::size_t(tri[1])].cast<double>(),
                                                    v[std::size_t(tri[2])].cast<double>()));
    EXPECT_NEAR(mesh.distance(p, 0.4), brute, 1e-12) << p.transpose();
  }
}

TEST(SurfaceEval, AccuracyIsTheDistanceToTheSurfaceNotToItsSamples) {
  // Reconstruction vertices on a 2.5 cm grid 1 cm above a unit square; 400 samples per m^2.
  const Square sq;
  const MeshDistance surface(sq.v, sq.t);
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> U(0, 1);
  std::vector<Vec3> samples(400);
  for (auto& p : samples) p = Vec3(U(rng), U(rng), 0);
  std::vector<Vec3> vertices;
  for (int i = 0; i <= 40; ++i)
    for (int j = 0; j <= 40; ++j) vertices.emplace_back(0.025 * i, 0.025 * j, 0.01);
  vertices.emplace_back(0.5, 0.5, 0.07);  // beyond tol: not scored
  const SurfaceScore s = scoreSurface(vertices, samples, surface, 0.05);
  EXPECT_EQ(s.vertices, vertices.size());
  EXPECT_EQ(s.vertices_scored, vertices.size() - 1);
  ASSERT_TRUE(s.rmse_m && s.completeness_pct && s.rmse_to_samples_m);
  EXPECT_NEAR(*s.rmse_m, 0.01, 1e-9);
  EXPECT_NEAR(*s.completeness_pct, 100.0, 1e-12);
  // The samples' own spacing: sqrt(1 / (pi 400)) = 2.8 cm in RMS for a point on the surface,
  // so to the samples the 1 cm error reads about 3 cm.
  EXPECT_GT(*s.rmse_to_samples_m, 0.025);
  EXPECT_LT(*s.rmse_to_samples_m, 0.035);
  // Half the square reconstructed: half the samples covered (within the grid's reach).
  std::vector<Vec3> half;
  for (const auto& p : vertices)
    if (p.x() < 0.5 - 1e-9 && p.z() < 0.05) half.push_back(p);
  const SurfaceScore h = scoreSurface(half, samples, surface, 0.05);
  EXPECT_NEAR(*h.completeness_pct, 55.0, 7.0);  // x < 0.5 + 5 cm of reach
  // Nothing reconstructed: 0 % complete, no accuracy.
  const SurfaceScore none = scoreSurface({}, samples, surface, 0.05);
  EXPECT_NEAR(*none.completeness_pct, 0.0, 1e-12);
  EXPECT_FALSE(none.rmse_m.has_value());
  EXPECT_FALSE(scoreSurface(vertices, {}, surface, 0.05).completeness_pct.has_value());
}

}  // namespace
}  // namespace fa::eval
