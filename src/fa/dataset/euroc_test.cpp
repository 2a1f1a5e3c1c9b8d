// The EuRoC / ASL reader reads back what `fa sim --layout asl` wrote, against the
// simulator's own truth; bad folders are refused with an fa::InputError naming the file.
#include "fa/dataset/euroc.hpp"

#include <algorithm>
#include <functional>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/dataset/synthetic.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/sim/asl_writer.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/imu.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace fa::dataset {
namespace {

namespace fs = std::filesystem;
using test::TempDir;
using test::expectInputError;

sim::SimConfig aslSim() {
  auto cfg = sim::test::smallScene(160, 120, 12);
  cfg.depth_noise = "none";
  return cfg;
}

double seconds(std::int64_t ns) { return double(ns / 1'000'000'000) + double(ns % 1'000'000'000) * 1e-9; }

// One export per test program, copied (mav0/ only) where a test changes files.
class EurocExport : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir("euroc_export");
    sim::writeAslDataset(aslSim(), dir_->path(), false);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  static const fs::path& root() { return dir_->path(); }
  /// A copy of the export's mav0/ in `tmp`.
  static void copyTo(const TempDir& tmp) {
    fs::copy(root() / "mav0", tmp / "mav0", fs::copy_options::recursive);
  }
  static TempDir* dir_;
};
TempDir* EurocExport::dir_ = nullptr;

std::string readText(const fs::path& file) { return test::readWholeFile(file); }

// Replaces the first occurrence of `from` in the file (which must contain it).
void replaceInFile(const fs::path& file, const std::string& from, const std::string& to) {
  std::string text = readText(file);
  const auto at = text.find(from);
  ASSERT_NE(at, std::string::npos) << "'" << from << "' not in " << file;
  text.replace(at, from.size(), to);
  test::writeText(file, text);
}


// Median and 90th percentile of |a - b| over the pixels where `mask` is set (CV_8UC1 grey images).
std::pair<double, double> greyDifference(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  std::vector<int> d;
  for (int v = 0; v < a.rows; ++v)
    for (int u = 0; u < a.cols; ++u)
      if (mask.at<std::uint8_t>(v, u)) d.push_back(std::abs(int(a.at<std::uint8_t>(v, u)) - int(b.at<std::uint8_t>(v, u))));
  if (d.empty()) return {1e9, 1e9};
  std::sort(d.begin(), d.end());
  return {double(d[d.size() / 2]), double(d[d.size() * 9 / 10])};
}

// Pixels at least `margin` from the border.
cv::Mat interior(cv::Size size, int margin) {
  cv::Mat m(size, CV_8U, cv::Scalar(0));
  m(cv::Rect(margin, margin, size.width - 2 * margin, size.height - 2 * margin)).setTo(255);
  return m;
}

