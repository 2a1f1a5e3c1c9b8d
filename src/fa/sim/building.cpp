#include "fa/sim/building.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "fa/sim/catalogue.hpp"

namespace fa::sim {
namespace {

using V2 = Eigen::Vector2d;
using Box2 = Eigen::AlignedBox2d;
using Box3 = Eigen::AlignedBox3d;

constexpr double kWall = 0.10;        // m, wall thickness
constexpr double kDoorWidth = 0.9;    // m
constexpr double kDoorHeight = 2.1;   // m
constexpr double kLaneOffset = 0.25;  // m, corridor lanes either side of its centre line
constexpr double kRoomLoopDepth = 1.3;      // m, centre of the in-room loop from the door wall
constexpr double kRoomLoopHalfWidth = 0.45; // m
constexpr double kRoomLoopHalfDepth = 0.35; // m

struct Opening { double s0, s1, z0, z1; };

// One side of a room interior: from a to b (floor level), inward normal n.
struct Side {
  V2 a, b, n;
  bool exterior = false;
  std::vector<Opening> openings;
  double length() const { return (b - a).norm(); }
  V2 dir() const { return (b - a).normalized(); }
};

struct Room {
  RoomInfo info;
  Box2 interior;
  std::vector<Side> sides;  // south, east, north, west
  V2 door{0, 0};            // door centre on the wall line
  V2 entry{0, 0};           // inside the room, in front of the door
  bool north = false;
};

Transform poseOf(const V2& xy, double z, double yaw) {
  Transform T = Transform::Identity();
  T.translation() = Vec3(xy.x(), xy.y(), z);
  T.linear() = Eigen::AngleAxisd(yaw, Vec3::UnitZ()).toRotationMatrix();
  return T;
}

double yawOfNormal(const V2& n) { return std::atan2(n.y(), n.x()) - M_PI / 2; }  // local +y along n

class Generator {
 public:
  Generator(const SimConfig& cfg) : cfg_(cfg), rng_(cfg.seed == 0 ? 0x5eed0f1ceULL : cfg.seed) {}

  Scene run() {
    scene_.name = cfg_.seed == 0 ? "demo office floor" : "building " + std::to_string(cfg_.seed);
    for (const char* c : {"wall", "floor", "ceiling", "window", "door"}) scene_.classId(c);
    for (const auto& e : catalogue()) scene_.classId(e.name);
    layout();
    buildPath();
    for (auto& r : rooms_) buildShell(r);
    for (auto& r : rooms_) furnish(r);
    scene_.path_xy = path_;
    return std::move(scene_);
  }

 private:
  double uni(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng_); }
  int uniInt(int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng_); }
  bool chance(double p) { return uni(0, 1) < p; }

  std::uint32_t newInstance(const std::string& cls, std::uint16_t room) {
    InstanceInfo inst;
    inst.id = static_cast<std::uint32_t>(scene_.instances.size());
    inst.class_id = scene_.classId(cls);
    inst.room_id = room;
    scene_.instances.push_back(inst);
    return inst.id;
  }

