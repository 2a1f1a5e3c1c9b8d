#include "fa/serve/mesh_codec.hpp"

#include <bit>
#include <cstring>
#include <stdexcept>

namespace fa::serve {

namespace {
template <class T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}
template <class T>
T get(const std::string& in, std::size_t& at) {
  if (at + sizeof(T) > in.size()) throw std::invalid_argument("mesh buffer truncated");
  T v;
  std::memcpy(&v, in.data() + at, sizeof(T));
  at += sizeof(T);
  return v;
}
constexpr char kMagic[8] = {'F', 'A', 'M', 'E', 'S', 'H', '0', '1'};
constexpr char kBlocksMagic[8] = {'F', 'A', 'B', 'L', 'K', 'S', '0', '1'};

void putPose(std::string& out, const Transform& T_WK) {
  const Eigen::Matrix4f T = T_WK.matrix().cast<float>();
  out.append(reinterpret_cast<const char*>(T.data()), 64);
}
Transform getPose(const std::string& in, std::size_t& at) {
  if (at + 64 > in.size()) throw std::invalid_argument("mesh buffer truncated");
  Eigen::Matrix4f T;
  std::memcpy(T.data(), in.data() + at, 64);
  at += 64;
  return Transform(T.cast<double>());
}
/// Vertices, colours, segment ids, triangles: the arrays of one mesh (both formats).
void putArrays(std::string& out, const map::Mesh& m) {
  for (const auto& v : m.vertices_K) out.append(reinterpret_cast<const char*>(v.data()), 12);
  for (std::size_t i = 0; i < m.vertices_K.size(); ++i) {
    const auto c = i < m.colours.size() ? m.colours[i] : std::array<std::uint8_t, 3>{200, 200, 200};
    out.push_back(char(c[0])), out.push_back(char(c[1])), out.push_back(char(c[2])), out.push_back(char(255));
  }
  for (std::size_t i = 0; i < m.vertices_K.size(); ++i) put(out, std::uint32_t(i < m.segments.size() ? m.segments[i] : 0));
  for (const auto& t : m.triangles) out.append(reinterpret_cast<const char*>(t.data()), 12);
}
void getArrays(const std::string& in, std::size_t& at, std::uint32_t n, std::uint32_t t, map::Mesh& m) {
  if (at + std::size_t(n) * 20 + std::size_t(t) * 12 > in.size()) throw std::invalid_argument("mesh buffer truncated");
  m.vertices_K.resize(n), m.colours.resize(n), m.segments.resize(n), m.triangles.resize(t);
  for (auto& p : m.vertices_K) std::memcpy(p.data(), in.data() + at, 12), at += 12;
  for (auto& c : m.colours) std::memcpy(c.data(), in.data() + at, 3), at += 4;
  for (auto& s : m.segments) s = get<std::uint32_t>(in, at);
  for (auto& tri : m.triangles) {
    std::memcpy(tri.data(), in.data() + at, 12), at += 12;
    if ((tri.array() < 0).any() || (tri.array() >= int(n)).any()) throw std::invalid_argument("mesh buffer: triangle index out of range");
  }
}
static_assert(std::endian::native == std::endian::little, "the mesh format is little-endian");
}  // namespace

std::string encodeMeshes(std::uint64_t version, const std::vector<const SubmapMesh*>& meshes) {
  std::size_t bytes = 16;
  for (const auto* m : meshes) bytes += 16 + 64 + m->mesh.vertices_K.size() * 20 + m->mesh.triangles.size() * 12;
  std::string out;
  out.reserve(bytes);
  out.append(kMagic, 8);
  put(out, std::uint32_t(version));
  put(out, std::uint32_t(meshes.size()));
  for (const auto* sm : meshes) {
    const auto& m = sm->mesh;
    put(out, std::uint32_t(sm->submap));
    put(out, std::uint32_t(m.vertices_K.size()));
    put(out, std::uint32_t(m.triangles.size()));
    put(out, std::uint32_t(0));
    putPose(out, sm->T_WK);
    putArrays(out, m);
  }
  return out;
}

