#include "fa/eval/ground_truth_points.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>
#include <tsl/robin_map.h>

#include "fa/core/error.hpp"

namespace fa::eval {
namespace fs = std::filesystem;

namespace {

static_assert(std::endian::native == std::endian::little, "the PLY reader assumes a little-endian host");

// ---- majority vote per voxel -------------------------------------------------------------

constexpr int kAxisBits = 21;
constexpr std::int64_t kAxisOffset = std::int64_t(1) << (kAxisBits - 1);  // 2^20 voxels each way

/// Votes of one class in one voxel. The voxel key packs (z, y, x) + 2^20 in 21 bits each, so
/// sorting keys sorts voxels by (z, y, x).
struct VoteKey {
  std::uint64_t voxel;
  int cls;
  bool operator==(const VoteKey& o) const { return voxel == o.voxel && cls == o.cls; }
};
struct VoteKeyHash {
  std::size_t operator()(const VoteKey& k) const {
    std::uint64_t h = k.voxel * 0x9E3779B97F4A7C15ULL ^ (std::uint64_t(std::uint32_t(k.cls)) * 0xC2B2AE3D27D4EB4FULL);
    return std::size_t(h ^ (h >> 29));
  }
};

class MajorityGrid {
 public:
  explicit MajorityGrid(double voxel_size) : vs_(voxel_size) {
    if (!(voxel_size > 0)) throw std::invalid_argument("voxel size must be positive");
  }
  void add(double x, double y, double z, int cls) { ++votes_[{key(x, y, z), cls}]; }

  LabelledPoints result(std::vector<std::string> class_names, const AbstainingClasses& abstaining) const {
    struct Entry {
      std::uint64_t voxel;
      int cls;
      std::uint32_t count;
      bool abstains;
    };
    std::vector<char> abstains(class_names.size(), 0);
    if (abstaining)
      for (std::size_t c = 0; c < class_names.size(); ++c) abstains[c] = c == 0 || classNameIn(class_names[c], *abstaining);
    std::vector<Entry> entries;
    entries.reserve(votes_.size());
    for (const auto& [k, n] : votes_) {
      if (k.cls < 0 || std::size_t(k.cls) >= class_names.size())
        throw std::invalid_argument(fmt::format("class id {} outside the class table ({} names)", k.cls, class_names.size()));
      entries.push_back({k.voxel, k.cls, n, abstains[std::size_t(k.cls)] != 0});
    }
    // Per voxel: voting classes before abstaining ones, then most votes, then the lower class
    // id (the tie rule).
    std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
      if (a.voxel != b.voxel) return a.voxel < b.voxel;
      if (a.abstains != b.abstains) return b.abstains;
      if (a.count != b.count) return a.count > b.count;
      return a.cls < b.cls;
    });
    LabelledPoints out;
    out.class_names = std::move(class_names);
    const std::uint64_t mask = (std::uint64_t(1) << kAxisBits) - 1;
    for (std::size_t i = 0; i < entries.size(); ++i) {
      if (i > 0 && entries[i].voxel == entries[i - 1].voxel) continue;
      const std::uint64_t v = entries[i].voxel;
      const auto centre = [&](int shift) {
        return float((double(std::int64_t((v >> shift) & mask) - kAxisOffset) + 0.5) * vs_);
      };
      out.xyz.emplace_back(centre(0), centre(kAxisBits), centre(2 * kAxisBits));
      out.class_id.push_back(entries[i].cls);
    }
    return out;
  }

 private:
  std::uint64_t key(double x, double y, double z) const {
    std::uint64_t k = 0;
    int shift = 0;
    for (double c : {x, y, z}) {
      const double f = std::floor(c / vs_);
      if (!(f >= -double(kAxisOffset) && f < double(kAxisOffset)))
        throw std::invalid_argument(fmt::format("point coordinate {} m is outside the voxel grid (2^20 voxels of {} m)", c, vs_));
      k |= std::uint64_t(std::int64_t(f) + kAxisOffset) << shift;
      shift += kAxisBits;
    }
    return k;
  }

  double vs_;
  tsl::robin_map<VoteKey, std::uint32_t, VoteKeyHash> votes_;
};