  // ---- floor plan -------------------------------------------------------------------
  void layout() {
    std::vector<std::string> types;
    if (cfg_.seed == 0 && cfg_.rooms == 0) {
      types = {"office", "kitchen", "office", "bathroom", "office"};
    } else {
      const int n = cfg_.rooms > 0 ? cfg_.rooms : uniInt(3, 6);
      const char* pool[] = {"office", "kitchen", "bathroom", "bedroom", "living room"};
      for (int i = 0; i < n; ++i) types.push_back(i < 5 && cfg_.seed == 0 ? pool[i] : pool[uniInt(0, 4)]);
    }
    height_ = uni(2.6, 2.9);
    corridor_w_ = uni(2.2, 2.6);
    const double depth_n = uni(3.6, 4.6), depth_s = uni(3.4, 4.4);
    const std::size_t n_north = (types.size() + 1) / 2;
    std::vector<double> widths;
    for (std::size_t i = 0; i < types.size(); ++i) widths.push_back(uni(3.2, 4.6));
    double len_n = 0, len_s = 0;
    for (std::size_t i = 0; i < types.size(); ++i) (i < n_north ? len_n : len_s) += widths[i];
    length_ = std::max(len_n, len_s) + 1.0;

    // Corridor (room 1): wall lines y = 0 and y = corridor_w, x = 0 and x = length.
    Room corridor;
    corridor.info = {1, "corridor", "corridor", {}};
    corridor.interior = Box2(V2(kWall / 2, kWall / 2), V2(length_ - kWall / 2, corridor_w_ - kWall / 2));
    rooms_.push_back(corridor);

    int counters[6] = {};
    double x_n = 0, x_s = 0;
    for (std::size_t i = 0; i < types.size(); ++i) {
      const bool north = i < n_north;
      double& x = north ? x_n : x_s;
      double w = widths[i];
      const bool last = north ? (i + 1 == n_north) : (i + 1 == types.size());
      if (last) w = length_ - x;  // the last room of a side fills it
      Room r;
      r.north = north;
      r.info.id = static_cast<std::uint16_t>(rooms_.size() + 1);
      r.info.type = types[i];
      const int t = int(std::find_if(std::begin(kRoomTypes), std::end(kRoomTypes),
                                     [&](const char* s) { return types[i] == s; }) - std::begin(kRoomTypes));
      r.info.name = types[i] + " " + std::to_string(++counters[t]);
      const double y0 = north ? corridor_w_ : -depth_s, y1 = north ? corridor_w_ + depth_n : 0.0;
      r.interior = Box2(V2(x + kWall / 2, y0 + kWall / 2), V2(x + w - kWall / 2, y1 - kWall / 2));
      const double xd = uni(x + 0.9, x + std::min(w - 0.9, 2.0));
      r.door = V2(xd, north ? corridor_w_ : 0.0);
      r.entry = V2(xd, north ? r.interior.min().y() + 0.5 : r.interior.max().y() - 0.5);
      rooms_.push_back(r);
      x += w;
    }
    for (auto& r : rooms_) {
      const Box2& b = r.interior;
      r.info.box = Box3(Vec3(b.min().x(), b.min().y(), 0), Vec3(b.max().x(), b.max().y(), height_));
      const V2 c00 = b.min(), c11 = b.max(), c10(c11.x(), c00.y()), c01(c00.x(), c11.y());
      r.sides = {Side{c00, c10, V2(0, 1)}, Side{c10, c11, V2(-1, 0)}, Side{c11, c01, V2(0, -1)}, Side{c01, c00, V2(1, 0)}};
      if (r.info.type == "corridor") {
        r.sides[1].exterior = r.sides[3].exterior = true;
      } else {
        r.sides[r.north ? 2 : 0].exterior = true;
        if (r.interior.min().x() < 0.1) r.sides[3].exterior = true;
        if (r.interior.max().x() > length_ - 0.1) r.sides[1].exterior = true;
      }
    }
    // Door openings, cut into the room side and the corridor side.
    for (std::size_t i = 1; i < rooms_.size(); ++i) {
      Room& r = rooms_[i];
      cutDoor(r.sides[r.north ? 0 : 2], r.door.x());
      cutDoor(rooms_[0].sides[r.north ? 2 : 0], r.door.x());
    }
    for (auto& r : rooms_) scene_.rooms.push_back(r.info);
  }

  void cutDoor(Side& s, double xd) {
    const double sc = std::abs(xd - s.a.x());
    s.openings.push_back({sc - kDoorWidth / 2, sc + kDoorWidth / 2, 0.0, kDoorHeight});
  }

  // ---- camera path ------------------------------------------------------------------
  // A small loop just inside the door: the camera looks round the room from there (the
  // yaw sweep does the rest), leaving the far part of the room free for furniture.
  void roomLoop(const Room& r, bool ccw) {
    const double into = r.north ? 1.0 : -1.0;  // +y into north rooms, -y into south rooms
    const double wall_y = r.north ? r.interior.min().y() : r.interior.max().y();
    const double depth = std::min(kRoomLoopDepth, r.interior.sizes().y() / 2);
    const double hx = kRoomLoopHalfWidth, hy = kRoomLoopHalfDepth;
    const V2 c(std::clamp(r.entry.x(), r.interior.min().x() + 1.0, r.interior.max().x() - 1.0), wall_y + into * depth);
    const V2 near_e(c.x() + hx, c.y() - into * hy), far_e(c.x() + hx, c.y() + into * hy),
        far_w(c.x() - hx, c.y() + into * hy), near_w(c.x() - hx, c.y() - into * hy);
    path_.push_back(r.entry);
    if (ccw == r.north) path_.insert(path_.end(), {near_e, far_e, far_w, near_w});
    else path_.insert(path_.end(), {near_w, far_w, far_e, near_e});
    path_.push_back(r.entry);
  }

