// Bad input: every problem is an fa::InputError whose message names the offending file,
// and `fa info` exits with code 2 and names it on stderr.
#include <functional>

#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/dataset/dataset.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa::dataset {
namespace {

namespace fs = std::filesystem;
using test::TempDir;
using test::expectInputError;

constexpr int kInputErrorExitCode = 2;  // main.cpp: fa::InputError

// Opens the folder and loads every frame, as a pipeline would.
void openAndLoadAll(const fs::path& root) {
  const auto ds = openDataset(root);
  RgbdFrame frame;
  for (std::size_t i = 0; i < ds->size(); ++i) ds->load(i, frame);
}


// Runs `fa info` on the folder and expects exit code 2 with `file` on stderr.
void expectInfoFails(const fs::path& root, const fs::path& file) {
  const auto r = test::runFa(fmt::format("info -q --json {}", test::quoted(root)));
  EXPECT_EQ(r.exit_code, kInputErrorExitCode) << r.err;
  EXPECT_NE(r.err.find(file.string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("fa: error:"), std::string::npos) << r.err;
}

TEST(BadInput, MissingColourImage) {
  TempDir tmp("missing");
  test::makeTinySevenScenes(tmp.path());
  const auto file = tmp / "frame-000001.color.jpg";
  fs::remove(file);
  expectInputError([&] { openAndLoadAll(tmp.path()); }, file, {"does not exist"});
  expectInfoFails(tmp.path(), file);
}

TEST(BadInput, MissingInstanceImage) {
  TempDir tmp("missing_inst");
  test::makeTinyReplicaSem(tmp.path());
  const auto file = tmp / "instance/0002.png";
  fs::remove(file);
  expectInputError([&] { openAndLoadAll(tmp.path()); }, file, {"does not exist"});
}

TEST(BadInput, TruncatedJpeg) {
  TempDir tmp("trunc_jpg");
  test::makeTinyReplica(tmp.path());
  const auto file = tmp / "results/frame000001.jpg";
  test::truncateToHalf(file);
  expectInputError([&] { openAndLoadAll(tmp.path()); }, file, {"truncated JPEG"});
  expectInfoFails(tmp.path(), file);
}

TEST(BadInput, TruncatedPng) {
  TempDir tmp("trunc_png");
  test::makeTinyReplica(tmp.path());
  const auto file = tmp / "results/depth000002.png";
  test::truncateToHalf(file);
  expectInputError([&] { openAndLoadAll(tmp.path()); }, file, {"truncated PNG"});
  expectInfoFails(tmp.path(), file);
}

TEST(BadInput, TrajectoryShorterThanFrames) {
  TempDir tmp("short_traj");
  test::makeTinyReplica(tmp.path());
  const auto file = tmp / "traj.txt";
  test::writeText(file, test::poseLine(0) + "\n" + test::poseLine(0.1) + "\n");
  expectInputError([&] { openDataset(tmp.path()); }, file, {"2 poses", "3 frames"});
  expectInfoFails(tmp.path(), file);
}

TEST(BadInput, TumGroundtruthShorterThanKeyframes) {
  TempDir tmp("short_gt");
  test::makeTinyTumKeyframes(tmp.path());
  const auto file = tmp / "groundtruth.txt";
  test::writeText(file, "100 0 0 0 0 0 0 1\n");
  expectInputError([&] { openDataset(tmp.path()); }, file, {"1 poses", "3 frames"});
}

TEST(BadInput, DepthOfWrongSize) {
  TempDir tmp("depth_size");
  test::makeTinySevenScenes(tmp.path());
  const auto file = tmp / "frame-000001.depth.png";
  test::writeImageFile(file, test::testDepth(32, 24, 2000));
  expectInputError([&] { openAndLoadAll(tmp.path()); }, file, {"32x24", "64x48"});
  expectInfoFails(tmp.path(), file);
}

TEST(BadInput, DepthOfWrongType) {
  TempDir tmp("depth_type");
  test::makeTinyReplica(tmp.path());
  const auto file = tmp / "results/depth000001.png";
  test::writeImageFile(file, cv::Mat(48, 64, CV_8UC1, cv::Scalar(20)));
  expectInputError([&] { openAndLoadAll(tmp.path()); }, file, {"16-bit", "8UC1"});
  expectInfoFails(tmp.path(), file);
}

TEST(BadInput, GarbageFileWithAnImageName) {
  TempDir tmp("garbage");
  test::makeTinySevenScenes(tmp.path());
  const auto file = tmp / "frame-000002.color.jpg";
  test::writeText(file, "this is not an image, whatever its name says\n");
  expectInputError([&] { openAndLoadAll(tmp.path()); }, file, {"not a readable image"});
  expectInfoFails(tmp.path(), file);
}

TEST(BadInput, MalformedPoseFile) {
  TempDir tmp("bad_pose");
  test::makeTinySevenScenes(tmp.path());
  const auto file = tmp / "frame-000001.pose.txt";
  test::writeText(file, "1 0 0 0\n0 1 0 0\n0 0 1 0\n");
  expectInputError([&] { openDataset(tmp.path()); }, file, {"got 12"});
}

TEST(BadInput, UnknownFolderLayout) {
  TempDir tmp("unknown");
  test::writeText(tmp / "notes.txt", "not a dataset\n");
  fs::create_directories(tmp / "images");
  expectInputError([&] { detectFormat(tmp.path()); }, tmp.path(),
                   {"unknown dataset layout", "results/", "instance/", "depth.txt", "frame-NNNNNN.depth.png"});
  expectInputError([&] { openDataset(tmp.path()); }, tmp.path(), {"unknown dataset layout"});
  expectInfoFails(tmp.path(), tmp.path());
}

TEST(BadInput, MissingFolder) {
  TempDir tmp("nofolder");
  const auto missing = tmp / "does-not-exist";
  expectInputError([&] { openDataset(missing); }, missing, {"does not exist"});
  expectInfoFails(missing, missing);
}

}  // namespace
}  // namespace fa::dataset