// ---- PLY ---------------------------------------------------------------------------------

struct PlyProperty {
  std::string name;
  std::string type;
  std::size_t offset = 0;
  std::size_t size = 0;
};

std::size_t plyTypeSize(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "int32" || t == "uint32" || t == "float" || t == "float32") return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

double plyValue(const char* p, const std::string& t) {
  auto get = [p](auto v) {
    std::memcpy(&v, p, sizeof(v));
    return double(v);
  };
  if (t == "char" || t == "int8") return get(std::int8_t{});
  if (t == "uchar" || t == "uint8") return get(std::uint8_t{});
  if (t == "short" || t == "int16") return get(std::int16_t{});
  if (t == "ushort" || t == "uint16") return get(std::uint16_t{});
  if (t == "int" || t == "int32") return get(std::int32_t{});
  if (t == "uint" || t == "uint32") return get(std::uint32_t{});
  if (t == "float" || t == "float32") return get(float{});
  return get(double{});
}

}  // namespace

LabelledPoints readLabelledPointsPly(const fs::path& file, std::vector<std::string> class_names) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(file, "cannot open (missing or unreadable)");
  std::ostringstream ss;
  ss << in.rdbuf();
  const std::string data = ss.str();

  const std::string end_marker = "end_header\n";
  const auto end = data.find(end_marker);
  if (data.rfind("ply\n", 0) != 0 || end == std::string::npos)
    throw InputError(file, "not a PLY file (no 'ply' magic line or no 'end_header')");
  std::istringstream header(data.substr(0, end));
  std::string line;
  std::getline(header, line);  // "ply"
  bool format_ok = false, in_vertex = false, seen_element = false;
  std::size_t count = 0, stride = 0;
  std::vector<PlyProperty> props;
  while (std::getline(header, line)) {
    std::istringstream ls(line);
    std::string word;
    ls >> word;
    if (word == "format") {
      std::string fmt_name, version;
      ls >> fmt_name >> version;
      if (fmt_name != "binary_little_endian")
        throw InputError(file, "PLY format '" + fmt_name + "' is not supported (binary_little_endian only)");
      format_ok = true;
    } else if (word == "element") {
      std::string name;
      long long n = -1;
      ls >> name >> n;
      if (!seen_element) {
        if (name != "vertex") throw InputError(file, "the first PLY element is '" + name + "', expected 'vertex'");
        if (n < 0) throw InputError(file, "bad vertex count in: " + line);
        count = std::size_t(n);
        in_vertex = true;
      } else {
        in_vertex = false;  // elements after the vertices are not read
      }
      seen_element = true;
    } else if (word == "property" && in_vertex) {
      std::string type, name;
      ls >> type >> name;
      if (type == "list") throw InputError(file, "list properties in the vertex element are not supported");
      const std::size_t size = plyTypeSize(type);
      if (size == 0) throw InputError(file, "unknown PLY property type '" + type + "'");
      props.push_back({name, type, stride, size});
      stride += size;
    }
  }
  if (!format_ok) throw InputError(file, "PLY header has no format line");
  auto find = [&](const std::string& name) -> const PlyProperty* {
    for (const auto& p : props)
      if (p.name == name) return &p;
    return nullptr;
  };
  const PlyProperty *px = find("x"), *py = find("y"), *pz = find("z"), *pc = find("class"), *pi = find("instance");
  if (!px || !py || !pz) throw InputError(file, "vertex element has no x, y, z properties");
  if (!pc) throw InputError(file, "vertex element has no 'class' property");

  const std::size_t body = end + end_marker.size();
  const std::size_t need = count * stride, have = data.size() - body;
  if (have < need)
    throw InputError(file, fmt::format("truncated: {} vertices need {} bytes of data, the file has {}", count, need, have));

  LabelledPoints out;
  out.class_names = std::move(class_names);
  out.xyz.resize(count);
  out.class_id.resize(count);
  if (pi) out.instance.resize(count);
  for (std::size_t i = 0; i < count; ++i) {
    const char* rec = data.data() + body + i * stride;
    out.xyz[i] = Eigen::Vector3f(float(plyValue(rec + px->offset, px->type)), float(plyValue(rec + py->offset, py->type)),
                                 float(plyValue(rec + pz->offset, pz->type)));
    const double c = plyValue(rec + pc->offset, pc->type);
    if (!(c >= 0 && c < double(out.class_names.size())) || c != std::floor(c))
      throw InputError(file, fmt::format("vertex {}: class id {} outside the class table ({} names)", i, c,
                                         out.class_names.size()));
    out.class_id[i] = int(c);
    if (pi) out.instance[i] = int(plyValue(rec + pi->offset, pi->type));
  }
  return out;
}