  void buildPath() {
    const double yc = corridor_w_ / 2, ys = yc - kLaneOffset, yn = yc + kLaneOffset;
    std::vector<const Room*> south, north;
    for (std::size_t i = 1; i < rooms_.size(); ++i) (rooms_[i].north ? north : south).push_back(&rooms_[i]);
    std::sort(south.begin(), south.end(), [](auto a, auto b) { return a->door.x() < b->door.x(); });
    std::sort(north.begin(), north.end(), [](auto a, auto b) { return a->door.x() > b->door.x(); });
    const double x_start = 1.2, x_end = length_ - 1.2;
    path_.push_back(V2(x_start, ys));
    for (const Room* r : south) {
      path_.push_back(V2(r->door.x(), ys));
      path_.push_back(r->door);
      roomLoop(*r, true);
      path_.push_back(r->door);
      path_.push_back(V2(r->door.x(), ys));
    }
    path_.push_back(V2(x_end, ys));
    path_.push_back(V2(x_end + 0.35, yc));
    path_.push_back(V2(x_end, yn));
    for (const Room* r : north) {
      path_.push_back(V2(r->door.x(), yn));
      path_.push_back(r->door);
      roomLoop(*r, true);
      path_.push_back(r->door);
      path_.push_back(V2(r->door.x(), yn));
    }
    path_.push_back(V2(x_start, yn));
    path_.push_back(V2(x_start - 0.35, yc));
  }

  // ---- walls, floor, ceiling, windows, door frames ------------------------------------
  std::uint16_t mat(Pattern p, Eigen::Vector3f base, Eigen::Vector3f accent, float scale) {
    Material m;
    m.pattern = p;
    m.base = base;
    m.accent = accent;
    m.scale = scale;
    m.seed = static_cast<std::uint32_t>(rng_());
    scene_.materials.push_back(m);
    return static_cast<std::uint16_t>(scene_.materials.size() - 1);
  }

