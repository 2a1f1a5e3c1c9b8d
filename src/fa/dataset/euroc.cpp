#include "fa/dataset/euroc.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <unordered_map>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <yaml-cpp/yaml.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/dataset/reader_util.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

namespace {

/// Ground-truth rows further apart than this are not interpolated across (a gap).
constexpr std::int64_t kMaxGroundTruthGapNs = 100'000'000;  // 0.1 s

/// Seconds of a nanosecond timestamp: whole seconds and the remainder converted apart, so
/// that large (epoch) timestamps lose no more than the last bit of the double.
double nsToSeconds(std::int64_t ns) {
  const std::int64_t s = ns / 1'000'000'000, r = ns % 1'000'000'000;
  return double(s) + double(r) * 1e-9;
}

std::string_view trim(std::string_view s) {
  const auto first = s.find_first_not_of(" \t\r\n");
  if (first == std::string_view::npos) return {};
  const auto last = s.find_last_not_of(" \t\r\n");
  return s.substr(first, last - first + 1);
}

struct CsvRow {
  std::size_t line = 0;  // 1-based
  std::vector<std::string> fields;
};

/// Data rows of a comma-separated file: lines starting with '#' (the header) and blank lines
/// are skipped, fields are trimmed.
std::vector<CsvRow> readCsv(const fs::path& file) {
  detail::requireFile(file);
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(file, "cannot open file for reading");
  std::vector<CsvRow> rows;
  std::string line;
  std::size_t number = 0;
  while (std::getline(in, line)) {
    ++number;
    const std::string_view t = trim(line);
    if (t.empty() || t.front() == '#') continue;
    CsvRow row;
    row.line = number;
    std::size_t start = 0;
    while (true) {
      const auto comma = t.find(',', start);
      row.fields.emplace_back(trim(t.substr(start, comma == std::string_view::npos ? comma : comma - start)));
      if (comma == std::string_view::npos) break;
      start = comma + 1;
    }
    rows.push_back(std::move(row));
  }
  if (in.bad()) throw InputError(file, "read error");
  return rows;
}

std::int64_t parseNs(const std::string& s, const fs::path& file, std::size_t line) {
  std::int64_t v = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || ec != std::errc() || ptr != s.data() + s.size())
    throw InputError(file, fmt::format("line {}: '{}' is not a timestamp in integer nanoseconds", line, s));
  return v;
}

double parseValue(const std::string& s, const fs::path& file, std::size_t line, std::size_t column) {
  const std::string_view digits = !s.empty() && s.front() == '+' ? std::string_view(s).substr(1) : std::string_view(s);
  double v = 0;
  const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v);
  if (digits.empty() || ec != std::errc() || ptr != digits.data() + digits.size())
    throw InputError(file, fmt::format("line {}: column {} ('{}') is not a number", line, column + 1, s));
  if (!std::isfinite(v)) throw InputError(file, fmt::format("line {}: column {} ('{}') is not finite", line, column + 1, s));
  return v;
}

void requireColumns(const CsvRow& row, std::size_t n, const fs::path& file, const char* what) {
  if (row.fields.size() < n)
    throw InputError(file, fmt::format("line {}: expected {} comma-separated columns ({}), got {}", row.line, n, what,
                                       row.fields.size()));
}

// --- YAML ---------------------------------------------------------------------------------

/// A sensor.yaml as a YAML map. EuRoC's files start with OpenCV's "%YAML:1.0" directive,
/// which yaml-cpp rejects: that first line is dropped.
YAML::Node loadSensorYaml(const fs::path& file) {
  detail::requireFile(file);
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(file, "cannot open file for reading");
  std::stringstream buffer;
  buffer << in.rdbuf();
  std::string text = buffer.str();
  if (text.rfind("%YAML", 0) == 0) {
    const auto nl = text.find('\n');
    text = nl == std::string::npos ? std::string() : text.substr(nl + 1);
  }
  try {
    YAML::Node root = YAML::Load(text);
    if (!root.IsMap()) throw InputError(file, "expected a YAML mapping of sensor fields");
    return root;
  } catch (const YAML::Exception& e) {
    throw InputError(file, std::string("invalid YAML: ") + e.what());
  }
}

