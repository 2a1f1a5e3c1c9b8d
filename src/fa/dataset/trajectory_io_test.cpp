#include "fa/dataset/trajectory_io.hpp"

#include <functional>

#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa::dataset {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

std::vector<Transform> randomPoses(int n, unsigned seed) {
  std::srand(seed);
  std::vector<Transform> poses;
  for (int i = 0; i < n; ++i)
    poses.push_back(makeTransform(Quat::UnitRandom().toRotationMatrix(), Vec3::Random() * 10));
  return poses;
}

// The error message names the file and the 1-based line.
void expectLineError(const std::function<void()>& read, const fs::path& file, const std::string& line,
                     const std::string& detail = "") {
  try {
    read();
    FAIL() << "expected an InputError for " << line;
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(file.string()), std::string::npos) << what;
    EXPECT_NE(what.find(line), std::string::npos) << what;
    if (!detail.empty()) {
      EXPECT_NE(what.find(detail), std::string::npos) << what;
    }
  }
}

TEST(Trajectory, ReplicaRoundTripIsExact) {
  TempDir tmp("traj");
  const auto poses = randomPoses(25, 7);
  const auto file = tmp / "traj.txt";
  writeReplicaTrajectory(file, poses);
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
  const auto read = readReplicaTrajectory(file);
  ASSERT_EQ(read.size(), poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) EXPECT_EQ(read[i].matrix(), poses[i].matrix()) << "pose " << i;
}

TEST(Trajectory, TumRoundTrip) {
  TempDir tmp("traj");
  const auto T = randomPoses(25, 8);
  std::vector<StampedPose> poses;
  for (std::size_t i = 0; i < T.size(); ++i) poses.push_back({1341841278.8427 + 0.033 * double(i), T[i]});
  const auto file = tmp / "groundtruth.txt";
  writeTumTrajectory(file, poses);
  const auto read = readTumTrajectory(file);
  ASSERT_EQ(read.size(), poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    EXPECT_EQ(read[i].timestamp, poses[i].timestamp);
    EXPECT_TRUE(read[i].T_WC.matrix().isApprox(poses[i].T_WC.matrix(), 1e-12)) << "pose " << i;
  }
}

TEST(Trajectory, ReplicaMalformedLinesNameFileAndLine) {
  TempDir tmp("traj_bad");
  const auto file = tmp / "traj.txt";
  const std::string good = test::poseLine(0.5);
  test::writeText(file, good + "\n\n" + good + "\n1 0 0 0 0 1 0 0 0 0 1 0 0 0 0\n");
  expectLineError([&] { readReplicaTrajectory(file); }, file, "line 4", "got 15");
  test::writeText(file, good + "\n1 0 0 abc 0 1 0 0 0 0 1 0 0 0 0 1\n");
  expectLineError([&] { readReplicaTrajectory(file); }, file, "line 2", "'abc'");
  test::writeText(file, "2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n");
  expectLineError([&] { readReplicaTrajectory(file); }, file, "line 1", "rigid");
  expectLineError([&] { readReplicaTrajectory(tmp / "missing.txt"); }, tmp / "missing.txt", "does not exist");
}

TEST(Trajectory, TumMalformedLinesNameFileAndLine) {
  TempDir tmp("traj_bad");
  const auto file = tmp / "groundtruth.txt";
  test::writeText(file, "# header\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n");
  expectLineError([&] { readTumTrajectory(file); }, file, "line 3", "got 7");
  test::writeText(file, "1.0 0 0 0 0 0 0 0\n");
  expectLineError([&] { readTumTrajectory(file); }, file, "line 1", "zero quaternion");
  test::writeText(file, "# only comments\n\n1.0 1 2 3 0 0 0 2 # trailing comment\n");
  const auto poses = readTumTrajectory(file);
  ASSERT_EQ(poses.size(), 1u);
  EXPECT_TRUE(poses[0].T_WC.linear().isApprox(Mat3::Identity()));  // quaternion normalised
  EXPECT_EQ(poses[0].T_WC.translation(), Vec3(1, 2, 3));
}

TEST(Trajectory, ReadsTheSharedTrajectories) {
  FA_SHARED_FOLDER_OR_SKIP(room0, "replica-room0");
  EXPECT_EQ(readReplicaTrajectory(room0 / "traj.txt").size(), 20u);
  FA_SHARED_FOLDER_OR_SKIP(cabinet, "tum-fr3-cabinet-keyframes");
  const auto gt = readTumTrajectory(cabinet / "groundtruth.txt");
  ASSERT_EQ(gt.size(), 58u);
  EXPECT_DOUBLE_EQ(gt[0].timestamp, 1341841278.8427);
  EXPECT_NEAR(gt[0].T_WC.translation().x(), -2.5508, 1e-12);
}

TEST(Trajectory, Matrix4FileAcceptsNonFiniteEntries) {
  TempDir tmp("mat4");
  const auto file = tmp / "frame-000000.pose.txt";
  test::writeText(file, "nan nan nan nan\nnan nan nan nan\nnan nan nan nan\n0 0 0 1\n");
  EXPECT_FALSE(readMatrix4File(file).allFinite());
  test::writeText(file, "1 0 0\n0 1 0 0\n");
  expectLineError([&] { readMatrix4File(file); }, file, "got 7");
}

}  // namespace
}  // namespace fa::dataset