  void buildShell(Room& r) {
    const auto& type = r.info.type;
    const std::uint16_t rid = r.info.id;
    const Eigen::Vector3f paints[] = {{0.85f, 0.83f, 0.78f}, {0.75f, 0.82f, 0.86f}, {0.88f, 0.8f, 0.7f},
                                      {0.78f, 0.85f, 0.75f}, {0.9f, 0.9f, 0.9f}};
    const auto wall_mat = mat(Pattern::Paint, paints[uniInt(0, 4)], {0.55f, 0.5f, 0.45f}, 1.0f);
    // Walls: one instance per side, quads around the openings.
    for (auto& s : r.sides) {
      const auto id = newInstance("wall", rid);
      MeshBuilder mb(scene_, id);
      const auto wall_part = scene_.partId("wall", "surface");
      std::vector<double> cuts{0.0, s.length()};
      for (const auto& o : s.openings) cuts.insert(cuts.end(), {o.s0, o.s1});
      std::sort(cuts.begin(), cuts.end());
      for (std::size_t k = 0; k + 1 < cuts.size(); ++k) {
        const double s0 = cuts[k], s1 = cuts[k + 1];
        if (s1 - s0 < 1e-6) continue;
        double z_lo = 0, z_hi = height_;
        bool open = false;
        for (const auto& o : s.openings)
          if (s0 >= o.s0 - 1e-9 && s1 <= o.s1 + 1e-9) { open = true; z_lo = o.z0; z_hi = o.z1; }
        auto q = [&](double za, double zb) {
          const V2 p0 = s.a + s.dir() * s0, p1 = s.a + s.dir() * s1;
          mb.quad(Vec3(p0.x(), p0.y(), za), Vec3(p1.x(), p1.y(), za), Vec3(p1.x(), p1.y(), zb), Vec3(p0.x(), p0.y(), zb),
                  wall_part, wall_mat);
        };
        if (!open) q(0, height_);
        else {
          if (z_lo > 0) q(0, z_lo);
          if (z_hi < height_) q(z_hi, height_);
        }
      }
      if (s.exterior && type != "bathroom") addWindows(r, s);
    }
    // Floor and ceiling.
    const Box2& b = r.interior;
    Material floor_m;
    if (type == "kitchen" || type == "bathroom") floor_m = {{0.8f, 0.8f, 0.78f}, {0.35f, 0.35f, 0.38f}, Pattern::Tiles, type == "bathroom" ? 3.f : 1.5f};
    else if (type == "office") floor_m = {{0.35f, 0.38f, 0.42f}, {0.2f, 0.2f, 0.25f}, Pattern::Carpet, 1.0f};
    else if (type == "corridor") floor_m = {{0.6f, 0.58f, 0.55f}, {0.3f, 0.3f, 0.3f}, Pattern::Stone, 1.0f};
    else floor_m = {{0.6f, 0.42f, 0.25f}, {0.35f, 0.22f, 0.12f}, Pattern::Wood, 0.5f};
    floor_m.seed = static_cast<std::uint32_t>(rng_());
    scene_.materials.push_back(floor_m);
    const auto floor_mat = static_cast<std::uint16_t>(scene_.materials.size() - 1);
    const auto ceil_mat = mat(Pattern::Paint, {0.92f, 0.92f, 0.9f}, {0.7f, 0.7f, 0.7f}, 0.5f);
    {
      MeshBuilder mb(scene_, newInstance("floor", rid));
      mb.quad(Vec3(b.min().x(), b.min().y(), 0), Vec3(b.max().x(), b.min().y(), 0), Vec3(b.max().x(), b.max().y(), 0),
              Vec3(b.min().x(), b.max().y(), 0), scene_.partId("floor", "surface"), floor_mat);
    }
    {
      MeshBuilder mb(scene_, newInstance("ceiling", rid));
      mb.quad(Vec3(b.min().x(), b.min().y(), height_), Vec3(b.min().x(), b.max().y(), height_),
              Vec3(b.max().x(), b.max().y(), height_), Vec3(b.max().x(), b.min().y(), height_),
              scene_.partId("ceiling", "surface"), ceil_mat);
    }
    if (type != "corridor") buildDoorFrame(r);
  }

  void addWindows(Room& r, Side& s) {
    const int n = s.length() > 3.5 ? uniInt(1, 2) : 1;
    for (int k = 0; k < n; ++k) {
      const double w = uni(0.9, 1.3), h = uni(1.0, 1.3), z0 = 0.9;
      const double sc = s.length() * (k + 1) / (n + 1);
      const V2 c = s.a + s.dir() * sc;
      const auto id = newInstance("window", r.info.id);
      Rng local(rng_());
      ObjectBuilder ob(scene_, id, poseOf(c, z0, yawOfNormal(s.n)), "window", local);
      const auto frame = ob.material(Pattern::Metal, {0.9f, 0.9f, 0.9f}, {0.6f, 0.6f, 0.6f}, 2, 0.02f);
      const auto glass = ob.material(Pattern::Glass, {0.55f, 0.7f, 0.85f}, {0.9f, 0.95f, 1.0f}, 0.5f, 0.03f);
      ob.box("glass", Vec3(0, 0.015, h / 2), Vec3(w - 0.08, 0.01, h - 0.08), glass);
      ob.box("frame", Vec3(0, 0.02, 0.02), Vec3(w, 0.04, 0.04), frame);
      ob.box("frame", Vec3(0, 0.02, h - 0.02), Vec3(w, 0.04, 0.04), frame);
      ob.box("frame", Vec3(-w / 2 + 0.02, 0.02, h / 2), Vec3(0.04, 0.04, h), frame);
      ob.box("frame", Vec3(w / 2 - 0.02, 0.02, h / 2), Vec3(0.04, 0.04, h), frame);
      ob.box("sill", Vec3(0, 0.06, -0.02), Vec3(w + 0.1, 0.12, 0.03), frame);
      placed_.push_back({scene_.instances[id].box, false});
    }
  }

