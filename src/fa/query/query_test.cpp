// Queries over submaps: every submap's segments are ranked together, and one object seen from
// two submaps is one hit (3-D non-maximum suppression in W); the activation mesh is in W.
#include "fa/query/query.hpp"

#include <gtest/gtest.h>

#include "fa/submap/submap_test_util.hpp"

namespace fa::query {
namespace {

using map::test::AnalyticScene;

TEST(SubmapQuery, OneObjectSeenFromTwoSubmapsIsOneHit) {
  const AnalyticScene s;
  submap::SubmapManager m = submap::test::twoSubmapsOfTheBox(s);
  const std::vector<float> box_query = {0.f, 1.f};
  const auto act = activations(m, box_query);
  ASSERT_EQ(act.size(), 2u);
  const auto hits = searchSubmaps(m, act, 5);
  ASSERT_GE(hits.size(), 2u);
  // The box first, with the other submap's box merged into it; then the floor, likewise.
  EXPECT_EQ(hits[0].hit.segment.id, s.box_id);
  EXPECT_NEAR(hits[0].hit.score, 1.f, 1e-3);
  ASSERT_EQ(hits[0].merged.size(), 1u);
  EXPECT_NE(hits[0].merged[0].first, hits[0].submap);
  EXPECT_EQ(hits[0].merged[0].second, s.box_id);
  EXPECT_LT((hits[0].centroid_W - s.box.center()).norm(), 0.4);
  EXPECT_TRUE(hits[0].box_W.contains(hits[0].centroid_W));
  EXPECT_EQ(hits[1].hit.segment.id, s.floor_id);
  EXPECT_EQ(hits.size(), 2u) << "two objects, two hits";

  // Moved apart by 4 m (a wrong loop closure, say), the two boxes are two places: no merge.
  m.updateKeyframePoses({{11, makeTransform(Mat3::Identity(), Vec3(0, 4, 0)) * m.submap(1).T_WK}});
  const auto apart = searchSubmaps(m, activations(m, box_query), 5);
  ASSERT_GE(apart.size(), 2u);
  EXPECT_EQ(apart[0].hit.segment.id, s.box_id);
  EXPECT_EQ(apart[1].hit.segment.id, s.box_id);
  EXPECT_NE(apart[0].submap, apart[1].submap);
  EXPECT_TRUE(apart[0].merged.empty() && apart[1].merged.empty());
  EXPECT_EQ(searchSubmaps(m, activations(m, box_query), 1).size(), 1u) << "k hits at most";

  QueryConfig bad;
  bad.merge_overlap = 0;
  EXPECT_THROW(searchSubmaps(m, act, 5, bad), std::invalid_argument);
  EXPECT_THROW(searchSubmaps(m, {act[0]}, 5), std::invalid_argument);
}

// The slow, obvious reference: every submap's mesh coloured on its own range is the merged
// activation mesh wherever the ranges agree, and its vertices are the submap's mesh moved to W.
TEST(SubmapQuery, ActivationMeshIsEverySubmapsMeshInTheWorld) {
  const AnalyticScene s;
  const submap::SubmapManager m = submap::test::twoSubmapsOfTheBox(s);
  const auto act = activations(m, {0.f, 1.f});
  const map::Mesh merged = activationMesh(m, act);
  std::size_t offset = 0, hot = 0;
  for (std::size_t i = 0; i < m.size(); ++i) {
    const map::Mesh own = map::extractMesh(m.submap(i).map);
    for (std::size_t v = 0; v < own.vertices_K.size(); ++v) {
      const Eigen::Vector3f p_W = (m.submap(i).T_WK * own.vertices_K[v].cast<double>()).cast<float>();
      ASSERT_LT((merged.vertices_K[offset + v] - p_W).norm(), 1e-5f);
      ASSERT_EQ(merged.segments[offset + v], own.segments[v]);
      hot += own.segments[v] == s.box_id && merged.colours[offset + v][0] > 100;  // turbo's red end
    }
    offset += own.vertices_K.size();
  }
  EXPECT_EQ(offset, merged.vertices_K.size());
  EXPECT_GT(hot, 100u) << "the box is drawn hot";
}

}  // namespace
}  // namespace fa::query