YAML::Node field(const YAML::Node& map, const char* key, const fs::path& file) {
  const YAML::Node& m = map;
  YAML::Node n = m[key];
  if (!n.IsDefined() || n.IsNull()) throw InputError(file, fmt::format("missing field '{}'", key));
  return n;
}

std::vector<double> numberList(const YAML::Node& n, const std::string& what, const fs::path& file) {
  if (!n.IsSequence()) throw InputError(file, fmt::format("field '{}' must be a list of numbers", what));
  std::vector<double> v;
  for (const auto& x : n) {
    try {
      v.push_back(x.as<double>());
    } catch (const YAML::Exception&) {
      throw InputError(file, fmt::format("field '{}': '{}' is not a number", what, x.IsScalar() ? x.Scalar() : "?"));
    }
  }
  return v;
}

std::string scalarField(const YAML::Node& map, const char* key, const fs::path& file) {
  const YAML::Node n = field(map, key, file);
  if (!n.IsScalar()) throw InputError(file, fmt::format("field '{}' must be a single value", key));
  return n.Scalar();
}

/// T_BS: a map with rows: 4, cols: 4 and a data list of 16 row-major numbers (a bare
/// 16-number list is accepted too). The rotation is re-orthonormalised (the files give
/// about 12 digits).
Transform readTBS(const YAML::Node& root, const fs::path& file) {
  const YAML::Node t = field(root, "T_BS", file);
  // (No YAML::Node assignment here: yaml-cpp's operator= rebinds the node it refers to.)
  const YAML::Node data = t.IsMap() ? t["data"] : t;
  if (t.IsMap()) {
    for (const char* k : {"rows", "cols"}) {
      const YAML::Node d = t[k];
      if (!d.IsDefined()) continue;
      int v = 0;
      try {
        v = d.as<int>();
      } catch (const YAML::Exception&) {
        v = -1;
      }
      if (v != 4) throw InputError(file, fmt::format("field 'T_BS.{}' must be 4", k));
    }
    if (!data.IsDefined() || data.IsNull()) throw InputError(file, "missing field 'T_BS.data'");
  }
  const auto v = numberList(data, "T_BS.data", file);
  if (v.size() != 16) throw InputError(file, fmt::format("field 'T_BS.data' must have 16 numbers, got {}", v.size()));
  Mat4 M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = v[std::size_t(4 * r + c)];
  if (!M.allFinite()) throw InputError(file, "field 'T_BS.data' has non-finite numbers");
  if ((M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-6)
    throw InputError(file, "field 'T_BS.data': the last row must be 0 0 0 1");
  const Mat3 R = M.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Mat3::Identity()).norm() > 1e-3 || R.determinant() < 0)
    throw InputError(file, "field 'T_BS.data': the rotation part is not a rotation matrix");
  return orthonormalised(fromMatrix(M));
}

double optionalNumber(const YAML::Node& root, const char* key, const fs::path& file, double fallback) {
  const YAML::Node n = root[key];
  if (!n.IsDefined() || n.IsNull()) return fallback;
  try {
    return n.as<double>();
  } catch (const YAML::Exception&) {
    throw InputError(file, fmt::format("field '{}' is not a number", key));
  }
}

// --- streams ------------------------------------------------------------------------------

struct CamRow {
  std::int64_t ns = 0;
  std::string filename;
  std::size_t line = 0;
};

/// timestamp [ns], filename rows, sorted by time; a repeated timestamp is an error.
std::vector<CamRow> readCameraCsv(const fs::path& file) {
  std::vector<CamRow> out;
  for (const auto& row : readCsv(file)) {
    requireColumns(row, 2, file, "timestamp [ns],filename");
    CamRow r{parseNs(row.fields[0], file, row.line), row.fields[1], row.line};
    if (r.filename.empty()) throw InputError(file, fmt::format("line {}: empty file name", row.line));
    out.push_back(std::move(r));
  }
  std::stable_sort(out.begin(), out.end(), [](const CamRow& a, const CamRow& b) { return a.ns < b.ns; });
  for (std::size_t k = 1; k < out.size(); ++k)
    if (out[k].ns == out[k - 1].ns)
      throw InputError(file, fmt::format("line {}: timestamp {} appears twice", out[k].line, out[k].ns));
  return out;
}

