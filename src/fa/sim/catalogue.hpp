#pragma once
// The parametric catalogue of furniture and items the simulator furnishes rooms with.
//
// Every object is built from named parts ("chair": seat, backrest, legs) in a local frame L:
// origin at the centre of the footprint on the surface it stands on (floor, table top, or
// the wall point below a wall-mounted item), x along its width, +y towards its front (away
// from the wall it backs onto), z up. Sizes are sampled per instance from a range.
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "fa/sim/scene.hpp"

namespace fa::sim {

using Rng = std::mt19937_64;

enum class Mount {
  Floor,      ///< stands on the floor, back against a wall
  FloorFree,  ///< stands on the floor away from the walls (tables, rugs)
  Wall,       ///< hangs on a wall, bottom at mount_height
  Surface,    ///< stands on top of another object (a desk, a counter)
};

class ObjectBuilder;

struct CatalogueEntry {
  std::string name;       ///< class name, as queried ("fire extinguisher")
  Mount mount = Mount::Floor;
  Vec3 min_size, max_size;  ///< width (x), depth (y), height (z) ranges in metres
  double mount_height = 0;  ///< m, bottom height of wall items
  bool has_surface = false; ///< other objects may stand on it
  std::function<void(ObjectBuilder&, const Vec3& size)> build;
};

/// All entries; at least 30 object classes (structure classes wall/floor/... are separate).
const std::vector<CatalogueEntry>& catalogue();
const CatalogueEntry& catalogueEntry(const std::string& name);

/// Adds parts of one instance, in its local frame, to the scene.
class ObjectBuilder {
 public:
  ObjectBuilder(Scene& scene, std::uint32_t instance, const Transform& T_WL, const std::string& cls, Rng& rng);
  /// A new material for this instance (colour jittered by `jitter`).
  std::uint16_t material(Pattern p, const Eigen::Vector3f& base, const Eigen::Vector3f& accent, float scale = 1,
                         float jitter = 0.08f);
  /// Box with its centre at centre_L and full size `size`.
  void box(const std::string& part, const Vec3& centre_L, const Vec3& size, std::uint16_t mat);
  /// Vertical cylinder with base centre at base_L.
  void cylinder(const std::string& part, const Vec3& base_L, double r, double h, std::uint16_t mat, int sides = 14);
  /// Cylinder along local direction `axis` (unit), base at base_L.
  void cylinderAlong(const std::string& part, const Vec3& base_L, const Vec3& axis, double r, double h,
                     std::uint16_t mat, int sides = 10);
  void sphere(const std::string& part, const Vec3& centre_L, double r, std::uint16_t mat);
  double uniform(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng_); }
  Rng& rng() { return rng_; }

 private:
  Scene& scene_;
  MeshBuilder mesh_;
  Transform T_WL_;
  std::string cls_;
  Rng& rng_;
};

}  // namespace fa::sim