std::vector<SubmapMesh> decodeMeshes(const std::string& in, std::uint64_t* version) {
  if (in.size() < 16 || std::memcmp(in.data(), kMagic, 8) != 0) throw std::invalid_argument("not an FAMESH01 buffer");
  std::size_t at = 8;
  const auto v = get<std::uint32_t>(in, at);
  if (version) *version = v;
  const auto count = get<std::uint32_t>(in, at);
  std::vector<SubmapMesh> out;
  for (std::uint32_t k = 0; k < count; ++k) {
    SubmapMesh sm;
    sm.submap = get<std::uint32_t>(in, at);
    const auto n = get<std::uint32_t>(in, at), t = get<std::uint32_t>(in, at);
    (void)get<std::uint32_t>(in, at);
    sm.T_WK = getPose(in, at);
    getArrays(in, at, n, t, sm.mesh);
    out.push_back(std::move(sm));
  }
  if (at != in.size()) throw std::invalid_argument("mesh buffer: trailing bytes");
  return out;
}

std::string encodeBlockUpdate(std::uint64_t version, std::uint64_t revision, bool full,
                              const std::vector<std::pair<std::size_t, Transform>>& poses,
                              const std::vector<std::pair<std::size_t, Eigen::Vector3i>>& removed,
                              const std::vector<std::tuple<std::size_t, Eigen::Vector3i, const map::Mesh*>>& changed) {
  std::size_t bytes = 36 + poses.size() * 68 + removed.size() * 16;
  for (const auto& c : changed) bytes += 24 + std::get<2>(c)->vertices_K.size() * 20 + std::get<2>(c)->triangles.size() * 12;
  std::string out;
  out.reserve(bytes);
  out.append(kBlocksMagic, 8);
  put(out, std::uint32_t(version));
  put(out, std::uint32_t(full ? 1 : 0));
  put(out, std::uint64_t(revision));
  put(out, std::uint32_t(poses.size()));
  for (const auto& [id, T] : poses) put(out, std::uint32_t(id)), putPose(out, T);
  put(out, std::uint32_t(removed.size()));
  for (const auto& [id, b] : removed) put(out, std::uint32_t(id)), out.append(reinterpret_cast<const char*>(b.data()), 12);
  put(out, std::uint32_t(changed.size()));
  for (const auto& [id, b, m] : changed) {
    put(out, std::uint32_t(id));
    out.append(reinterpret_cast<const char*>(b.data()), 12);
    put(out, std::uint32_t(m->vertices_K.size()));
    put(out, std::uint32_t(m->triangles.size()));
    putArrays(out, *m);
  }
  return out;
}

BlockUpdate decodeBlockUpdate(const std::string& in) {
  if (in.size() < 36 || std::memcmp(in.data(), kBlocksMagic, 8) != 0) throw std::invalid_argument("not an FABLKS01 buffer");
  std::size_t at = 8;
  BlockUpdate u;
  u.version = get<std::uint32_t>(in, at);
  u.full = get<std::uint32_t>(in, at) & 1;
  u.revision = get<std::uint64_t>(in, at);
  const auto nposes = get<std::uint32_t>(in, at);
  for (std::uint32_t k = 0; k < nposes; ++k) {
    const auto id = get<std::uint32_t>(in, at);
    u.poses.emplace_back(id, getPose(in, at));
  }
  auto block = [&] {
    Eigen::Vector3i b;
    for (int i = 0; i < 3; ++i) b[i] = get<std::int32_t>(in, at);
    return b;
  };
  const auto nremoved = get<std::uint32_t>(in, at);
  for (std::uint32_t k = 0; k < nremoved; ++k) {
    const auto id = get<std::uint32_t>(in, at);
    u.removed.emplace_back(id, block());
  }
  const auto nchanged = get<std::uint32_t>(in, at);
  for (std::uint32_t k = 0; k < nchanged; ++k) {
    BlockUpdate::Block b;
    b.submap = get<std::uint32_t>(in, at);
    b.block = block();
    const auto n = get<std::uint32_t>(in, at), t = get<std::uint32_t>(in, at);
    getArrays(in, at, n, t, b.mesh);
    u.changed.push_back(std::move(b));
  }
  if (at != in.size()) throw std::invalid_argument("mesh buffer: trailing bytes");
  return u;
}

}  // namespace fa::serve