struct GtRow {
  std::int64_t ns = 0;
  Vec3 p = Vec3::Zero();
  Quat q = Quat::Identity();
};

std::optional<Transform> interpolatePose(const std::vector<GtRow>& rows, std::int64_t t) {
  const auto it = std::lower_bound(rows.begin(), rows.end(), t, [](const GtRow& r, std::int64_t x) { return r.ns < x; });
  if (it == rows.end()) return std::nullopt;
  if (it->ns == t) return makeTransform(it->q.toRotationMatrix(), it->p);
  if (it == rows.begin()) return std::nullopt;
  const auto prev = it - 1;
  if (it->ns - prev->ns > kMaxGroundTruthGapNs) return std::nullopt;
  const double a = double(t - prev->ns) / double(it->ns - prev->ns);
  const Quat q = prev->q.slerp(a, it->q).normalized();
  return makeTransform(q.toRotationMatrix(), (1 - a) * prev->p + a * it->p);
}

cv::Mat cameraMatrix(const AslCameraCalibration& c) {
  return (cv::Mat_<double>(3, 3) << c.fu, 0, c.cu, 0, c.fv, c.cv, 0, 0, 1);
}

cv::Mat distortionVector(const AslCameraCalibration& c) {
  cv::Mat d(1, int(c.distortion.size()), CV_64F);
  for (std::size_t k = 0; k < c.distortion.size(); ++k) d.at<double>(0, int(k)) = c.distortion[k];
  return d;
}

Mat3 toMat3(const cv::Mat& m) {
  Mat3 R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = m.at<double>(r, c);
  return R;
}

// The scene.json tables, read as SyntheticDataset reads them.
GroundTruthTables readTables(const fs::path& file) {
  detail::requireFile(file);
  std::ifstream in(file);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw InputError(file, std::string("invalid JSON: ") + e.what());
  }
  GroundTruthTables t;
  try {
    for (const auto& c : j.at("classes")) t.class_names.push_back(c.at("name").get<std::string>());
    t.instance_class.assign(1, 0);
    t.instance_room.assign(1, 0);
    for (const auto& inst : j.at("instances")) {
      const auto id = inst.at("id").get<std::size_t>();
      if (id >= t.instance_class.size()) t.instance_class.resize(id + 1, 0), t.instance_room.resize(id + 1, 0);
      t.instance_class[id] = inst.at("class_id").get<int>();
      t.instance_room[id] = inst.value("room", 0);
    }
    auto classId = [&](const std::string& name) {
      const auto it = std::find(t.class_names.begin(), t.class_names.end(), name);
      return it == t.class_names.end() ? 0 : int(it - t.class_names.begin());
    };
    for (const auto& p : j.at("parts")) {
      const auto id = p.at("id").get<std::size_t>();
      if (id >= t.part_names.size()) t.part_names.resize(id + 1), t.part_class.resize(id + 1, 0);
      t.part_names[id] = p.at("name").get<std::string>();
      t.part_class[id] = classId(p.at("class").get<std::string>());
    }
    t.room_names.assign(1, "");
    t.room_types.assign(1, "");
    for (const auto& r : j.at("rooms")) {
      const auto id = r.at("id").get<std::size_t>();
      if (id >= t.room_names.size()) t.room_names.resize(id + 1), t.room_types.resize(id + 1);
      t.room_names[id] = r.at("name").get<std::string>();
      t.room_types[id] = r.at("type").get<std::string>();
    }
  } catch (const nlohmann::json::exception& e) {
    throw InputError(file, std::string("missing or malformed field: ") + e.what());
  }
  return t;
}

fs::path findMav0(const fs::path& root) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) throw InputError(root, "dataset folder does not exist");
  if (fs::is_directory(root / "mav0", ec)) return root / "mav0";
  if (fs::exists(root / "cam0" / "data.csv", ec)) return root;  // given the mav0 folder itself
  throw InputError(root / "mav0", "folder does not exist (an EuRoC / ASL sequence has mav0/cam0/data.csv)");
}

}  // namespace

