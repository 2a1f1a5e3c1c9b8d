#pragma once
// The synthetic world as a labelled triangle mesh, with its ground-truth tables.
//
// Frames: W is the building frame, z up, floor at z = 0, metres. Every triangle carries the
// instance it belongs to and the part of that instance; class and room follow from the
// instance. Id 0 means "none" in every table (instance 0, class 0 "unlabelled", ...).
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "fa/core/transform.hpp"

namespace fa::sim {

/// Procedural surface appearance (see texture.hpp for the patterns).
enum class Pattern : std::uint8_t { Paint, Wood, Tiles, Fabric, Carpet, Metal, Screen, Glass, Stone, Sign, Poster };

struct Material {
  Eigen::Vector3f base{0.8f, 0.8f, 0.8f};  ///< linear RGB in [0, 1]
  Eigen::Vector3f accent{0.2f, 0.2f, 0.2f};///< second colour of the pattern
  Pattern pattern = Pattern::Paint;
  float scale = 1.0f;  ///< pattern frequency multiplier (1 = about 10 cm features)
  std::uint32_t seed = 0;  ///< per-instance pattern offset
};

struct RoomInfo {
  std::uint16_t id = 0;
  std::string type;  ///< office, kitchen, bathroom, bedroom, corridor, living room
  std::string name;  ///< "office 1", ...
  Eigen::AlignedBox3d box;  ///< interior volume
};

struct PartInfo {
  std::uint16_t id = 0;
  std::string class_name;
  std::string name;  ///< "seat", "backrest", ...
};

struct InstanceInfo {
  std::uint32_t id = 0;
  std::uint16_t class_id = 0;
  std::uint16_t room_id = 0;
  std::vector<std::uint16_t> part_ids;
  Eigen::AlignedBox3d box;  ///< axis-aligned bounds in W
};

struct Scene {
  std::vector<std::string> class_names{"unlabelled"};  ///< index = class id
  std::vector<PartInfo> parts{PartInfo{}};             ///< index = part id
  std::vector<RoomInfo> rooms{RoomInfo{}};             ///< index = room id
  std::vector<InstanceInfo> instances{InstanceInfo{}}; ///< index = instance id
  std::vector<Material> materials;

  std::vector<Eigen::Vector3f> vertices_W;
  std::vector<Eigen::Vector3i> triangles;
  std::vector<std::uint32_t> tri_instance;  ///< per triangle
  std::vector<std::uint16_t> tri_part;      ///< per triangle
  std::vector<std::uint16_t> tri_material;  ///< per triangle

  /// Closed camera path (waypoints, z = 0) the world was furnished around.
  std::vector<Eigen::Vector2d> path_xy;
  std::string name;

  std::uint16_t classId(const std::string& name);      ///< finds or adds
  std::uint16_t partId(const std::string& cls, const std::string& part);  ///< finds or adds
  std::uint16_t classOf(std::uint32_t instance) const { return instances[instance].class_id; }
  std::size_t triangleCount() const { return triangles.size(); }
};

/// Appends geometry to a scene for one instance, updating its bounding box.
class MeshBuilder {
 public:
  MeshBuilder(Scene& scene, std::uint32_t instance) : scene_(scene), instance_(instance) {}
  /// Axis-aligned (in the local frame) box of half extents `half`, placed by T_WL.
  void box(const Transform& T_WL, const Vec3& half, std::uint16_t part, std::uint16_t material);
  /// Cylinder along local z from z = 0 to z = height, radius r, n sides, with caps.
  void cylinder(const Transform& T_WL, double r, double height, int sides, std::uint16_t part, std::uint16_t material);
  /// Low-poly sphere of radius r centred at the local origin.
  void sphere(const Transform& T_WL, double r, int rings, int sectors, std::uint16_t part, std::uint16_t material);
  /// One quad (two triangles) with corners in W, counter-clockwise seen from the front.
  void quad(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d, std::uint16_t part, std::uint16_t material);

 private:
  std::uint32_t addVertex(const Vec3& p_W);
  void triangle(std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint16_t part, std::uint16_t material);
  Scene& scene_;
  std::uint32_t instance_;
};

}  // namespace fa::sim
