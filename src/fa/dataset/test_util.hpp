#pragma once
// Helpers for the dataset tests (included by src/fa/dataset/*_test.cpp only):
// the shared data folder, scratch folders, tiny synthetic dataset folders, the depth
// re-projection check and running the fa binary.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/error.hpp"
#include "fa/core/frame.hpp"

namespace fa::dataset::test {

/// Expects an InputError naming `file` (and every `also` fragment) from `action`.
inline void expectInputError(const std::function<void()>& action, const std::filesystem::path& file,
                             const std::vector<std::string>& also = {}) {
  try {
    action();
    ADD_FAILURE() << "expected an InputError naming " << file;
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(file.string()), std::string::npos) << what;
    for (const auto& s : also) EXPECT_NE(what.find(s), std::string::npos) << "'" << s << "' not in: " << what;
  }
}
namespace fs = std::filesystem;

inline fs::path sharedDataDir() { return FA_SHARED_DATA_DIR; }

/// The shared data folder `name`, or an empty path when it is absent.
inline fs::path sharedFolder(const std::string& name) {
  const fs::path p = sharedDataDir() / name;
  std::error_code ec;
  return fs::is_directory(p, ec) ? p : fs::path();
}

/// Declares `var` = the shared data folder `name`, or skips the test when it is absent.
#define FA_SHARED_FOLDER_OR_SKIP(var, name)                                                               \
  const std::filesystem::path var = ::fa::dataset::test::sharedFolder(name);                              \
  if (var.empty())                                                                                        \
  GTEST_SKIP() << "shared data folder " << (::fa::dataset::test::sharedDataDir() / (name)).string()      \
               << " is absent (real data is not in the repository; see ../shared/data/README.md)"