TEST_F(EurocExport, ReadsBackTheSimulatorsTruth) {
  const auto cfg = aslSim();
  const sim::AslRig asl = sim::aslRig(cfg);
  EXPECT_EQ(detectFormat(root()), "euroc");
  const auto ds = openDataset(root());
  ASSERT_EQ(ds->format(), "euroc");
  const auto& e = dynamic_cast<const EurocDataset&>(*ds);

  // Every cam0 frame has its cam1 partner; cam1's extra rows are dropped.
  ASSERT_EQ(ds->size(), 12u);
  EXPECT_EQ(e.summary().cam0_rows, 12u);
  EXPECT_EQ(e.summary().cam1_rows, 15u);
  EXPECT_EQ(e.summary().cam1_missing_images, 2u);
  EXPECT_EQ(e.summary().cam1_unpaired, 1u);
  EXPECT_EQ(e.summary().cam0_unpaired, 0u);
  EXPECT_EQ(e.summary().frames_with_pose, 12u);

  // The calibration as written.
  EXPECT_NEAR(e.cam0().fu, asl.cam0.K.fx, 1e-6);
  EXPECT_NEAR(e.cam1().cv, asl.cam1.K.cy, 1e-6);
  EXPECT_NEAR(e.cam0().distortion[0], asl.cam0.distortion[0], 1e-9);
  EXPECT_LT((e.cam0().T_BS.matrix() - asl.cam0.T_BS.matrix()).norm(), 1e-9);
  EXPECT_LT((e.cam1().T_BS.matrix() - asl.cam1.T_BS.matrix()).norm(), 1e-9);
  EXPECT_LT((e.T_BS_imu().matrix() - Mat4::Identity()).norm(), 1e-12);

  // The rectified camera: same size, square pixels, principal point inside, zoomed in
  // (alpha 0 crops the barrel-distorted border) but not absurdly.
  const PinholeCamera& cam = ds->camera();
  EXPECT_EQ(cam.width, 160);
  EXPECT_EQ(cam.height, 120);
  EXPECT_NEAR(cam.fx, cam.fy, 1e-9);
  EXPECT_GT(cam.fx, 0.6 * asl.cam0.K.fx);
  EXPECT_LT(cam.fx, 2.0 * asl.cam0.K.fx);
  EXPECT_GT(cam.cx, 0.25 * cam.width);
  EXPECT_LT(cam.cx, 0.75 * cam.width);
  EXPECT_GT(cam.cy, 0.25 * cam.height);
  EXPECT_LT(cam.cy, 0.75 * cam.height);
  EXPECT_NEAR(e.stereoBaseline(), cfg.baseline, 0.01 * cfg.baseline);

  // T_SC is the export's cam0 extrinsic (body = IMU) turned by the rectification: the same
  // centre, R_SC R1 = R_S cam0, x along the baseline, R1 a small rotation.
  const Transform& T_SC = e.T_SC();
  EXPECT_LT((T_SC.translation() - asl.cam0.T_BS.translation()).norm(), 1e-9);
  EXPECT_LT((T_SC.linear() * e.R1() - asl.cam0.T_BS.linear()).norm(), 1e-9);
  const Vec3 baseline_S = (asl.cam1.T_BS.translation() - asl.cam0.T_BS.translation()).normalized();
  EXPECT_GT(T_SC.linear().col(0).dot(baseline_S), 1 - 1e-9);
  const double r1_angle = Eigen::AngleAxisd(e.R1()).angle();
  EXPECT_GT(r1_angle, 1e-4);  // rectification had work to do
  EXPECT_LT(r1_angle, 0.05);

  const SensorRig rig = ds->rig();
  EXPECT_FALSE(rig.depth);
  EXPECT_TRUE(rig.stereo);
  EXPECT_TRUE(rig.imu);
  EXPECT_TRUE(rig.poses);
  EXPECT_TRUE(rig.instances);
  EXPECT_TRUE(ds->hasInstances());
  EXPECT_NEAR(rig.stereo_baseline, e.stereoBaseline(), 1e-12);
  EXPECT_LT((rig.T_SC.matrix() - T_SC.matrix()).norm(), 1e-12);

  // Timestamps and poses: T_WC = T_WS(t) T_SC of the trajectory.
  const sim::Scene scene = sim::generateBuilding(cfg);
  const sim::Trajectory traj(scene.path_xy, cfg);
  const double t0 = seconds(asl.t0_ns);
  for (std::size_t i = 0; i < ds->size(); ++i) {
    const double t = i / cfg.fps;
    EXPECT_EQ(e.timestampNs(i), asl.ns(t));
    EXPECT_NEAR(ds->timestamp(i) - t0, t, 1e-6);
    const auto T = ds->pose(i);
    ASSERT_TRUE(T.has_value()) << i;
    const Transform T_ref = traj.state(t).T_WS * T_SC;
    EXPECT_LT((T->translation() - T_ref.translation()).norm(), 1e-6) << i;
    EXPECT_LT(rotationAngle(*T, T_ref), 1e-6) << i;
    // The camera centre is cam0's, which the simulator placed by T_BS.
    EXPECT_LT((T->translation() - (traj.state(t).T_WS * asl.cam0.T_BS).translation()).norm(), 1e-6) << i;
  }

  // IMU samples between frames: those of the simulator (the replica layout's imu.csv).
  const auto imu_ref = sim::simulateImu(traj, cfg, 0.0, (ds->size() - 1) / cfg.fps, true, cfg.seed);
  ASSERT_EQ(e.imu().size(), imu_ref.size());
  RgbdFrame frame;
  std::size_t seen = 0;
  for (std::size_t i = 0; i < ds->size(); ++i) {
    ds->load(i, frame);
    EXPECT_EQ(frame.index, i);
    EXPECT_TRUE(frame.depth.empty());
    EXPECT_EQ(frame.imu.size(), i == 0 ? 1u : std::size_t(std::lround(cfg.imu_rate / cfg.fps))) << i;
    for (const auto& s : frame.imu) {
      ASSERT_LT(seen, imu_ref.size());
      const auto& r = imu_ref[seen++];
      EXPECT_NEAR(s.timestamp - t0, r.timestamp, 1e-6);
      EXPECT_LT((s.acc_S - r.acc_S).norm(), 1e-6);
      EXPECT_LT((s.gyr_S - r.gyr_S).norm(), 1e-6);
      EXPECT_GT(s.timestamp, i > 0 ? ds->timestamp(i - 1) : -1e300);
      EXPECT_LE(s.timestamp, ds->timestamp(i));
    }
  }
  EXPECT_EQ(seen, imu_ref.size());

  // Images and labels: the rectified pair against pinhole renders at the rectified cameras.
  sim::Renderer renderer(scene, 1);
  sim::RenderBuffers ref, ref_right;
  const cv::Mat mask = interior(cv::Size(cam.width, cam.height), 3);
  const Transform T_CR = makeTransform(Mat3::Identity(), Vec3(e.stereoBaseline(), 0, 0));  // right in left
  for (std::size_t i : {std::size_t(0), std::size_t(5), std::size_t(11)}) {
    ds->load(i, frame);
    ASSERT_EQ(frame.colour.type(), CV_8UC3);
    ASSERT_EQ(frame.colour.size(), cv::Size(cam.width, cam.height));
    std::vector<cv::Mat> ch;
    cv::split(frame.colour, ch);
    EXPECT_EQ(cv::countNonZero(ch[0] != ch[1]) + cv::countNonZero(ch[0] != ch[2]), 0);  // grey
    renderer.render(cam, *frame.T_WC, ref);
    renderer.render(cam, *frame.T_WC * T_CR, ref_right, false, true);
    cv::Mat grey_ref, grey_ref_right, grey, grey_right, right;
    cv::cvtColor(ref.colour, grey_ref, cv::COLOR_BGR2GRAY);
    cv::cvtColor(ref_right.colour, grey_ref_right, cv::COLOR_BGR2GRAY);
    cv::cvtColor(frame.colour, grey, cv::COLOR_BGR2GRAY);
    const auto [median, p90] = greyDifference(grey, grey_ref, mask);
    EXPECT_LE(median, 6) << "frame " << i;
    EXPECT_LE(p90, 30) << "frame " << i;
    ds->loadRight(i, right);
    ASSERT_EQ(right.type(), CV_8UC3);
    cv::cvtColor(right, grey_right, cv::COLOR_BGR2GRAY);
    const auto [median_r, p90_r] = greyDifference(grey_right, grey_ref_right, mask);
    EXPECT_LE(median_r, 6) << "frame " << i;
    EXPECT_LE(p90_r, 30) << "frame " << i;
    // A wrong pose would not match: the left render against the right image is worse.
    EXPECT_GT(greyDifference(grey_right, grey_ref, mask).second, p90_r);

    const cv::Mat ids = ds->loadInstances(i);
    ASSERT_EQ(ids.type(), CV_32SC1);
    ASSERT_EQ(ids.size(), frame.colour.size());
    cv::Mat ref_ids, ref_cls;
    ref.instance.convertTo(ref_ids, CV_32S);
    ref.cls.convertTo(ref_cls, CV_32S);
    const double inside = cv::countNonZero(mask);
    EXPECT_GT(cv::countNonZero((ids == ref_ids) & mask) / inside, 0.93) << "frame " << i;
    EXPECT_GT(cv::countNonZero((e.loadLabels(i, "class") == ref_cls) & mask) / inside, 0.93) << "frame " << i;
  }

  // The ground truth for the simulation backends and evaluation.
  const auto gt = openGroundTruth(*ds);
  ASSERT_TRUE(gt);
  EXPECT_EQ(gt->tables().class_names, scene.class_names);
  EXPECT_EQ(gt->tables().instance_class.size(), scene.instances.size());
  EXPECT_TRUE(gt->tables().hasParts());
  FrameLabels labels;
  gt->load(4, labels);
  EXPECT_EQ(cv::countNonZero(labels.instance != ds->loadInstances(4)), 0);
  EXPECT_EQ(labels.part.size(), labels.instance.size());
}