LabelledPoints syntheticGroundTruth(const fs::path& scene_dir) {
  const auto ds = dataset::openDataset(scene_dir);
  if (ds->format() != "synthetic" && ds->format() != "euroc")
    throw InputError(scene_dir, "is a '" + ds->format() + "' dataset, not a synthetic scene (fa sim output)");
  const auto gt = dataset::openGroundTruth(*ds);
  if (!gt) throw InputError(scene_dir, "has no ground-truth tables");
  return readLabelledPointsPly(scene_dir / "gt_points.ply", gt->tables().class_names);
}

LabelledPoints backProjectGroundTruth(const dataset::Dataset& ds, const dataset::GroundTruth& gt,
                                      const BackProjectOptions& opt) {
  if (opt.frame_stride == 0 || opt.pixel_stride <= 0) throw std::invalid_argument("strides must be positive");
  MajorityGrid grid(opt.voxel_size);
  const auto& cam = ds.camera();
  const auto& tables = gt.tables();
  RgbdFrame frame;
  dataset::FrameLabels labels;
  std::size_t used = 0;
  for (std::size_t i = 0; i < ds.size(); i += opt.frame_stride) {
    if (opt.max_frames > 0 && used >= opt.max_frames) break;
    const auto pose = ds.pose(i);
    if (!pose) continue;
    ds.load(i, frame);
    gt.load(i, labels);
    if (labels.instance.size() != frame.depth.size() || labels.instance.type() != CV_32SC1)
      throw InputError(ds.root(), fmt::format("frame {}: instance image {}x{} does not match the depth image {}x{}", i,
                                              labels.instance.cols, labels.instance.rows, frame.depth.cols, frame.depth.rows));
    ++used;
    const Transform& T_WC = *pose;
    for (int v = 0; v < frame.depth.rows; v += opt.pixel_stride) {
      const float* d = frame.depth.ptr<float>(v);
      const std::int32_t* id = labels.instance.ptr<std::int32_t>(v);
      for (int u = 0; u < frame.depth.cols; u += opt.pixel_stride) {
        const float z = d[u];
        if (!(z > 0) || (opt.max_depth > 0 && z > opt.max_depth)) continue;
        const Vec3 point_W = T_WC * cam.backProject(u, v, z);
        grid.add(point_W.x(), point_W.y(), point_W.z(), tables.classOf(id[u]));
      }
    }
  }
  return grid.result(tables.class_names, opt.abstaining);
}

LabelledPoints backProjectGroundTruth(const fs::path& dataset_dir, const BackProjectOptions& opt) {
  const auto ds = dataset::openDataset(dataset_dir);
  const auto gt = dataset::openGroundTruth(*ds);
  if (!gt)
    throw InputError(dataset_dir, "has no per-pixel ground truth (needs a synthetic scene, or replica-sem with "
                                  "info_semantic.json)");
  return backProjectGroundTruth(*ds, *gt, opt);
}

LabelledPoints voxeliseMajority(const LabelledPoints& points, double voxel_size, const AbstainingClasses& abstaining) {
  if (points.class_id.size() != points.xyz.size()) throw std::invalid_argument("labelled points: xyz and class ids differ in number");
  MajorityGrid grid(voxel_size);
  for (std::size_t i = 0; i < points.size(); ++i)
    grid.add(points.xyz[i].x(), points.xyz[i].y(), points.xyz[i].z(), points.class_id[i]);
  return grid.result(points.class_names, abstaining);
}

}  // namespace fa::eval