AslCameraCalibration readAslCameraYaml(const fs::path& file) {
  const YAML::Node root = loadSensorYaml(file);
  AslCameraCalibration c;
  c.T_BS = readTBS(root, file);
  const auto res = numberList(field(root, "resolution", file), "resolution", file);
  if (res.size() != 2 || !(res[0] >= 1 && res[1] >= 1) || res[0] != std::floor(res[0]) || res[1] != std::floor(res[1]))
    throw InputError(file, "field 'resolution' must be [width, height] in whole pixels");
  c.width = int(res[0]);
  c.height = int(res[1]);
  const std::string model = scalarField(root, "camera_model", file);
  if (model != "pinhole")
    throw InputError(file, fmt::format("camera_model '{}' is not supported (only pinhole)", model));
  const auto k = numberList(field(root, "intrinsics", file), "intrinsics", file);
  if (k.size() != 4) throw InputError(file, fmt::format("field 'intrinsics' must be [fu, fv, cu, cv], got {} numbers", k.size()));
  c.fu = k[0], c.fv = k[1], c.cu = k[2], c.cv = k[3];
  if (!(c.fu > 0 && c.fv > 0) || !std::isfinite(c.cu) || !std::isfinite(c.cv))
    throw InputError(file, fmt::format("field 'intrinsics': invalid [{}, {}, {}, {}]", c.fu, c.fv, c.cu, c.cv));
  const std::string dist = scalarField(root, "distortion_model", file);
  if (dist != "radial-tangential" && dist != "radtan")
    throw InputError(file, fmt::format("distortion_model '{}' is not supported (only radial-tangential)", dist));
  c.distortion = numberList(field(root, "distortion_coefficients", file), "distortion_coefficients", file);
  if (c.distortion.size() != 4 && c.distortion.size() != 5)
    throw InputError(file, fmt::format("field 'distortion_coefficients' must be [k1, k2, p1, p2], got {} numbers",
                                       c.distortion.size()));
  for (double d : c.distortion)
    if (!std::isfinite(d)) throw InputError(file, "field 'distortion_coefficients' has non-finite numbers");
  c.rate_hz = optionalNumber(root, "rate_hz", file, 0);
  return c;
}

