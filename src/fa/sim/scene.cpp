#include "fa/sim/scene.hpp"

#include <algorithm>
#include <cmath>

namespace fa::sim {

std::uint16_t Scene::classId(const std::string& name) {
  for (std::size_t i = 0; i < class_names.size(); ++i)
    if (class_names[i] == name) return static_cast<std::uint16_t>(i);
  class_names.push_back(name);
  return static_cast<std::uint16_t>(class_names.size() - 1);
}

std::uint16_t Scene::partId(const std::string& cls, const std::string& part) {
  for (std::size_t i = 1; i < parts.size(); ++i)
    if (parts[i].class_name == cls && parts[i].name == part) return static_cast<std::uint16_t>(i);
  parts.push_back(PartInfo{static_cast<std::uint16_t>(parts.size()), cls, part});
  return parts.back().id;
}

std::uint32_t MeshBuilder::addVertex(const Vec3& p_W) {
  scene_.vertices_W.push_back(p_W.cast<float>());
  scene_.instances[instance_].box.extend(p_W);
  return static_cast<std::uint32_t>(scene_.vertices_W.size() - 1);
}

void MeshBuilder::triangle(std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint16_t part,
                           std::uint16_t material) {
  scene_.triangles.emplace_back(int(a), int(b), int(c));
  scene_.tri_instance.push_back(instance_);
  scene_.tri_part.push_back(part);
  scene_.tri_material.push_back(material);
  auto& ids = scene_.instances[instance_].part_ids;
  if (part != 0 && std::find(ids.begin(), ids.end(), part) == ids.end()) ids.push_back(part);
}

void MeshBuilder::quad(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d, std::uint16_t part,
                       std::uint16_t material) {
  const auto ia = addVertex(a), ib = addVertex(b), ic = addVertex(c), id = addVertex(d);
  triangle(ia, ib, ic, part, material);
  triangle(ia, ic, id, part, material);
}

void MeshBuilder::box(const Transform& T_WL, const Vec3& h, std::uint16_t part, std::uint16_t material) {
  // Corner k has local coordinates (+-h.x, +-h.y, +-h.z) by the bits of k.
  std::uint32_t v[8];
  for (int k = 0; k < 8; ++k)
    v[k] = addVertex(T_WL * Vec3((k & 1) ? h.x() : -h.x(), (k & 2) ? h.y() : -h.y(), (k & 4) ? h.z() : -h.z()));
  static const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : faces) {
    triangle(v[f[0]], v[f[1]], v[f[2]], part, material);
    triangle(v[f[0]], v[f[2]], v[f[3]], part, material);
  }
}

void MeshBuilder::cylinder(const Transform& T_WL, double r, double height, int sides, std::uint16_t part,
                           std::uint16_t material) {
  std::vector<std::uint32_t> bottom(sides), top(sides);
  for (int i = 0; i < sides; ++i) {
    const double a = 2 * M_PI * i / sides;
    bottom[i] = addVertex(T_WL * Vec3(r * std::cos(a), r * std::sin(a), 0));
    top[i] = addVertex(T_WL * Vec3(r * std::cos(a), r * std::sin(a), height));
  }
  const auto cb = addVertex(T_WL * Vec3(0, 0, 0)), ct = addVertex(T_WL * Vec3(0, 0, height));
  for (int i = 0; i < sides; ++i) {
    const int j = (i + 1) % sides;
    triangle(bottom[i], bottom[j], top[j], part, material);
    triangle(bottom[i], top[j], top[i], part, material);
    triangle(cb, bottom[j], bottom[i], part, material);
    triangle(ct, top[i], top[j], part, material);
  }
}

void MeshBuilder::sphere(const Transform& T_WL, double r, int rings, int sectors, std::uint16_t part,
                         std::uint16_t material) {
  std::vector<std::uint32_t> idx;
  for (int i = 0; i <= rings; ++i) {
    const double phi = M_PI * i / rings;
    for (int j = 0; j < sectors; ++j) {
      const double th = 2 * M_PI * j / sectors;
      idx.push_back(addVertex(T_WL * Vec3(r * std::sin(phi) * std::cos(th), r * std::sin(phi) * std::sin(th),
                                          r * std::cos(phi))));
    }
  }
  for (int i = 0; i < rings; ++i)
    for (int j = 0; j < sectors; ++j) {
      const int jn = (j + 1) % sectors;
      const auto a = idx[i * sectors + j], b = idx[i * sectors + jn], c = idx[(i + 1) * sectors + jn],
                 d = idx[(i + 1) * sectors + j];
      triangle(a, d, c, part, material);
      triangle(a, c, b, part, material);
    }
}

}  // namespace fa::sim
