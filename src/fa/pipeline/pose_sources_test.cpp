// The stretches of keyframes a tracking loss separates (TrackingStretches): what the live SLAM
// tells the planner about which submaps' free space it may still trust.
#include <gtest/gtest.h>

#include "fa/pipeline/pose_sources.hpp"

namespace fa::pipeline {
namespace {

slam::LoopClosure loop(std::uint64_t from, std::uint64_t to) {
  slam::LoopClosure lc;
  lc.from = from, lc.to = to;
  return lc;
}

TEST(TrackingStretches, ALossTrackedOutOfOnANewKeyframeOpensAStretchUntilALoopClosureJoinsIt) {
  TrackingStretches s;  // frames 0.1 s apart
  EXPECT_FALSE(s.update(0.0, true, 0, {}));
  EXPECT_FALSE(s.update(0.1, true, 1, {}));
  EXPECT_EQ(s.connectedSince(), 0u);
  EXPECT_FALSE(s.update(0.2, false, 2, {}));  // lost: keyframes 2 and 3 dead reckoned
  EXPECT_FALSE(s.update(0.3, false, 3, {}));
  EXPECT_EQ(s.connectedSince(), 0u) << "a stretch opens when tracking returns";
  EXPECT_TRUE(s.update(0.4, true, 3, {})) << "the first frame tracked after the loss starts a submap";
  EXPECT_EQ(s.connectedSince(), 3u);
  EXPECT_FALSE(s.update(0.5, true, 4, {}));
  EXPECT_EQ(s.connectedSince(), 3u);
  // A second loss: two stretches open.
  EXPECT_FALSE(s.update(0.6, false, 5, {}));
  EXPECT_TRUE(s.update(0.7, true, 6, {}));
  EXPECT_EQ(s.connectedSince(), 6u);
  // A loop closure from keyframe 4 (in the first stretch) to 7 joins the second stretch to
  // the first, not the first to the start.
  EXPECT_FALSE(s.update(0.8, true, 7, {loop(4, 7)}));
  EXPECT_EQ(s.connectedSince(), 3u);
  // One from keyframe 1 joins everything.
  EXPECT_FALSE(s.update(0.9, true, 8, {loop(1, 8)}));
  EXPECT_EQ(s.connectedSince(), 0u);
  EXPECT_EQ(s.losses(), 2u);
}

TEST(TrackingStretches, ARelocalisationDuringTheLossOrTrackingBackOnTheOldKeyframeOpensNone) {
  TrackingStretches s;
  s.update(1.0, true, 0, {});
  s.update(1.1, true, 1, {});
  s.update(1.2, false, 2, {loop(1, 2)});  // the lost frame's keyframe relocalised against keyframe 1
  EXPECT_TRUE(s.update(1.3, true, 2, {})) << "a new submap still starts";
  EXPECT_EQ(s.connectedSince(), 0u) << "but both sides are tied";
  s.update(1.4, false, 2, {});  // lost on keyframe 2, then tracked against it again
  EXPECT_FALSE(s.update(1.5, true, 2, {}));
  EXPECT_EQ(s.connectedSince(), 0u);
}

TEST(TrackingStretches, ALossShorterThanTheMinimumOpensNone) {
  TrackingStretches s(0.5);
  s.update(0.0, true, 0, {});
  s.update(0.1, false, 1, {});
  s.update(0.2, false, 1, {});
  EXPECT_TRUE(s.update(0.3, true, 1, {})) << "0.3 s lost: a new submap";
  EXPECT_EQ(s.connectedSince(), 0u) << "but no new stretch";
  s.update(0.4, false, 2, {});
  EXPECT_TRUE(s.update(1.0, true, 2, {}));
  EXPECT_EQ(s.connectedSince(), 2u) << "0.6 s lost";
}

}  // namespace
}  // namespace fa::pipeline