  void buildDoorFrame(const Room& r) {
    const auto id = newInstance("door", r.info.id);
    Rng local(rng_());
    // Local frame: origin at the door centre on the wall line, +y into the room.
    ObjectBuilder ob(scene_, id, poseOf(r.door, 0, r.north ? 0.0 : M_PI), "door", local);
    const auto wood = ob.material(Pattern::Wood, {0.9f, 0.88f, 0.84f}, {0.6f, 0.55f, 0.5f}, 2, 0.03f);
    const double depth = kWall + 0.04, t = 0.06;
    for (int sx : {-1, 1})
      ob.box("frame", Vec3(sx * (kDoorWidth / 2 - t / 2), 0, kDoorHeight / 2), Vec3(t, depth, kDoorHeight), wood);
    ob.box("frame", Vec3(0, 0, kDoorHeight - t / 2), Vec3(kDoorWidth, depth, t), wood);
    ob.box("threshold", Vec3(0, 0, 0.002), Vec3(kDoorWidth - 2 * t, kWall, 0.004), wood);
    placed_.push_back({scene_.instances[id].box, false});
  }

  // ---- furniture ----------------------------------------------------------------------
  struct Placed { Box3 box; bool rug; };

  bool clearOfPath(const Box3& b, const CatalogueEntry& e) const {
    if (e.max_size.z() < 0.05) return true;  // rugs lie flat
    if (b.min().z() > cfg_.camera_height + 0.4) return true;  // above the camera
    const double margin = cfg_.clearance + 0.05;
    // Distance from the footprint rectangle to the path: sample the rectangle's boundary and the path.
    for (std::size_t i = 0; i < path_.size(); ++i) {
      const V2 a = path_[i], c = path_[(i + 1) % path_.size()];
      const int steps = std::max(1, int((c - a).norm() / 0.05));
      for (int k = 0; k <= steps; ++k) {
        const V2 p = a + (c - a) * (double(k) / steps);
        const V2 q = p.cwiseMax(b.min().head<2>()).cwiseMin(b.max().head<2>());
        if ((p - q).norm() < margin) return false;
      }
    }
    return true;
  }

  bool free(const Box3& b, bool rug) const {
    Box3 grown(b.min() - Vec3::Constant(0.03), b.max() + Vec3::Constant(0.03));
    for (const auto& p : placed_)
      if (p.rug == rug && grown.intersects(p.box)) return false;
    return true;
  }

  // Footprint box of an object of size s placed at xy, base z, yaw multiple of 90 degrees.
  static Box3 boxOf(const V2& xy, double z, double yaw, const Vec3& s) {
    const bool swap = std::abs(std::sin(yaw)) > 0.5;
    const double hx = (swap ? s.y() : s.x()) / 2, hy = (swap ? s.x() : s.y()) / 2;
    return Box3(Vec3(xy.x() - hx, xy.y() - hy, z), Vec3(xy.x() + hx, xy.y() + hy, z + s.z()));
  }

  Vec3 sampleSize(const CatalogueEntry& e) {
    return Vec3(uni(e.min_size.x(), e.max_size.x() + 1e-9), uni(e.min_size.y(), e.max_size.y() + 1e-9),
                uni(e.min_size.z(), e.max_size.z() + 1e-9));
  }

  struct Pose { V2 xy; double z, yaw; Vec3 size; };

  std::uint32_t build(const Room& r, const CatalogueEntry& e, const Pose& p) {
    const auto id = newInstance(e.name, r.info.id);
    Rng local(rng_());
    ObjectBuilder ob(scene_, id, poseOf(p.xy, p.z, p.yaw), e.name, local);
    e.build(ob, p.size);
    placed_.push_back({boxOf(p.xy, p.z, p.yaw, p.size), e.max_size.z() < 0.05});
    return id;
  }