TEST_F(EurocExport, ImuMatchesTheReplicaLayout) {
  TempDir syn_dir("euroc_vs_synthetic");
  auto cfg = aslSim();
  cfg.gt_points_per_m2 = 1;
  sim::writeSyntheticDataset(cfg, syn_dir.path(), false);
  const auto syn = openDataset(syn_dir.path());
  const auto euroc = openDataset(root());
  const auto& a = dynamic_cast<const SyntheticDataset&>(*syn).imu();
  const auto& b = dynamic_cast<const EurocDataset&>(*euroc).imu();
  const double t0 = seconds(sim::kAslTimeOriginNs);
  ASSERT_EQ(a.size(), b.size());
  ASSERT_FALSE(a.empty());
  for (std::size_t k = 0; k < a.size(); ++k) {
    EXPECT_NEAR(b[k].timestamp - t0, a[k].timestamp, 1e-6);
    EXPECT_LT((a[k].acc_S - b[k].acc_S).norm(), 1e-9);
    EXPECT_LT((a[k].gyr_S - b[k].gyr_S).norm(), 1e-9);
  }
  // The frames' times coincide too.
  ASSERT_EQ(syn->size(), euroc->size());
  for (std::size_t i = 0; i < syn->size(); ++i) EXPECT_NEAR(euroc->timestamp(i) - t0, syn->timestamp(i), 1e-6);
}