EurocDataset::EurocDataset(const fs::path& root, const DatasetConfig&) : Dataset(root), mav0_(findMav0(root)) {
  const fs::path cam0_dir = mav0_ / "cam0", cam1_dir = mav0_ / "cam1";
  cam0_ = readAslCameraYaml(cam0_dir / "sensor.yaml");
  cam1_ = readAslCameraYaml(cam1_dir / "sensor.yaml");
  if (cam0_.width != cam1_.width || cam0_.height != cam1_.height)
    throw InputError(cam1_dir / "sensor.yaml", fmt::format("resolution {}x{} differs from cam0's {}x{}", cam1_.width,
                                                           cam1_.height, cam0_.width, cam0_.height));

  // Stereo pairs: cam0 rows with a cam1 image at the same timestamp.
  const fs::path cam0_csv = cam0_dir / "data.csv", cam1_csv = cam1_dir / "data.csv";
  const auto rows0 = readCameraCsv(cam0_csv);
  const auto rows1 = readCameraCsv(cam1_csv);
  summary_.cam0_rows = rows0.size();
  summary_.cam1_rows = rows1.size();
  if (rows0.empty()) throw InputError(cam0_csv, "lists no images");
  std::unordered_map<std::int64_t, fs::path> right_by_ns;
  std::error_code ec;
  for (const auto& r : rows1) {
    fs::path file = cam1_dir / "data" / r.filename;
    if (!fs::is_regular_file(file, ec)) {
      ++summary_.cam1_missing_images;  // real EuRoC: cam1 lists rows without images
      continue;
    }
    right_by_ns.emplace(r.ns, std::move(file));
  }
  std::size_t paired_right = 0;
  for (const auto& r : rows0) {
    const auto it = right_by_ns.find(r.ns);
    if (it == right_by_ns.end()) {
      ++summary_.cam0_unpaired;
      continue;
    }
    Frame f;
    f.ns = r.ns;
    f.left = cam0_dir / "data" / r.filename;
    if (!fs::is_regular_file(f.left, ec))
      throw InputError(f.left, fmt::format("file does not exist (listed in {} line {})", cam0_csv.string(), r.line));
    f.right = it->second;
    frames_.push_back(std::move(f));
    ++paired_right;
  }
  summary_.cam1_unpaired = right_by_ns.size() - paired_right;
  summary_.frames = frames_.size();
  if (frames_.empty())
    throw InputError(cam1_csv, fmt::format("shares no timestamp with {} ({} cam0 rows, {} cam1 rows with images)",
                                           cam0_csv.string(), rows0.size(), right_by_ns.size()));

  // Rectification of the pair. T_C1C0 maps cam0 points to cam1 (OpenCV's R, T).
  const cv::Size size(cam0_.width, cam0_.height);
  const Transform T_C1C0 = cam1_.T_BS.inverse() * cam0_.T_BS;
  cv::Mat R(3, 3, CV_64F), T(3, 1, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R.at<double>(r, c) = T_C1C0.linear()(r, c);
    T.at<double>(r, 0) = T_C1C0.translation()(r);
  }
  const fs::path yaml1 = cam1_dir / "sensor.yaml";
  if (T_C1C0.translation().norm() < 1e-6) throw InputError(yaml1, "cam1 is at cam0's centre (no stereo baseline)");
  if (std::abs(T_C1C0.translation().y()) > std::abs(T_C1C0.translation().x()))
    throw InputError(yaml1, "cam1 is above or below cam0: only horizontal stereo pairs are supported");
  const cv::Mat K0 = cameraMatrix(cam0_), K1 = cameraMatrix(cam1_), D0 = distortionVector(cam0_),
                D1 = distortionVector(cam1_);
  cv::Mat R1, R2, P1, P2, Q;
  try {
    cv::stereoRectify(K0, D0, K1, D1, size, R, T, R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY, 0, size);
  } catch (const cv::Exception& e) {
    throw InputError(yaml1, std::string("stereo rectification failed: ") + e.what());
  }
  if (!(P2.at<double>(0, 3) < 0))
    throw InputError(yaml1, "cam1 is to the left of cam0: cam0 must be the left camera of the pair");
  R1_ = toMat3(R1);
  R2_ = toMat3(R2);
  camera_ = {cam0_.width, cam0_.height, P1.at<double>(0, 0), P1.at<double>(1, 1), P1.at<double>(0, 2), P1.at<double>(1, 2)};
  baseline_ = std::abs(P2.at<double>(0, 3) / P2.at<double>(0, 0));
  if (!camera_.valid() || !std::isfinite(camera_.cx) || !std::isfinite(camera_.cy) || !std::isfinite(baseline_))
    throw InputError(yaml1, "stereo rectification gave an invalid camera: " + camera_.toString());
  cv::initUndistortRectifyMap(K0, D0, R1, P1, size, CV_32FC1, map0x_, map0y_);
  cv::initUndistortRectifyMap(K1, D1, R2, P2, size, CV_32FC1, map1x_, map1y_);

  // IMU.
  const fs::path imu_dir = mav0_ / "imu0", imu_csv = imu_dir / "data.csv", imu_yaml = imu_dir / "sensor.yaml";
  double imu_rate = 0;
  if (fs::exists(imu_yaml, ec)) {
    const YAML::Node y = loadSensorYaml(imu_yaml);
    T_BS_imu_ = readTBS(y, imu_yaml);
    imu_rate = optionalNumber(y, "rate_hz", imu_yaml, 0);
  }
  if (fs::exists(imu_csv, ec)) {
    if (!fs::exists(imu_yaml, ec)) throw InputError(imu_yaml, "file does not exist (the IMU's T_BS)");
    std::int64_t last_ns = 0;
    for (const auto& row : readCsv(imu_csv)) {
      requireColumns(row, 7, imu_csv, "timestamp [ns], w_RS_S x y z, a_RS_S x y z");
      const std::int64_t ns = parseNs(row.fields[0], imu_csv, row.line);
      if (!imu_.empty() && ns <= last_ns)
        throw InputError(imu_csv, fmt::format("line {}: timestamp {} is not after the previous one", row.line, ns));
      last_ns = ns;
      double v[6];
      for (std::size_t k = 0; k < 6; ++k) v[k] = parseValue(row.fields[k + 1], imu_csv, row.line, k + 1);
      ImuSample s;
      s.timestamp = nsToSeconds(ns);
      s.gyr_S = Vec3(v[0], v[1], v[2]);
      s.acc_S = Vec3(v[3], v[4], v[5]);
      imu_.push_back(s);
    }
    if (imu_.empty()) throw InputError(imu_csv, "has no samples");
    if (!(imu_rate > 0) && imu_.size() > 1)
      imu_rate = double(imu_.size() - 1) / (imu_.back().timestamp - imu_.front().timestamp);
    const double slack = imu_rate > 0 ? 1.0 / imu_rate : 0.0;
    const double f0 = nsToSeconds(frames_.front().ns), f1 = nsToSeconds(frames_.back().ns);
    if (imu_.front().timestamp > f0 + slack || imu_.back().timestamp < f1 - slack)
      throw InputError(imu_csv, fmt::format("the IMU samples span [{:.6f}, {:.6f}] s but the frames span [{:.6f}, {:.6f}] s "
                                            "(the IMU must cover the frames)",
                                            imu_.front().timestamp, imu_.back().timestamp, f0, f1));
    summary_.imu_samples = imu_.size();
  }
  // Rectified left camera C in the IMU frame S: S <- B <- cam0 <- C.
  T_SC_ = T_BS_imu_.inverse() * cam0_.T_BS * makeTransform(R1_.transpose(), Vec3::Zero());

  // Ground truth: T_W Sgt of the estimator's frame (the IMU in EuRoC), at its own rate.
  poses_.assign(frames_.size(), std::nullopt);
  const fs::path gt_dir = mav0_ / "state_groundtruth_estimate0", gt_csv = gt_dir / "data.csv",
                 gt_yaml = gt_dir / "sensor.yaml";
  if (fs::exists(gt_csv, ec)) {
    Transform T_BSgt = Transform::Identity();
    if (fs::exists(gt_yaml, ec)) T_BSgt = readTBS(loadSensorYaml(gt_yaml), gt_yaml);
    std::vector<GtRow> gt;
    for (const auto& row : readCsv(gt_csv)) {
      requireColumns(row, 8, gt_csv, "timestamp [ns], p_RS_R x y z, q_RS w x y z, ...");
      GtRow g;
      g.ns = parseNs(row.fields[0], gt_csv, row.line);
      double v[7];
      for (std::size_t k = 0; k < 7; ++k) v[k] = parseValue(row.fields[k + 1], gt_csv, row.line, k + 1);
      g.p = Vec3(v[0], v[1], v[2]);
      const Quat q(v[3], v[4], v[5], v[6]);
      if (!(std::abs(q.norm() - 1) < 0.1))
        throw InputError(gt_csv, fmt::format("line {}: quaternion q_RS has norm {:.4f}, expected 1", row.line, q.norm()));
      g.q = q.normalized();
      if (!gt.empty() && g.ns <= gt.back().ns)
        throw InputError(gt_csv, fmt::format("line {}: timestamp {} is not after the previous one", row.line, g.ns));
      gt.push_back(g);
    }
    summary_.ground_truth_rows = gt.size();
    // T_WC = T_WSgt * T_SgtB * T_BSimu * T_SC.
    const Transform T_SgtC = T_BSgt.inverse() * T_BS_imu_ * T_SC_;
    for (std::size_t i = 0; i < frames_.size(); ++i) {
      if (const auto T_WSgt = interpolatePose(gt, frames_[i].ns)) {
        poses_[i] = *T_WSgt * T_SgtC;
        ++summary_.frames_with_pose;
      }
    }
  }

  // Our label extension.
  const fs::path labels_dir = mav0_ / "fa_labels";
  if (fs::is_directory(labels_dir, ec)) {
    const fs::path labels_csv = labels_dir / "data.csv";
    std::unordered_map<std::int64_t, std::string> by_ns;
    for (const auto& r : readCameraCsv(labels_csv)) by_ns.emplace(r.ns, r.filename);
    for (auto& f : frames_) {
      const auto it = by_ns.find(f.ns);
      if (it == by_ns.end()) throw InputError(labels_csv, fmt::format("has no row for frame timestamp {}", f.ns));
      f.label_file = it->second;
    }
    tables_ = readTables(labels_dir / "scene.json");
    has_labels_ = true;
    summary_.labels = true;
  }
}

