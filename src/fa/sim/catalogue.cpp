#include "fa/sim/catalogue.hpp"

#include <stdexcept>

namespace fa::sim {
namespace {

using V3 = Vec3;
using C = Eigen::Vector3f;

// Palettes (linear RGB).
const C kWoodLight{0.62f, 0.45f, 0.28f}, kWoodDark{0.35f, 0.22f, 0.12f}, kWhite{0.88f, 0.88f, 0.86f},
    kBlack{0.06f, 0.06f, 0.07f}, kGrey{0.45f, 0.46f, 0.48f}, kSteel{0.7f, 0.72f, 0.74f}, kRed{0.78f, 0.08f, 0.07f},
    kGreen{0.05f, 0.55f, 0.25f}, kLeaf{0.18f, 0.45f, 0.12f}, kBlue{0.15f, 0.3f, 0.65f}, kBeige{0.8f, 0.72f, 0.58f},
    kCeramic{0.93f, 0.93f, 0.95f}, kYellow{0.9f, 0.75f, 0.15f};

C pick(ObjectBuilder& b, std::initializer_list<C> options) {
  const auto i = std::uniform_int_distribution<std::size_t>(0, options.size() - 1)(b.rng());
  return *(options.begin() + i);
}

// Four legs under a top of size s, leg thickness t, height h.
void legs(ObjectBuilder& b, const V3& s, double t, double h, std::uint16_t m, const std::string& part = "leg") {
  for (int sx : {-1, 1})
    for (int sy : {-1, 1})
      b.box(part, V3(sx * (s.x() / 2 - t), sy * (s.y() / 2 - t), h / 2), V3(t, t, h), m);
}

void chair(ObjectBuilder& b, const V3& s) {
  const auto frame = b.material(Pattern::Wood, pick(b, {kWoodLight, kWoodDark}), kWoodDark, 1.5f);
  const auto seat = b.material(Pattern::Fabric, pick(b, {kBlue, kRed, kGrey, kBeige}), kBlack, 2);
  const double sh = 0.45;
  legs(b, V3(s.x(), s.y(), 0), 0.035, sh - 0.04, frame);
  b.box("seat", V3(0, 0, sh - 0.02), V3(s.x(), s.y(), 0.04), seat);
  b.box("backrest", V3(0, -s.y() / 2 + 0.02, sh + (s.z() - sh) / 2), V3(s.x(), 0.04, s.z() - sh), frame);
}

void officeChair(ObjectBuilder& b, const V3& s) {
  const auto dark = b.material(Pattern::Metal, kBlack, kGrey, 2);
  const auto fab = b.material(Pattern::Fabric, pick(b, {kBlack, kBlue, kGrey}), kBlack, 3);
  for (int i = 0; i < 5; ++i) {
    const double a = 2 * M_PI * i / 5;
    const V3 dir(std::cos(a), std::sin(a), 0);
    b.cylinderAlong("base", V3(0, 0, 0.08), dir, 0.02, s.x() / 2 - 0.03, dark, 6);
    b.sphere("wheel", V3(0, 0, 0.035) + dir * (s.x() / 2 - 0.03), 0.035, dark);
  }
  b.cylinder("base", V3(0, 0, 0.08), 0.025, 0.35, dark, 8);
  b.box("seat", V3(0, 0, 0.47), V3(s.x() * 0.9, s.y() * 0.9, 0.08), fab);
  b.box("backrest", V3(0, -s.y() * 0.42, 0.5 + (s.z() - 0.5) / 2), V3(s.x() * 0.85, 0.07, s.z() - 0.55), fab);
  for (int sx : {-1, 1}) b.box("armrest", V3(sx * s.x() * 0.45, 0, 0.65), V3(0.05, s.y() * 0.6, 0.04), dark);
}

void table(ObjectBuilder& b, const V3& s) {
  const auto top = b.material(Pattern::Wood, pick(b, {kWoodLight, kWoodDark, kWhite}), kWoodDark, 1);
  const auto leg = b.material(Pattern::Metal, pick(b, {kSteel, kBlack}), kGrey, 2);
  legs(b, s, 0.04, s.z() - 0.03, leg);
  b.box("top", V3(0, 0, s.z() - 0.015), V3(s.x(), s.y(), 0.03), top);
}

void desk(ObjectBuilder& b, const V3& s) {
  const auto top = b.material(Pattern::Wood, pick(b, {kWoodLight, kWhite, kGrey}), kWoodDark, 1);
  const auto body = b.material(Pattern::Paint, pick(b, {kGrey, kWhite}), kBlack, 2);
  b.box("top", V3(0, 0, s.z() - 0.015), V3(s.x(), s.y(), 0.03), top);
  b.box("leg", V3(-s.x() / 2 + 0.02, 0, (s.z() - 0.03) / 2), V3(0.03, s.y() - 0.05, s.z() - 0.03), body);
  b.box("drawer", V3(s.x() / 2 - 0.22, 0, (s.z() - 0.03) / 2), V3(0.4, s.y() - 0.05, s.z() - 0.03), body);
  b.box("handle", V3(s.x() / 2 - 0.22, s.y() / 2 - 0.01, s.z() - 0.15), V3(0.12, 0.03, 0.02), body);
}

void sofa(ObjectBuilder& b, const V3& s) {
  const auto fab = b.material(Pattern::Fabric, pick(b, {kGrey, kBlue, kBeige, kGreen}), kBlack, 2);
  const auto cushion = b.material(Pattern::Fabric, pick(b, {kBeige, kWhite, kRed}), kBlack, 3);
  b.box("base", V3(0, 0, 0.2), V3(s.x(), s.y(), 0.4), fab);
  b.box("backrest", V3(0, -s.y() / 2 + 0.1, 0.4 + (s.z() - 0.4) / 2), V3(s.x(), 0.2, s.z() - 0.4), fab);
  for (int sx : {-1, 1}) b.box("armrest", V3(sx * (s.x() / 2 - 0.1), 0.05, 0.55), V3(0.2, s.y() - 0.1, 0.3), fab);
  b.box("cushion", V3(-s.x() / 4 + 0.05, 0.05, 0.45), V3(s.x() / 2 - 0.25, s.y() - 0.3, 0.1), cushion);
  b.box("cushion", V3(s.x() / 4 - 0.05, 0.05, 0.45), V3(s.x() / 2 - 0.25, s.y() - 0.3, 0.1), cushion);
}

void armchair(ObjectBuilder& b, const V3& s) {
  const auto fab = b.material(Pattern::Fabric, pick(b, {kRed, kBlue, kBeige}), kBlack, 2);
  b.box("base", V3(0, 0, 0.2), V3(s.x(), s.y(), 0.4), fab);
  b.box("backrest", V3(0, -s.y() / 2 + 0.1, 0.4 + (s.z() - 0.4) / 2), V3(s.x(), 0.2, s.z() - 0.4), fab);
  for (int sx : {-1, 1}) b.box("armrest", V3(sx * (s.x() / 2 - 0.08), 0.05, 0.55), V3(0.16, s.y() - 0.1, 0.3), fab);
}

void coffeeTable(ObjectBuilder& b, const V3& s) {
  const auto top = b.material(Pattern::Wood, pick(b, {kWoodDark, kWoodLight}), kWoodDark, 1.5f);
  legs(b, s, 0.04, s.z() - 0.04, top);
  b.box("top", V3(0, 0, s.z() - 0.02), V3(s.x(), s.y(), 0.04), top);
}

void bed(ObjectBuilder& b, const V3& s) {
  const auto wood = b.material(Pattern::Wood, pick(b, {kWoodLight, kWoodDark}), kWoodDark, 1);
  const auto sheet = b.material(Pattern::Fabric, pick(b, {kWhite, kBlue, kBeige}), kGrey, 1.5f);
  const auto pil = b.material(Pattern::Fabric, kWhite, kGrey, 3);
  b.box("frame", V3(0, 0, 0.15), V3(s.x(), s.y(), 0.3), wood);
  b.box("mattress", V3(0, 0.02, 0.4), V3(s.x() - 0.06, s.y() - 0.06, 0.2), sheet);
  b.box("headboard", V3(0, -s.y() / 2 + 0.03, s.z() / 2), V3(s.x(), 0.06, s.z()), wood);
  b.box("pillow", V3(0, -s.y() / 2 + 0.3, 0.56), V3(s.x() * 0.6, 0.35, 0.12), pil);
}

void nightstand(ObjectBuilder& b, const V3& s) {
  const auto wood = b.material(Pattern::Wood, pick(b, {kWoodLight, kWoodDark, kWhite}), kWoodDark, 2);
  b.box("body", V3(0, 0, s.z() / 2), s, wood);
  b.box("drawer", V3(0, s.y() / 2 + 0.005, s.z() * 0.7), V3(s.x() - 0.06, 0.01, s.z() * 0.35), wood);
  b.box("handle", V3(0, s.y() / 2 + 0.02, s.z() * 0.7), V3(0.08, 0.02, 0.02), b.material(Pattern::Metal, kSteel, kGrey));
}

void wardrobe(ObjectBuilder& b, const V3& s) {
  const auto wood = b.material(Pattern::Wood, pick(b, {kWoodLight, kWoodDark, kWhite}), kWoodDark, 1);
  const auto metal = b.material(Pattern::Metal, kSteel, kGrey);
  b.box("body", V3(0, 0, s.z() / 2), s, wood);
  for (int sx : {-1, 1}) {
    b.box("door", V3(sx * s.x() / 4, s.y() / 2 + 0.005, s.z() / 2), V3(s.x() / 2 - 0.02, 0.01, s.z() - 0.05), wood);
    b.box("handle", V3(sx * 0.06, s.y() / 2 + 0.02, s.z() * 0.5), V3(0.02, 0.02, 0.25), metal);
  }
}

void cabinet(ObjectBuilder& b, const V3& s) {
  const auto body = b.material(Pattern::Paint, pick(b, {kWhite, kGrey, kWoodLight}), kBlack, 2);
  const auto metal = b.material(Pattern::Metal, kSteel, kGrey);
  b.box("body", V3(0, 0, s.z() / 2), s, body);
  for (int sx : {-1, 1}) {
    b.box("door", V3(sx * s.x() / 4, s.y() / 2 + 0.005, s.z() / 2), V3(s.x() / 2 - 0.02, 0.01, s.z() - 0.04), body);
    b.box("handle", V3(sx * 0.05, s.y() / 2 + 0.02, s.z() * 0.75), V3(0.02, 0.02, 0.12), metal);
  }
}

void shelf(ObjectBuilder& b, const V3& s) {
  const auto wood = b.material(Pattern::Wood, pick(b, {kWoodLight, kWoodDark, kWhite}), kWoodDark, 1.5f);
  const auto books = b.material(Pattern::Poster, pick(b, {kRed, kBlue, kGreen}), kYellow, 4);
  for (int sx : {-1, 1}) b.box("frame", V3(sx * (s.x() / 2 - 0.01), 0, s.z() / 2), V3(0.02, s.y(), s.z()), wood);
  const int boards = std::max(3, int(s.z() / 0.38));
  for (int i = 0; i <= boards; ++i) {
    const double z = 0.01 + i * (s.z() - 0.02) / boards;
    b.box("board", V3(0, 0, z), V3(s.x() - 0.04, s.y(), 0.02), wood);
    if (i < boards && b.uniform(0, 1) < 0.8)
      b.box("books", V3(b.uniform(-0.1, 0.1), 0, z + 0.13), V3(s.x() * b.uniform(0.3, 0.7), s.y() * 0.8, 0.24), books);
  }
}

void sink(ObjectBuilder& b, const V3& s) {
  const auto cer = b.material(Pattern::Paint, kCeramic, kWhite, 3, 0.02f);
  const auto metal = b.material(Pattern::Metal, kSteel, kGrey, 2);
  b.box("pedestal", V3(0, -0.05, (s.z() - 0.15) / 2), V3(0.2, 0.2, s.z() - 0.15), cer);
  b.box("basin", V3(0, 0, s.z() - 0.075), V3(s.x(), s.y(), 0.15), cer);
  b.cylinder("faucet", V3(0, -s.y() / 2 + 0.06, s.z()), 0.02, 0.18, metal, 8);
  b.box("faucet", V3(0, -s.y() / 2 + 0.11, s.z() + 0.17), V3(0.03, 0.12, 0.025), metal);
}

void toilet(ObjectBuilder& b, const V3& s) {
  const auto cer = b.material(Pattern::Paint, kCeramic, kWhite, 3, 0.02f);
  b.box("tank", V3(0, -s.y() / 2 + 0.1, 0.6), V3(s.x(), 0.2, 0.4), cer);
  b.cylinder("bowl", V3(0, 0.08, 0), s.x() / 2 * 0.9, 0.38, cer, 16);
  b.cylinder("seat", V3(0, 0.08, 0.38), s.x() / 2, 0.03, b.material(Pattern::Paint, kWhite, kGrey, 2, 0.02f), 16);
}

void bathtub(ObjectBuilder& b, const V3& s) {
  const auto cer = b.material(Pattern::Paint, kCeramic, kWhite, 3, 0.02f);
  const auto metal = b.material(Pattern::Metal, kSteel, kGrey, 2);
  const double t = 0.08;
  b.box("tub", V3(0, 0, 0.05), V3(s.x(), s.y(), 0.1), cer);
  for (int sx : {-1, 1}) b.box("tub", V3(sx * (s.x() - t) / 2, 0, s.z() / 2), V3(t, s.y(), s.z()), cer);
  for (int sy : {-1, 1}) b.box("tub", V3(0, sy * (s.y() - t) / 2, s.z() / 2), V3(s.x() - 2 * t, t, s.z()), cer);
  b.cylinderAlong("faucet", V3(-s.x() / 2 + 0.02, 0, s.z() + 0.15), V3(1, 0, 0), 0.02, 0.15, metal, 8);
}

void mirror(ObjectBuilder& b, const V3& s) {
  const auto glass = b.material(Pattern::Glass, C(0.75f, 0.8f, 0.85f), C(0.5f, 0.55f, 0.6f), 1, 0.02f);
  const auto frame = b.material(Pattern::Metal, pick(b, {kSteel, kWoodDark}), kGrey);
  b.box("frame", V3(0, 0, s.z() / 2), s, frame);
  b.box("glass", V3(0, s.y() / 2 + 0.003, s.z() / 2), V3(s.x() - 0.05, 0.006, s.z() - 0.05), glass);
}

void towel(ObjectBuilder& b, const V3& s) {
  const auto metal = b.material(Pattern::Metal, kSteel, kGrey);
  const auto fab = b.material(Pattern::Fabric, pick(b, {kWhite, kBlue, kYellow, kRed}), kWhite, 4);
  b.cylinderAlong("rail", V3(-s.x() / 2 - 0.05, 0.04, s.z()), V3(1, 0, 0), 0.012, s.x() + 0.1, metal, 8);
  b.box("cloth", V3(0, 0.05, s.z() / 2), V3(s.x(), 0.03, s.z()), fab);
}

void fridge(ObjectBuilder& b, const V3& s) {
  const auto body = b.material(Pattern::Metal, pick(b, {kWhite, kSteel}), kGrey, 1, 0.03f);
  const auto metal = b.material(Pattern::Metal, kBlack, kGrey);
  b.box("body", V3(0, 0, s.z() / 2), s, body);
  b.box("door", V3(0, s.y() / 2 + 0.01, s.z() * 0.68), V3(s.x() - 0.02, 0.02, s.z() * 0.6), body);
  b.box("door", V3(0, s.y() / 2 + 0.01, s.z() * 0.19), V3(s.x() - 0.02, 0.02, s.z() * 0.34), body);
  b.box("handle", V3(s.x() / 2 - 0.06, s.y() / 2 + 0.04, s.z() * 0.6), V3(0.03, 0.03, 0.35), metal);
  b.box("handle", V3(s.x() / 2 - 0.06, s.y() / 2 + 0.04, s.z() * 0.28), V3(0.03, 0.03, 0.2), metal);
}

void oven(ObjectBuilder& b, const V3& s) {
  const auto body = b.material(Pattern::Metal, pick(b, {kSteel, kWhite, kBlack}), kGrey, 1);
  const auto glass = b.material(Pattern::Screen, kBlack, C(0.3f, 0.15f, 0.05f), 1, 0.02f);
  const auto hob = b.material(Pattern::Metal, kBlack, kGrey, 3, 0.02f);
  b.box("body", V3(0, 0, s.z() / 2), s, body);
  b.box("door", V3(0, s.y() / 2 + 0.01, s.z() * 0.42), V3(s.x() - 0.08, 0.02, s.z() * 0.55), glass);
  b.box("handle", V3(0, s.y() / 2 + 0.04, s.z() * 0.75), V3(s.x() - 0.15, 0.025, 0.025), body);
  b.box("hob", V3(0, 0, s.z() + 0.01), V3(s.x() - 0.02, s.y() - 0.02, 0.02), hob);
  for (int i = 0; i < 4; ++i)
    b.cylinder("burner", V3((i % 2 ? 1 : -1) * s.x() / 4, (i / 2 ? 1 : -1) * s.y() / 4, s.z() + 0.02), 0.08, 0.01, body, 12);
}

void microwave(ObjectBuilder& b, const V3& s) {
  const auto body = b.material(Pattern::Metal, pick(b, {kSteel, kWhite, kBlack}), kGrey, 1);
  const auto glass = b.material(Pattern::Screen, kBlack, C(0.2f, 0.2f, 0.2f), 1, 0.02f);
  b.box("body", V3(0, 0, s.z() / 2), s, body);
  b.box("door", V3(-s.x() * 0.12, s.y() / 2 + 0.005, s.z() / 2), V3(s.x() * 0.65, 0.01, s.z() * 0.8), glass);
  b.box("panel", V3(s.x() * 0.36, s.y() / 2 + 0.005, s.z() / 2), V3(s.x() * 0.2, 0.01, s.z() * 0.8),
        b.material(Pattern::Sign, kGrey, kBlack, 3));
}

void counter(ObjectBuilder& b, const V3& s) {
  const auto top = b.material(Pattern::Stone, pick(b, {kGrey, kBeige, kBlack}), kWhite, 2);
  const auto body = b.material(Pattern::Paint, pick(b, {kWhite, kWoodLight, kBlue}), kBlack, 2);
  const auto metal = b.material(Pattern::Metal, kSteel, kGrey);
  b.box("base", V3(0, -0.01, (s.z() - 0.04) / 2), V3(s.x(), s.y() - 0.02, s.z() - 0.04), body);
  b.box("top", V3(0, 0, s.z() - 0.02), V3(s.x(), s.y(), 0.04), top);
  const int doors = std::max(1, int(s.x() / 0.6));
  for (int i = 0; i < doors; ++i) {
    const double x = -s.x() / 2 + (i + 0.5) * s.x() / doors;
    b.box("door", V3(x, s.y() / 2 - 0.015, (s.z() - 0.1) / 2), V3(s.x() / doors - 0.02, 0.01, s.z() - 0.14), body);
    b.box("handle", V3(x, s.y() / 2, s.z() - 0.18), V3(0.12, 0.02, 0.02), metal);
  }
}

void monitor(ObjectBuilder& b, const V3& s) {
  const auto plastic = b.material(Pattern::Metal, kBlack, kGrey, 2, 0.02f);
  const auto screen = b.material(Pattern::Screen, C(0.05f, 0.1f, 0.2f), C(0.4f, 0.6f, 0.9f), 2, 0.02f);
  b.box("stand", V3(0, 0, 0.01), V3(0.2, 0.16, 0.02), plastic);
  b.box("stand", V3(0, -0.03, 0.12), V3(0.04, 0.03, 0.22), plastic);
  b.box("frame", V3(0, 0, 0.12 + (s.z() - 0.12) / 2), V3(s.x(), 0.03, s.z() - 0.1), plastic);
  b.box("screen", V3(0, 0.016, 0.12 + (s.z() - 0.12) / 2), V3(s.x() - 0.03, 0.004, s.z() - 0.13), screen);
}

void keyboard(ObjectBuilder& b, const V3& s) {
  const auto plastic = b.material(Pattern::Metal, pick(b, {kBlack, kWhite}), kGrey, 2, 0.02f);
  const auto keys = b.material(Pattern::Tiles, kGrey, kBlack, 6, 0.02f);
  b.box("body", V3(0, 0, 0.01), V3(s.x(), s.y(), 0.02), plastic);
  b.box("keys", V3(0, 0, 0.025), V3(s.x() - 0.02, s.y() - 0.02, 0.01), keys);
}

void laptop(ObjectBuilder& b, const V3& s) {
  const auto body = b.material(Pattern::Metal, pick(b, {kSteel, kBlack}), kGrey, 2, 0.02f);
  const auto screen = b.material(Pattern::Screen, C(0.05f, 0.1f, 0.2f), C(0.6f, 0.7f, 0.9f), 2, 0.02f);
  b.box("base", V3(0, 0, 0.01), V3(s.x(), s.y(), 0.02), body);
  b.box("lid", V3(0, -s.y() / 2 + 0.01, 0.02 + s.z() / 2), V3(s.x(), 0.01, s.z()), body);
  b.box("screen", V3(0, -s.y() / 2 + 0.016, 0.02 + s.z() / 2), V3(s.x() - 0.02, 0.002, s.z() - 0.02), screen);
}

void plant(ObjectBuilder& b, const V3& s) {
  const auto pot = b.material(Pattern::Paint, pick(b, {C(0.6f, 0.3f, 0.15f), kWhite, kGrey}), kBlack, 3);
  const auto leaf = b.material(Pattern::Fabric, kLeaf, C(0.1f, 0.3f, 0.05f), 4);
  const double r = s.x() / 2;
  b.cylinder("pot", V3(0, 0, 0), r * 0.6, s.z() * 0.3, pot, 12);
  b.cylinder("stem", V3(0, 0, s.z() * 0.3), 0.015, s.z() * 0.3, leaf, 6);
  b.sphere("leaves", V3(0, 0, s.z() * 0.68), r, leaf);
  b.sphere("leaves", V3(r * 0.4, 0.1, s.z() * 0.55), r * 0.6, leaf);
}

void lamp(ObjectBuilder& b, const V3& s) {
  const auto metal = b.material(Pattern::Metal, pick(b, {kBlack, kSteel, kYellow}), kGrey, 2);
  const auto shade = b.material(Pattern::Fabric, pick(b, {kWhite, kBeige}), kYellow, 2, 0.03f);
  b.cylinder("base", V3(0, 0, 0), s.x() / 3, 0.03, metal, 12);
  b.cylinder("pole", V3(0, 0, 0.03), 0.012, s.z() - 0.25, metal, 6);
  b.cylinder("shade", V3(0, 0, s.z() - 0.25), s.x() / 2, 0.25, shade, 14);
}

void trashCan(ObjectBuilder& b, const V3& s) {
  const auto body = b.material(Pattern::Metal, pick(b, {kSteel, kBlack, kGreen, kBlue}), kGrey, 2);
  b.cylinder("bin", V3(0, 0, 0), s.x() / 2, s.z() - 0.03, body, 14);
  b.cylinder("lid", V3(0, 0, s.z() - 0.03), s.x() / 2 + 0.01, 0.03, b.material(Pattern::Metal, kBlack, kGrey), 14);
}

void whiteboard(ObjectBuilder& b, const V3& s) {
  const auto board = b.material(Pattern::Poster, kWhite, kBlue, 2, 0.02f);
  const auto frame = b.material(Pattern::Metal, kSteel, kGrey);
  b.box("frame", V3(0, 0, s.z() / 2), s, frame);
  b.box("board", V3(0, s.y() / 2 + 0.002, s.z() / 2), V3(s.x() - 0.04, 0.004, s.z() - 0.04), board);
  b.box("tray", V3(0, s.y() / 2 + 0.03, 0.0), V3(s.x() * 0.6, 0.06, 0.02), frame);
}

void picture(ObjectBuilder& b, const V3& s) {
  const auto frame = b.material(Pattern::Wood, pick(b, {kWoodDark, kBlack, kWoodLight}), kWoodDark, 3);
  const auto canvas = b.material(Pattern::Poster, pick(b, {kBlue, kRed, kGreen, kYellow}), kBeige, 1.5f, 0.2f);
  b.box("frame", V3(0, 0, s.z() / 2), s, frame);
  b.box("canvas", V3(0, s.y() / 2 + 0.002, s.z() / 2), V3(s.x() - 0.06, 0.004, s.z() - 0.06), canvas);
}

void clock(ObjectBuilder& b, const V3& s) {
  const auto face = b.material(Pattern::Sign, kWhite, kBlack, 4, 0.02f);
  const auto rim = b.material(Pattern::Metal, pick(b, {kBlack, kSteel, kRed}), kGrey);
  b.cylinderAlong("rim", V3(0, -s.y() / 2, s.z() / 2), V3(0, 1, 0), s.x() / 2, s.y(), rim, 20);
  b.cylinderAlong("face", V3(0, s.y() / 2, s.z() / 2), V3(0, 1, 0), s.x() / 2 - 0.015, 0.004, face, 20);
}

void rug(ObjectBuilder& b, const V3& s) {
  const auto fab = b.material(Pattern::Carpet, pick(b, {kRed, kBlue, kBeige, kGreen}), kBeige, 1.5f, 0.1f);
  b.box("rug", V3(0, 0, s.z() / 2), s, fab);
}

void tv(ObjectBuilder& b, const V3& s) {
  const auto plastic = b.material(Pattern::Metal, kBlack, kGrey, 2, 0.02f);
  const auto screen = b.material(Pattern::Screen, C(0.03f, 0.05f, 0.1f), C(0.6f, 0.4f, 0.3f), 1.5f, 0.02f);
  b.box("stand", V3(0, 0, 0.01), V3(s.x() * 0.4, s.y(), 0.02), plastic);
  b.box("stand", V3(0, -0.02, 0.06), V3(0.06, 0.04, 0.1), plastic);
  b.box("frame", V3(0, -0.02, 0.1 + (s.z() - 0.1) / 2), V3(s.x(), 0.05, s.z() - 0.1), plastic);
  b.box("screen", V3(0, 0.006, 0.1 + (s.z() - 0.1) / 2), V3(s.x() - 0.04, 0.004, s.z() - 0.14), screen);
}

void fireExtinguisher(ObjectBuilder& b, const V3& s) {
  const auto red = b.material(Pattern::Metal, kRed, C(0.5f, 0.05f, 0.05f), 1, 0.03f);
  const auto black = b.material(Pattern::Metal, kBlack, kGrey, 2);
  const auto label = b.material(Pattern::Sign, kWhite, kBlack, 3, 0.02f);
  const double r = s.x() / 2;
  b.cylinder("body", V3(0, 0, 0), r, s.z() * 0.8, red, 16);
  b.cylinder("label", V3(0, 0, s.z() * 0.3), r + 0.003, s.z() * 0.25, label, 16);
  b.cylinder("valve", V3(0, 0, s.z() * 0.8), r * 0.35, s.z() * 0.12, black, 10);
  b.box("handle", V3(0, 0.03, s.z() * 0.95), V3(0.03, 0.12, 0.02), black);
  b.cylinderAlong("hose", V3(0, r * 0.3, s.z() * 0.88), V3(0, 0.6, -0.8).normalized(), 0.012, s.z() * 0.5, black, 6);
}

void exitSign(ObjectBuilder& b, const V3& s) {
  const auto green = b.material(Pattern::Sign, kGreen, kWhite, 1, 0.02f);
  const auto housing = b.material(Pattern::Metal, kWhite, kGrey, 2, 0.02f);
  b.box("housing", V3(0, 0, s.z() / 2), s, housing);
  b.box("panel", V3(0, s.y() / 2 + 0.002, s.z() / 2), V3(s.x() - 0.02, 0.004, s.z() - 0.02), green);
}

void firstAidKit(ObjectBuilder& b, const V3& s) {
  const auto box = b.material(Pattern::Paint, pick(b, {kGreen, kWhite, kRed}), kWhite, 2, 0.03f);
  const auto cross = b.material(Pattern::Paint, kWhite, kWhite, 1, 0.0f);
  b.box("case", V3(0, 0, s.z() / 2), s, box);
  b.box("cross", V3(0, s.y() / 2 + 0.002, s.z() / 2), V3(s.x() * 0.5, 0.004, s.z() * 0.15), cross);
  b.box("cross", V3(0, s.y() / 2 + 0.002, s.z() / 2), V3(s.x() * 0.15, 0.004, s.z() * 0.5), cross);
  b.box("handle", V3(0, 0, s.z() + 0.015), V3(s.x() * 0.4, 0.03, 0.03), box);
}

void fireAlarm(ObjectBuilder& b, const V3& s) {
  const auto red = b.material(Pattern::Paint, kRed, kWhite, 2, 0.02f);
  const auto glass = b.material(Pattern::Sign, kWhite, kRed, 3, 0.02f);
  b.box("housing", V3(0, 0, s.z() / 2), s, red);
  b.box("button", V3(0, s.y() / 2 + 0.005, s.z() / 2), V3(s.x() * 0.6, 0.01, s.z() * 0.6), glass);
}

void defibrillator(ObjectBuilder& b, const V3& s) {
  const auto green = b.material(Pattern::Paint, kGreen, kWhite, 2, 0.02f);
  const auto win = b.material(Pattern::Glass, C(0.7f, 0.75f, 0.7f), kYellow, 2, 0.02f);
  const auto sign = b.material(Pattern::Sign, kWhite, kGreen, 2, 0.02f);
  b.box("cabinet", V3(0, 0, s.z() / 2), s, green);
  b.box("window", V3(0, s.y() / 2 + 0.003, s.z() * 0.45), V3(s.x() * 0.75, 0.006, s.z() * 0.6), win);
  b.box("sign", V3(0, s.y() / 2 + 0.003, s.z() * 0.88), V3(s.x() * 0.8, 0.006, s.z() * 0.15), sign);
}

void radiator(ObjectBuilder& b, const V3& s) {
  const auto metal = b.material(Pattern::Metal, kWhite, kGrey, 3, 0.02f);
  const int fins = std::max(4, int(s.x() / 0.06));
  for (int i = 0; i < fins; ++i)
    b.box("fin", V3(-s.x() / 2 + (i + 0.5) * s.x() / fins, 0, 0.1 + s.z() / 2), V3(s.x() / fins * 0.6, s.y(), s.z()), metal);
  b.cylinderAlong("pipe", V3(-s.x() / 2, 0, 0.05), V3(1, 0, 0), 0.015, s.x(), metal, 8);
}

void bench(ObjectBuilder& b, const V3& s) {
  const auto wood = b.material(Pattern::Wood, kWoodLight, kWoodDark, 2);
  const auto metal = b.material(Pattern::Metal, kBlack, kGrey);
  b.box("seat", V3(0, 0, s.z() - 0.025), V3(s.x(), s.y(), 0.05), wood);
  for (int sx : {-1, 1}) b.box("leg", V3(sx * (s.x() / 2 - 0.08), 0, (s.z() - 0.05) / 2), V3(0.05, s.y() - 0.04, s.z() - 0.05), metal);
}

void smokeDetector(ObjectBuilder& b, const V3& s) {
  // Mounted on the wall just under the ceiling (the catalogue has no ceiling mount).
  const auto white = b.material(Pattern::Paint, kWhite, kGrey, 3, 0.01f);
  b.cylinderAlong("housing", V3(0, -s.y() / 2, s.z() / 2), V3(0, 1, 0), s.x() / 2, s.y(), white, 16);
  b.cylinderAlong("light", V3(0, s.y() / 2, s.z() / 2), V3(0, 1, 0), 0.008, 0.004, b.material(Pattern::Paint, kRed, kRed), 6);
}

std::vector<CatalogueEntry> makeCatalogue() {
  using M = Mount;
  return {
      {"chair", M::FloorFree, V3(0.42, 0.42, 0.85), V3(0.5, 0.5, 0.95), 0, false, chair},
      {"office chair", M::FloorFree, V3(0.6, 0.6, 1.0), V3(0.68, 0.68, 1.15), 0, false, officeChair},
      {"table", M::FloorFree, V3(1.1, 0.75, 0.72), V3(1.6, 0.95, 0.76), 0, true, table},
      {"desk", M::Floor, V3(1.2, 0.65, 0.72), V3(1.6, 0.8, 0.76), 0, true, desk},
      {"sofa", M::Floor, V3(1.7, 0.85, 0.8), V3(2.2, 0.95, 0.9), 0, false, sofa},
      {"armchair", M::Floor, V3(0.75, 0.75, 0.8), V3(0.9, 0.85, 0.95), 0, false, armchair},
      {"coffee table", M::FloorFree, V3(0.8, 0.5, 0.38), V3(1.1, 0.65, 0.45), 0, true, coffeeTable},
      {"bed", M::Floor, V3(1.4, 1.95, 0.9), V3(1.8, 2.1, 1.1), 0, false, bed},
      {"nightstand", M::Floor, V3(0.4, 0.35, 0.45), V3(0.5, 0.42, 0.55), 0, true, nightstand},
      {"wardrobe", M::Floor, V3(1.0, 0.55, 1.9), V3(1.6, 0.62, 2.1), 0, false, wardrobe},
      {"cabinet", M::Floor, V3(0.7, 0.4, 0.8), V3(1.2, 0.5, 1.2), 0, true, cabinet},
      {"shelf", M::Floor, V3(0.7, 0.3, 1.5), V3(1.2, 0.38, 2.0), 0, false, shelf},
      {"sink", M::Floor, V3(0.5, 0.4, 0.82), V3(0.65, 0.48, 0.88), 0, false, sink},
      {"toilet", M::Floor, V3(0.38, 0.65, 0.8), V3(0.42, 0.72, 0.85), 0, false, toilet},
      {"bathtub", M::Floor, V3(1.6, 0.72, 0.55), V3(1.75, 0.8, 0.6), 0, false, bathtub},
      {"mirror", M::Wall, V3(0.5, 0.03, 0.6), V3(0.7, 0.04, 0.9), 1.15, false, mirror},
      {"towel", M::Wall, V3(0.4, 0.08, 0.5), V3(0.6, 0.1, 0.7), 0.8, false, towel},
      {"fridge", M::Floor, V3(0.6, 0.62, 1.7), V3(0.75, 0.7, 1.9), 0, false, fridge},
      {"oven", M::Floor, V3(0.6, 0.6, 0.85), V3(0.6, 0.62, 0.9), 0, false, oven},
      {"microwave", M::Surface, V3(0.45, 0.35, 0.26), V3(0.52, 0.4, 0.3), 0, false, microwave},
      {"kitchen counter", M::Floor, V3(1.2, 0.6, 0.9), V3(2.4, 0.65, 0.92), 0, true, counter},
      {"monitor", M::Surface, V3(0.5, 0.18, 0.42), V3(0.65, 0.2, 0.5), 0, false, monitor},
      {"keyboard", M::Surface, V3(0.42, 0.14, 0.03), V3(0.46, 0.16, 0.03), 0, false, keyboard},
      {"laptop", M::Surface, V3(0.32, 0.22, 0.2), V3(0.36, 0.25, 0.23), 0, false, laptop},
      {"plant", M::Floor, V3(0.4, 0.4, 0.7), V3(0.6, 0.6, 1.3), 0, false, plant},
      {"lamp", M::Floor, V3(0.35, 0.35, 1.4), V3(0.45, 0.45, 1.7), 0, false, lamp},
      {"trash can", M::Floor, V3(0.28, 0.28, 0.4), V3(0.36, 0.36, 0.6), 0, false, trashCan},
      {"whiteboard", M::Wall, V3(1.2, 0.03, 0.9), V3(1.8, 0.04, 1.2), 0.9, false, whiteboard},
      {"picture", M::Wall, V3(0.4, 0.03, 0.3), V3(0.9, 0.04, 0.7), 1.3, false, picture},
      {"clock", M::Wall, V3(0.3, 0.05, 0.3), V3(0.35, 0.05, 0.35), 1.9, false, clock},
      {"rug", M::FloorFree, V3(1.4, 1.0, 0.012), V3(2.2, 1.6, 0.015), 0, false, rug},
      {"tv", M::Surface, V3(0.9, 0.2, 0.55), V3(1.2, 0.22, 0.75), 0, false, tv},
      {"fire extinguisher", M::Floor, V3(0.17, 0.17, 0.55), V3(0.2, 0.2, 0.65), 0, false, fireExtinguisher},
      {"exit sign", M::Wall, V3(0.35, 0.06, 0.15), V3(0.4, 0.08, 0.2), 2.2, false, exitSign},
      {"first-aid kit", M::Wall, V3(0.3, 0.12, 0.22), V3(0.4, 0.15, 0.3), 1.3, false, firstAidKit},
      {"fire alarm", M::Wall, V3(0.1, 0.05, 0.1), V3(0.12, 0.06, 0.12), 1.4, false, fireAlarm},
      {"defibrillator", M::Wall, V3(0.35, 0.18, 0.45), V3(0.4, 0.2, 0.5), 1.1, false, defibrillator},
      {"radiator", M::Wall, V3(0.8, 0.08, 0.5), V3(1.4, 0.1, 0.6), 0.1, false, radiator},
      {"bench", M::Floor, V3(1.0, 0.35, 0.45), V3(1.4, 0.4, 0.48), 0, false, bench},
      {"smoke detector", M::Wall, V3(0.12, 0.04, 0.12), V3(0.12, 0.04, 0.12), 2.3, false, smokeDetector},
  };
}

}  // namespace

const std::vector<CatalogueEntry>& catalogue() {
  static const std::vector<CatalogueEntry> entries = makeCatalogue();
  return entries;
}

const CatalogueEntry& catalogueEntry(const std::string& name) {
  for (const auto& e : catalogue())
    if (e.name == name) return e;
  throw std::invalid_argument("no catalogue entry named '" + name + "'");
}

ObjectBuilder::ObjectBuilder(Scene& scene, std::uint32_t instance, const Transform& T_WL, const std::string& cls,
                             Rng& rng)
    : scene_(scene), mesh_(scene, instance), T_WL_(T_WL), cls_(cls), rng_(rng) {}

std::uint16_t ObjectBuilder::material(Pattern p, const Eigen::Vector3f& base, const Eigen::Vector3f& accent,
                                      float scale, float jitter) {
  std::normal_distribution<float> n(0.f, jitter);
  Material m;
  m.pattern = p;
  m.base = (base + Eigen::Vector3f(n(rng_), n(rng_), n(rng_))).cwiseMax(0.01f).cwiseMin(1.f);
  m.accent = accent;
  m.scale = scale;
  m.seed = static_cast<std::uint32_t>(rng_());
  scene_.materials.push_back(m);
  return static_cast<std::uint16_t>(scene_.materials.size() - 1);
}

void ObjectBuilder::box(const std::string& part, const Vec3& c, const Vec3& size, std::uint16_t mat) {
  Transform T = T_WL_ * Eigen::Translation3d(c);
  mesh_.box(T, size / 2, scene_.partId(cls_, part), mat);
}

void ObjectBuilder::cylinder(const std::string& part, const Vec3& base, double r, double h, std::uint16_t mat, int sides) {
  mesh_.cylinder(T_WL_ * Eigen::Translation3d(base), r, h, sides, scene_.partId(cls_, part), mat);
}

void ObjectBuilder::cylinderAlong(const std::string& part, const Vec3& base, const Vec3& axis, double r, double h,
                                  std::uint16_t mat, int sides) {
  const Mat3 R = Quat::FromTwoVectors(Vec3::UnitZ(), axis.normalized()).toRotationMatrix();
  mesh_.cylinder(T_WL_ * makeTransform(R, base), r, h, sides, scene_.partId(cls_, part), mat);
}

void ObjectBuilder::sphere(const std::string& part, const Vec3& c, double r, std::uint16_t mat) {
  mesh_.sphere(T_WL_ * Eigen::Translation3d(c), r, 6, 10, scene_.partId(cls_, part), mat);
}

}  // namespace fa::sim