TEST_F(EurocExport, OpensTheMav0FolderToo) {
  EXPECT_EQ(detectFormat(root() / "mav0"), "euroc");
  const auto ds = openDataset(root() / "mav0");
  EXPECT_EQ(ds->format(), "euroc");
  EXPECT_EQ(ds->size(), 12u);
}

TEST_F(EurocExport, DropsCam0FramesWithoutACam1Image) {
  TempDir tmp("euroc_drop");
  copyTo(tmp);
  const auto asl = sim::aslRig(aslSim());
  const std::int64_t ns3 = asl.ns(3 / aslSim().fps);
  fs::remove(tmp / "mav0" / "cam1" / "data" / fmt::format("{}.png", ns3));
  const auto ds = openDataset(tmp.path());
  const auto& e = dynamic_cast<const EurocDataset&>(*ds);
  EXPECT_EQ(ds->size(), 11u);
  EXPECT_EQ(e.summary().cam0_unpaired, 1u);
  EXPECT_EQ(e.summary().cam1_missing_images, 3u);
  for (std::size_t i = 0; i < ds->size(); ++i) EXPECT_NE(e.timestampNs(i), ns3);
  // The frame after the gap gets the IMU samples of both intervals.
  RgbdFrame frame;
  ds->load(3, frame);
  EXPECT_EQ(e.timestampNs(3), asl.ns(4 / aslSim().fps));
  EXPECT_EQ(frame.imu.size(), 40u);
}