void EurocDataset::checkIndex(std::size_t i) const {
  if (i >= frames_.size()) throw std::out_of_range(fmt::format("frame {} of {} ({})", i, frames_.size(), root_.string()));
}

std::optional<Transform> EurocDataset::pose(std::size_t i) const {
  checkIndex(i);
  return poses_[i];
}

double EurocDataset::timestamp(std::size_t i) const {
  checkIndex(i);
  return nsToSeconds(frames_[i].ns);
}

std::int64_t EurocDataset::timestampNs(std::size_t i) const {
  checkIndex(i);
  return frames_[i].ns;
}

void EurocDataset::loadRectified(const fs::path& file, const cv::Mat& map_x, const cv::Mat& map_y, cv::Mat& out) const {
  const cv::Mat decoded = readColour(file);
  if (decoded.cols != cam0_.width || decoded.rows != cam0_.height)
    throw InputError(file, fmt::format("image is {}x{}, expected {}x{} (sensor.yaml resolution)", decoded.cols, decoded.rows,
                                       cam0_.width, cam0_.height));
  cv::Mat grey, rectified;
  cv::cvtColor(decoded, grey, cv::COLOR_BGR2GRAY);
  cv::remap(grey, rectified, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::cvtColor(rectified, out, cv::COLOR_GRAY2BGR);
}

void EurocDataset::load(std::size_t i, RgbdFrame& frame) const {
  checkIndex(i);
  frame.index = i;
  frame.timestamp = timestamp(i);
  frame.T_WC = poses_[i];
  frame.depth.release();
  loadRectified(frames_[i].left, map0x_, map0y_, frame.colour);
  imuBetween(i > 0 ? timestamp(i - 1) : -std::numeric_limits<double>::infinity(), frame.timestamp, frame.imu);
}

void EurocDataset::loadRight(std::size_t i, cv::Mat& right) const {
  checkIndex(i);
  loadRectified(frames_[i].right, map1x_, map1y_, right);
}

void EurocDataset::imuBetween(double t0, double t1, std::vector<ImuSample>& out) const {
  out.clear();
  auto it = std::upper_bound(imu_.begin(), imu_.end(), t0, [](double t, const ImuSample& s) { return t < s.timestamp; });
  for (; it != imu_.end() && it->timestamp <= t1; ++it) out.push_back(*it);
}

cv::Mat EurocDataset::loadLabels(std::size_t i, const std::string& kind) const {
  checkIndex(i);
  if (kind != "instance" && kind != "class" && kind != "part" && kind != "room")
    throw std::invalid_argument("label kind must be instance, class, part or room, got '" + kind + "'");
  if (!has_labels_) throw InputError(mav0_ / "fa_labels", "this sequence has no labels (folder does not exist)");
  const fs::path file = mav0_ / "fa_labels" / kind / frames_[i].label_file;
  const cv::Mat raw = readU16(file);
  if (raw.cols != cam0_.width || raw.rows != cam0_.height)
    throw InputError(file, fmt::format("label image is {}x{}, expected {}x{} (cam0's resolution)", raw.cols, raw.rows,
                                       cam0_.width, cam0_.height));
  cv::Mat rectified, ids;
  cv::remap(raw, rectified, map0x_, map0y_, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  rectified.convertTo(ids, CV_32S);
  return ids;
}

SensorRig EurocDataset::rig() const {
  SensorRig r;
  r.depth = false;
  r.stereo = true;
  r.imu = !imu_.empty();
  r.poses = summary_.frames_with_pose > 0;
  r.instances = has_labels_;
  r.stereo_baseline = baseline_;
  r.T_SC = T_SC_;
  return r;
}

std::unique_ptr<Dataset> openEurocDataset(const fs::path& root, const DatasetConfig& cfg) {
  return std::make_unique<EurocDataset>(root, cfg);
}

}  // namespace fa::dataset
