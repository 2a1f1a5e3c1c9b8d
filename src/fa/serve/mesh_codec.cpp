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
    const Eigen::Matrix4f T = sm->T_WK.matrix().cast<float>();
    out.append(reinterpret_cast<const char*>(T.data()), 64);
    for (const auto& v : m.vertices_K) out.append(reinterpret_cast<const char*>(v.data()), 12);
    for (std::size_t i = 0; i < m.vertices_K.size(); ++i) {
      const auto c = i < m.colours.size() ? m.colours[i] : std::array<std::uint8_t, 3>{200, 200, 200};
      out.push_back(char(c[0])), out.push_back(char(c[1])), out.push_back(char(c[2])), out.push_back(char(255));
    }
    for (std::size_t i = 0; i < m.vertices_K.size(); ++i) put(out, std::uint32_t(i < m.segments.size() ? m.segments[i] : 0));
    for (const auto& t : m.triangles) out.append(reinterpret_cast<const char*>(t.data()), 12);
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
    if (at + 64 + std::size_t(n) * 20 + std::size_t(t) * 12 > in.size()) throw std::invalid_argument("mesh buffer truncated");
    Eigen::Matrix4f T;
    std::memcpy(T.data(), in.data() + at, 64);
    at += 64;
    sm.T_WK = Transform(T.cast<double>());
    sm.mesh.vertices_K.resize(n), sm.mesh.colours.resize(n), sm.mesh.segments.resize(n), sm.mesh.triangles.resize(t);
    for (auto& p : sm.mesh.vertices_K) std::memcpy(p.data(), in.data() + at, 12), at += 12;
    for (auto& c : sm.mesh.colours) std::memcpy(c.data(), in.data() + at, 3), at += 4;
    for (auto& s : sm.mesh.segments) s = get<std::uint32_t>(in, at);
    for (auto& tri : sm.mesh.triangles) {
      std::memcpy(tri.data(), in.data() + at, 12), at += 12;
      if ((tri.array() < 0).any() || (tri.array() >= int(n)).any()) throw std::invalid_argument("mesh buffer: triangle index out of range");
    }
    out.push_back(std::move(sm));
  }
  if (at != in.size()) throw std::invalid_argument("mesh buffer: trailing bytes");
  return out;
}

}  // namespace fa::serve