  // Tries to place one object of class `cls` in room r; returns its pose when it fits.
  std::optional<Pose> place(const Room& r, const std::string& cls, int side_hint = -1) {
    const auto& e = catalogueEntry(cls);
    for (int attempt = 0; attempt < 60; ++attempt) {
      Pose p;
      p.size = sampleSize(e);
      if (e.mount == Mount::FloorFree) {
        const Box2& b = r.interior;
        p.yaw = M_PI / 2 * uniInt(0, 3);
        const double m = 0.1 + std::max(p.size.x(), p.size.y()) / 2;
        if (b.sizes().x() < 2 * m || b.sizes().y() < 2 * m) return std::nullopt;
        p.xy = V2(uni(b.min().x() + m, b.max().x() - m), uni(b.min().y() + m, b.max().y() - m));
        p.z = 0;
      } else {
        const int si = side_hint >= 0 ? side_hint : uniInt(0, 3);
        const Side& s = r.sides[si];
        const double half = p.size.x() / 2;
        if (s.length() < 2 * half + 0.1) continue;
        const double sc = uni(half + 0.05, s.length() - half - 0.05);
        bool blocked = false;
        for (const auto& o : s.openings)
          if (sc + half > o.s0 - 0.6 && sc - half < o.s1 + 0.6) blocked = true;  // keep doorways clear
        if (blocked) continue;
        const double off = e.mount == Mount::Wall ? 0.0 : 0.02;
        p.xy = s.a + s.dir() * sc + s.n * (off + p.size.y() / 2);
        p.yaw = yawOfNormal(s.n);
        p.z = e.mount == Mount::Wall ? e.mount_height : 0.0;
        if (p.z + p.size.z() > height_ - 0.05) p.z = height_ - 0.05 - p.size.z();
      }
      const Box3 box = boxOf(p.xy, p.z, p.yaw, p.size);
      const Box2 inner(r.interior.min() - V2::Constant(1e-6), r.interior.max() + V2::Constant(1e-6));
      if (!inner.contains(Box2(box.min().head<2>(), box.max().head<2>()))) continue;
      if (!free(box, e.max_size.z() < 0.05) || !clearOfPath(box, e)) continue;
      return p;
    }
    return std::nullopt;
  }

  bool add(const Room& r, const std::string& cls, int side_hint = -1) {
    auto p = place(r, cls, side_hint);
    if (!p) return false;
    build(r, catalogueEntry(cls), *p);
    return true;
  }

  // Puts a small object on top of host (placed at pose hp), centred with an offset along local x.
  void onTop(const Room& r, const std::string& cls, const Pose& hp, double x_off, double y_off, double yaw_off = 0) {
    const auto& e = catalogueEntry(cls);
    Pose p;
    p.size = sampleSize(e);
    const Eigen::Rotation2Dd R(hp.yaw);
    p.xy = hp.xy + R * V2(x_off, y_off);
    p.z = hp.z + hp.size.z();
    p.yaw = hp.yaw + yaw_off;
    const auto id = newInstance(e.name, r.info.id);
    Rng local(rng_());
    ObjectBuilder ob(scene_, id, poseOf(p.xy, p.z, p.yaw), e.name, local);
    e.build(ob, p.size);
  }

  void deskGroup(const Room& r) {
    auto p = place(r, "desk");
    if (!p) return;
    build(r, catalogueEntry("desk"), *p);
    if (chance(0.75)) {
      onTop(r, "monitor", *p, -0.1, -p->size.y() / 2 + 0.15);
      onTop(r, "keyboard", *p, -0.1, 0.1);
    } else {
      onTop(r, "laptop", *p, -0.1, 0.0);
    }
    // Office chair in front of the desk, facing it.
    const auto& ce = catalogueEntry("office chair");
    Pose c;
    c.size = sampleSize(ce);
    c.xy = p->xy + Eigen::Rotation2Dd(p->yaw) * V2(-0.1, p->size.y() / 2 + c.size.y() / 2 + 0.05);
    c.z = 0;
    c.yaw = p->yaw + M_PI;
    const Box3 cb = boxOf(c.xy, 0, c.yaw, c.size);
    if (free(cb, false) && clearOfPath(cb, ce)) build(r, ce, c);
  }

  void tableGroup(const Room& r, int chairs) {
    auto p = place(r, "table");
    if (!p) return;
    build(r, catalogueEntry("table"), *p);
    const auto& ce = catalogueEntry("chair");
    const Eigen::Rotation2Dd R(p->yaw);
    const double gap = 0.5 * ce.max_size.y() + 0.05;  // chair centre beyond the table edge
    const V2 offsets[4] = {V2(-p->size.x() / 4, p->size.y() / 2 + gap), V2(p->size.x() / 4, -p->size.y() / 2 - gap),
                           V2(p->size.x() / 4, p->size.y() / 2 + gap), V2(-p->size.x() / 4, -p->size.y() / 2 - gap)};
    for (int k = 0; k < chairs && k < 4; ++k) {
      Pose c;
      c.size = sampleSize(ce);
      const V2 o = offsets[k];
      c.xy = p->xy + R * o;
      c.z = 0;
      c.yaw = p->yaw + (o.y() > 0 ? M_PI : 0.0);  // backrest away from the table
      const Box3 cb = boxOf(c.xy, 0, c.yaw, c.size);
      if (free(cb, false) && clearOfPath(cb, ce) &&
          Box2(r.interior).contains(Box2(cb.min().head<2>(), cb.max().head<2>())))
        build(r, ce, c);
    }
  }