TEST_F(EurocExport, InterpolatesTheGroundTruthBetweenRows) {
  TempDir tmp("euroc_interp");
  copyTo(tmp);
  // Keep the odd rows only (100 Hz, none at the frame times), and none after 0.72 s.
  const fs::path gt = tmp / "mav0" / "state_groundtruth_estimate0" / "data.csv";
  std::istringstream in(readText(gt));
  std::string line, kept;
  int row = -1;
  const auto asl = sim::aslRig(aslSim());
  while (std::getline(in, line)) {
    if (line.starts_with("#")) {
      kept += line + "\n";
      continue;
    }
    ++row;
    if (row % 2 == 1 && std::stoll(line.substr(0, line.find(','))) < asl.ns(0.72)) kept += line + "\n";
  }
  test::writeText(gt, kept);
  const auto ds = openDataset(tmp.path());
  const auto& e = dynamic_cast<const EurocDataset&>(*ds);
  const auto cfg = aslSim();
  const sim::Scene scene = sim::generateBuilding(cfg);
  const sim::Trajectory traj(scene.path_xy, cfg);
  EXPECT_FALSE(ds->pose(0).has_value());  // before the first row (5 ms)
  for (std::size_t i = 1; i < ds->size(); ++i) {
    const double t = i / cfg.fps;
    const auto T = ds->pose(i);
    if (t > 0.71) {
      EXPECT_FALSE(T.has_value()) << i;
      continue;
    }
    ASSERT_TRUE(T.has_value()) << i;
    const Transform T_ref = traj.state(t).T_WS * e.T_SC();
    EXPECT_LT((T->translation() - T_ref.translation()).norm(), 1e-4) << i;
    EXPECT_LT(rotationAngle(*T, T_ref), 1e-3) << i;
  }
  EXPECT_EQ(e.summary().frames_with_pose, 7u);  // frames 1..7
  EXPECT_TRUE(ds->rig().poses);
}

TEST_F(EurocExport, AcceptsYamlWithoutTheDirective) {
  TempDir tmp("euroc_yaml");
  copyTo(tmp);
  replaceInFile(tmp / "mav0" / "cam0" / "sensor.yaml", "%YAML:1.0\n", "");
  EXPECT_EQ(openDataset(tmp.path())->size(), 12u);
}

TEST_F(EurocExport, MissingSensorYaml) {
  TempDir tmp("euroc_no_yaml");
  copyTo(tmp);
  const fs::path file = tmp / "mav0" / "cam0" / "sensor.yaml";
  fs::remove(file);
  expectInputError([&] { openDataset(tmp.path()); }, file, {"does not exist"});
}

TEST_F(EurocExport, MissingIntrinsics) {
  TempDir tmp("euroc_no_intrinsics");
  copyTo(tmp);
  const fs::path file = tmp / "mav0" / "cam0" / "sensor.yaml";
  replaceInFile(file, "intrinsics:", "focal_lengths:");
  expectInputError([&] { openDataset(tmp.path()); }, file, {"intrinsics"});
}

TEST_F(EurocExport, UnequalResolutions) {
  TempDir tmp("euroc_resolution");
  copyTo(tmp);
  const fs::path file = tmp / "mav0" / "cam1" / "sensor.yaml";
  replaceInFile(file, "resolution: [160, 120]", "resolution: [320, 240]");
  expectInputError([&] { openDataset(tmp.path()); }, file, {"resolution"});
}

TEST_F(EurocExport, StereoStreamsWithoutSharedTimestamps) {
  TempDir tmp("euroc_no_pairs");
  copyTo(tmp);
  // cam1 lists fewer frames than cam0, none at a cam0 time (its images renamed to match).
  const fs::path csv = tmp / "mav0" / "cam1" / "data.csv";
  const auto asl = sim::aslRig(aslSim());
  std::string text = "#timestamp [ns],filename\n";
  for (int i = 0; i < 5; ++i) {
    const std::int64_t ns = asl.ns(i / aslSim().fps);
    const fs::path img = tmp / "mav0" / "cam1" / "data";
    fs::rename(img / fmt::format("{}.png", ns), img / fmt::format("{}.png", ns + 1000));
    text += fmt::format("{},{}.png\n", ns + 1000, ns + 1000);
  }
  test::writeText(csv, text);
  expectInputError([&] { openDataset(tmp.path()); }, csv, {"shares no timestamp"});
}