/// A fresh, uniquely named folder under the system temp folder, removed on destruction.
class TempDir {
 public:
  explicit TempDir(const std::string& tag) {
    static std::atomic<unsigned> counter{0};
    std::random_device rd;
    path_ = fs::temp_directory_path() / fmt::format("fa_{}_{}_{}_{:08x}", tag, ::getpid(), counter++, rd());
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const fs::path& path() const { return path_; }
  fs::path operator/(const std::string& rel) const { return path_ / rel; }

 private:
  fs::path path_;
};

inline void writeText(const fs::path& file, const std::string& text) {
  fs::create_directories(file.parent_path());
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out << text;
  ASSERT_TRUE(out.good()) << file;
}

/// Keeps the first half of a file (a truncated download or interrupted copy).
inline void truncateToHalf(const fs::path& file) { fs::resize_file(file, fs::file_size(file) / 2); }

inline void writeImageFile(const fs::path& file, const cv::Mat& image) {
  fs::create_directories(file.parent_path());
  ASSERT_TRUE(cv::imwrite(file.string(), image)) << file;
}

/// A textured colour image (so that JPEG files have some substance).
inline cv::Mat testColour(int width, int height, int seed) {
  cv::Mat img(height, width, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0, 255);
  return img;
}

/// A constant 16-bit depth image.
inline cv::Mat testDepth(int width, int height, unsigned raw) {
  return cv::Mat(height, width, CV_16UC1, cv::Scalar(raw));
}

/// Row-major 4x4 text of a pose translated by x along the world x axis.
inline std::string poseLine(double x) { return fmt::format("1 0 0 {} 0 1 0 0 0 0 1 0 0 0 0 1", x); }

/// Small synthetic folders of each layout: `frames` frames of width x height, depth 2 m,
/// poses moving 0.1 m per frame along x.
struct TinyLayout {
  int frames = 3;
  int width = 64;
  int height = 48;
  double depth_m = 2.0;
  double step_m = 0.1;
};

inline void makeTinyReplica(const fs::path& root, const TinyLayout& t = {}) {
  const double scale = 6553.5;
  std::string traj;
  for (int i = 0; i < t.frames; ++i) {
    writeImageFile(root / "results" / fmt::format("frame{:06d}.jpg", i), testColour(t.width, t.height, i));
    writeImageFile(root / "results" / fmt::format("depth{:06d}.png", i),
                   testDepth(t.width, t.height, unsigned(std::lround(t.depth_m * scale))));
    traj += poseLine(t.step_m * i) + "\n";
  }
  writeText(root / "traj.txt", traj);
  writeText(root / "cam_params.json",
            fmt::format(R"({{"camera": {{"w": {}, "h": {}, "fx": 50.0, "fy": 50.0, "cx": {}, "cy": {}, "scale": {}}}}})",
                        t.width, t.height, (t.width - 1) / 2.0, (t.height - 1) / 2.0, scale));
}

inline void makeTinySevenScenes(const fs::path& root, const TinyLayout& t = {}) {
  for (int i = 0; i < t.frames; ++i) {
    const std::string stem = fmt::format("frame-{:06d}", i);
    writeImageFile(root / (stem + ".color.jpg"), testColour(t.width, t.height, i));
    writeImageFile(root / (stem + ".depth.png"), testDepth(t.width, t.height, unsigned(std::lround(t.depth_m * 1000))));
    writeText(root / (stem + ".pose.txt"),
              fmt::format("1 0 0 {}\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", t.step_m * i));
  }
  writeText(root / "camera-intrinsics.txt",
            fmt::format("50 0 {}\n0 50 {}\n0 0 1\n", (t.width - 1) / 2.0, (t.height - 1) / 2.0));
}

inline void makeTinyReplicaSem(const fs::path& root, const TinyLayout& t = {}) {
  std::string traj;
  for (int i = 0; i < t.frames; ++i) {
    const std::string name = fmt::format("{:04d}.png", i);
    writeImageFile(root / "rgb" / name, testColour(t.width, t.height, i));
    writeImageFile(root / "depth" / name, testDepth(t.width, t.height, unsigned(std::lround(t.depth_m * 1000))));
    cv::Mat ids = testDepth(t.width, t.height, 0);
    ids(cv::Rect(0, 0, t.width / 2, t.height)).setTo(2);
    writeImageFile(root / "instance" / name, ids);
    traj += poseLine(t.step_m * i) + "\n";
  }
  writeText(root / "traj.txt", traj);
  writeText(root / "info_semantic.json",
            R"({"classes": [{"id": 7, "name": "chair"}, {"id": 9, "name": "table"}], "id_to_label": [-1, 9, 7]})");
}

inline void makeTinyTumKeyframes(const fs::path& root, const TinyLayout& t = {}) {
  std::string gt = "# timestamp tx ty tz qx qy qz qw\n";
  for (int i = 0; i < t.frames; ++i) {
    writeImageFile(root / "rgb" / fmt::format("{:04d}_rgb_raw.jpg", i), testColour(t.width, t.height, i));
    writeImageFile(root / "depth" / fmt::format("{:04d}_depth_raw.png", i),
                   testDepth(t.width, t.height, unsigned(std::lround(t.depth_m * 5000))));
    gt += fmt::format("{} {} 0 0 0 0 0 1\n", 100.0 + 0.5 * i, t.step_m * i);
  }
  writeText(root / "groundtruth.txt", gt);
}

/// Result of re-projecting the depth of frame 1 into frame 2.
struct Reprojection {
  double median_error_m = std::numeric_limits<double>::infinity();  ///< |z in C2 - depth 2|
  double overlap = 0;       ///< matched pixels / valid pixels of frame 1
  std::size_t matched = 0;  ///< pixels landing inside frame 2 on valid depth
};

/// Back-projects every valid depth pixel of frame 1 to point_C1, maps it to
/// point_C2 = T_C2W * T_WC1 * point_C1, projects it into frame 2 (nearest pixel) and
/// compares point_C2.z with frame 2's depth there.
inline Reprojection reprojectDepth(const PinholeCamera& cam, const cv::Mat& depth1, const Transform& T_WC1,
                                   const cv::Mat& depth2, const Transform& T_WC2) {
  const Transform T_C2C1 = T_WC2.inverse() * T_WC1;
  std::vector<double> errors;
  std::size_t valid = 0;
  for (int v = 0; v < depth1.rows; ++v) {
    const float* row = depth1.ptr<float>(v);
    for (int u = 0; u < depth1.cols; ++u) {
      if (!(row[u] > 0)) continue;
      ++valid;
      const Vec3 point_C2 = T_C2C1 * cam.backProject(u, v, row[u]);
      const auto uv = cam.project(point_C2);
      if (!uv || !cam.inImage(*uv)) continue;
      const float d2 = depth2.at<float>(int(std::lround(uv->y())), int(std::lround(uv->x())));
      if (!(d2 > 0)) continue;
      errors.push_back(std::abs(point_C2.z() - d2));
    }
  }
  Reprojection r;
  r.matched = errors.size();
  r.overlap = valid ? double(errors.size()) / double(valid) : 0.0;
  if (!errors.empty()) {
    std::nth_element(errors.begin(), errors.begin() + std::ptrdiff_t(errors.size() / 2), errors.end());
    r.median_error_m = errors[errors.size() / 2];
  }
  return r;
}

/// Exit code and captured output of one run of the fa binary.
struct CommandResult {
  int exit_code = -1;
  std::string out, err;
};

inline std::string readWholeFile(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Runs `FA_BINARY args` (args are pasted into a shell command line as they are).
inline CommandResult runFa(const std::string& args) {
  TempDir io("fa_run");
  const fs::path out = io / "stdout", err = io / "stderr";
  const std::string cmd = fmt::format("'{}' {} >'{}' 2>'{}'", FA_BINARY, args, out.string(), err.string());
  const int status = std::system(cmd.c_str());
  CommandResult r;
  r.exit_code = (status != -1 && WIFEXITED(status)) ? WEXITSTATUS(status) : -1;
  r.out = readWholeFile(out);
  r.err = readWholeFile(err);
  return r;
}

inline std::string quoted(const fs::path& p) { return fmt::format("'{}'", p.string()); }

}  // namespace fa::dataset::test