  void furnish(const Room& r) {
    const auto& t = r.info.type;
    if (t == "corridor") {
      add(r, "exit sign", 3);
      add(r, "exit sign", 1);
      add(r, "fire extinguisher");
      add(r, "defibrillator");
      add(r, "first-aid kit");
      add(r, "fire alarm");
      if (chance(0.6)) add(r, "fire extinguisher");
      if (chance(0.5)) add(r, "bench");
      add(r, "plant");
      for (int i = 0, n = uniInt(1, 3); i < n; ++i) add(r, "picture");
      add(r, "smoke detector");
      add(r, "trash can");
      add(r, "radiator");
    } else if (t == "office") {
      for (int i = 0, n = uniInt(1, 2); i < n; ++i) deskGroup(r);
      add(r, "shelf");
      add(r, "cabinet");
      add(r, "plant");
      add(r, "whiteboard");
      add(r, "trash can");
      add(r, "picture");
      add(r, "clock");
      if (chance(0.4)) add(r, "lamp");
      add(r, "radiator");
      add(r, "smoke detector");
      if (chance(0.5)) add(r, "fire alarm");
    } else if (t == "kitchen") {
      for (int i = 0, n = uniInt(1, 2); i < n; ++i) {
        auto p = place(r, "kitchen counter");
        if (!p) continue;
        build(r, catalogueEntry("kitchen counter"), *p);
        if (i == 0) onTop(r, "microwave", *p, p->size.x() / 2 - 0.35, -0.05);
      }
      add(r, "fridge");
      add(r, "oven");
      add(r, "sink");
      tableGroup(r, uniInt(2, 4));
      add(r, "trash can");
      add(r, "fire extinguisher");
      add(r, "clock");
      add(r, "picture");
      add(r, "smoke detector");
      if (chance(0.5)) add(r, "plant");
    } else if (t == "bathroom") {
      add(r, "bathtub");
      add(r, "toilet");
      add(r, "sink");
      add(r, "mirror");
      add(r, "towel");
      add(r, "trash can");
      add(r, "smoke detector");
    } else if (t == "bedroom") {
      add(r, "bed");
      for (int i = 0, n = uniInt(1, 2); i < n; ++i) add(r, "nightstand");
      add(r, "wardrobe");
      add(r, "rug");
      add(r, "picture");
      add(r, "plant");
      add(r, "lamp");
      add(r, "radiator");
      add(r, "smoke detector");
    } else if (t == "living room") {
      add(r, "sofa");
      for (int i = 0, n = uniInt(1, 2); i < n; ++i) add(r, "armchair");
      add(r, "rug");
      add(r, "coffee table");
      if (auto p = place(r, "cabinet")) {
        build(r, catalogueEntry("cabinet"), *p);
        onTop(r, "tv", *p, 0, 0);
      }
      add(r, "shelf");
      add(r, "plant");
      add(r, "lamp");
      for (int i = 0; i < 2; ++i) add(r, "picture");
      add(r, "clock");
      add(r, "smoke detector");
    }
  }

  const SimConfig& cfg_;
  Rng rng_;
  Scene scene_;
  std::vector<Room> rooms_;
  std::vector<V2> path_;
  std::vector<Placed> placed_;
  double height_ = 2.7, corridor_w_ = 2.4, length_ = 10;
};

}  // namespace

double distanceToPath(const std::vector<Eigen::Vector2d>& path, const Eigen::Vector2d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < path.size(); ++i) {
    const V2 a = path[i], b = path[(i + 1) % path.size()];
    const V2 ab = b - a;
    const double t = ab.squaredNorm() > 0 ? std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0) : 0.0;
    best = std::min(best, (a + t * ab - p).norm());
  }
  return best;
}

Scene generateBuilding(const SimConfig& cfg) { return Generator(cfg).run(); }

}  // namespace fa::sim