TEST_F(EurocExport, ImuNotCoveringTheFrames) {
  TempDir tmp("euroc_short_imu");
  copyTo(tmp);
  const fs::path csv = tmp / "mav0" / "imu0" / "data.csv";
  std::string text = readText(csv);
  std::size_t pos = 0;
  for (int k = 0; k < 120; ++k) pos = text.find('\n', pos) + 1;  // header + 119 samples (to 0.59 s)
  test::writeText(csv, text.substr(0, pos));
  expectInputError([&] { openDataset(tmp.path()); }, csv, {"cover"});
}

TEST_F(EurocExport, MalformedCsvRow) {
  TempDir tmp("euroc_bad_row");
  copyTo(tmp);
  const fs::path csv = tmp / "mav0" / "cam0" / "data.csv";
  std::string text = readText(csv);
  const auto line3 = text.find('\n', text.find('\n') + 1) + 1;  // after the header and one row
  text.insert(line3, "14036365797x3555584,garbage.png\n");
  test::writeText(csv, text);
  expectInputError([&] { openDataset(tmp.path()); }, csv, {"line 3"});
  // A row with one column.
  test::writeText(csv, "#timestamp [ns],filename\n1403636579763555584\n");
  expectInputError([&] { openDataset(tmp.path()); }, csv, {"line 2"});
}

TEST_F(EurocExport, MalformedImuRow) {
  TempDir tmp("euroc_bad_imu");
  copyTo(tmp);
  const fs::path csv = tmp / "mav0" / "imu0" / "data.csv";
  std::string text = readText(csv);
  const auto line2 = text.find('\n') + 1;
  const auto end2 = text.find('\n', line2);
  text.replace(line2, end2 - line2, text.substr(line2, text.find(',', line2) - line2) + ",0.1,0.2,oops,0,0,9.8");
  test::writeText(csv, text);
  expectInputError([&] { openDataset(tmp.path()); }, csv, {"line 2", "oops"});
}

TEST_F(EurocExport, MissingCam0Image) {
  TempDir tmp("euroc_no_image");
  copyTo(tmp);
  const auto asl = sim::aslRig(aslSim());
  const fs::path file = tmp / "mav0" / "cam0" / "data" / fmt::format("{}.png", asl.ns(2 / aslSim().fps));
  fs::remove(file);
  expectInputError([&] { openDataset(tmp.path()); }, file, {"does not exist"});
}

// EuRoC MH_01's calibration files, verbatim.
constexpr const char* kEurocCam0Yaml = R"(%YAML:1.0
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
)";
constexpr const char* kEurocCam1Yaml = R"(%YAML:1.0
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam1 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0125552670891, -0.999755099723, 0.0182237714554, -0.0198435579556,
         0.999598781151, 0.0130119051815, 0.0251588363115, 0.0453689425024,
        -0.0253898008918, 0.0179005838253, 0.999517347078, 0.00786212447038,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [457.587, 456.134, 379.999, 255.238] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28368365,  0.07451284, -0.00010473, -3.55590700e-05]
)";
constexpr const char* kEurocImuYaml = R"(%YAML:1.0
# General sensor definitions.
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 1.6968e-04     # [ rad / s / sqrt(Hz) ]   ( gyro "white noise" )
gyroscope_random_walk: 1.9393e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
accelerometer_noise_density: 2.0000e-3  # [ m / s^2 / sqrt(Hz) ]   ( accel "white noise" )
accelerometer_random_walk: 3.0000e-3    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )
)";

TEST(Euroc, ReadsEurocsOwnFiles) {
  TempDir tmp("euroc_mh01");
  const fs::path m = tmp / "mav0";
  test::writeText(m / "cam0" / "sensor.yaml", kEurocCam0Yaml);
  test::writeText(m / "cam1" / "sensor.yaml", kEurocCam1Yaml);
  test::writeText(m / "imu0" / "sensor.yaml", kEurocImuYaml);
  const std::int64_t t0 = 1403636579763555584;
  std::string cam0 = "#timestamp [ns],filename\n", cam1 = cam0;
  const cv::Mat img(480, 752, CV_8UC1, cv::Scalar(128));
  for (int i = 0; i < 3; ++i) {
    const std::int64_t t = t0 + i * 50'000'000;
    cam0 += fmt::format("{},{}.png\n", t, t);
    cam1 += fmt::format("{},{}.png\r\n", t, t);  // Windows line ends
    test::writeImageFile(m / "cam0" / "data" / fmt::format("{}.png", t), img);
    test::writeImageFile(m / "cam1" / "data" / fmt::format("{}.png", t), img);
  }
  test::writeText(m / "cam0" / "data.csv", cam0);
  test::writeText(m / "cam1" / "data.csv", cam1);
  std::string imu =
      "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],"
      "a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";
  for (int k = -5; k < 25; ++k)
    imu += fmt::format("{},-0.099134701513277898,0.14730578886832138,0.02722713633111154,8.1476917083333333,"
                       "-0.37592158333333331,-2.4026292499999999\n",
                       t0 + k * 5'000'000);
  test::writeText(m / "imu0" / "data.csv", imu);

  const auto ds = openDataset(tmp.path());
  const auto& e = dynamic_cast<const EurocDataset&>(*ds);
  EXPECT_EQ(ds->size(), 3u);
  EXPECT_EQ(e.timestampNs(0), t0);  // beyond a double's exact integers: parsed as int64
  EXPECT_NEAR(e.stereoBaseline(), 0.110078, 2e-6);  // EuRoC's well-known rectified baseline
  EXPECT_EQ(ds->camera().width, 752);
  EXPECT_GT(ds->camera().fx, 420);
  EXPECT_LT(ds->camera().fx, 450);
  EXPECT_FALSE(ds->rig().poses);  // no ground truth folder
  EXPECT_FALSE(ds->pose(1).has_value());
  EXPECT_TRUE(ds->rig().imu);
  EXPECT_FALSE(ds->hasInstances());
  // T_SC keeps cam0's centre in the body and turns its axes by R1 only.
  EXPECT_NEAR(e.T_SC().translation().x(), -0.0216401454975, 1e-9);
  EXPECT_LT((e.T_SC().linear() * e.R1() - e.cam0().T_BS.linear()).norm(), 1e-9);
  RgbdFrame frame;
  ds->load(1, frame);
  EXPECT_EQ(frame.imu.size(), 10u);  // 50 ms at 200 Hz
  EXPECT_NEAR(frame.imu[0].acc_S.x(), 8.1476917083333333, 1e-12);
  EXPECT_EQ(frame.colour.size(), cv::Size(752, 480));
}

TEST(Euroc, FaSimLayoutAslAndFaInfo) {
  TempDir dir("euroc_cli");
  const auto r = test::runFa("sim -q --layout asl --out " + test::quoted(dir.path()) +
                             " --frames 5 --width 96 --height 72 --set sim.gt_points_per_m2=5");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(dir / "mav0/cam0/data.csv"));
  EXPECT_TRUE(fs::exists(dir / "gt_points.ply"));
  EXPECT_FALSE(fs::exists(dir / "results"));  // not the replica layout
  const auto info = test::runFa("info -q --json " + test::quoted(dir.path()));
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const auto j = nlohmann::json::parse(info.out);
  EXPECT_EQ(j["format"], "euroc");
  EXPECT_EQ(j["frames"], 5);
  EXPECT_EQ(j["width"], 96);
  EXPECT_EQ(j["has_instances"], true);
}

TEST(Euroc, NotAnEurocFolder) {
  TempDir tmp("euroc_empty");
  fs::create_directories(tmp / "mav0");
  DatasetConfig cfg;
  cfg.format = "euroc";
  expectInputError([&] { openDataset(tmp.path(), cfg); }, tmp / "mav0" / "cam0" / "sensor.yaml", {"does not exist"});
}

}  // namespace
}  // namespace fa::dataset
