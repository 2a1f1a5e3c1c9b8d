#include "fa/core/config.hpp"

#include <fstream>

#include <gtest/gtest.h>

#include "fa/core/camera.hpp"
#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa {
namespace {

struct Demo {
  int width = 640;
  double voxel = 0.05;
  bool colour = true;
  std::string name = "x";
  template <class V>
  void visit(V&& v) {
    v("width", width, "px", "image width");
    v("voxel", voxel, "m", "voxel size");
    v("colour", colour, "", "store colour");
    v("name", name, "", "a name");
  }
};

TEST(Config, OverridesAndYaml) {
  Demo d;
  ConfigSchema s;
  s.section("demo", d);
  s.applyOverride("demo.width=320");
  EXPECT_EQ(d.width, 320);
  const dataset::test::TempDir scratch("config");
  const auto file = scratch / "config.yaml";
  std::ofstream(file) << "demo:\n  voxel: 0.1\n  colour: false\n  name: hello\n";
  s.loadYaml(file);
  EXPECT_DOUBLE_EQ(d.voxel, 0.1);
  EXPECT_FALSE(d.colour);
  EXPECT_EQ(d.name, "hello");
  EXPECT_NE(s.dump().find("voxel: 0.1"), std::string::npos);
}

TEST(Config, ErrorsNameTheKeyAndFile) {
  Demo d;
  ConfigSchema s;
  s.section("demo", d);
  EXPECT_THROW(s.applyOverride("demo.nope=1"), InputError);
  EXPECT_THROW(s.applyOverride("demo.width=abc"), InputError);
  EXPECT_THROW(s.applyOverride("demo.width"), InputError);
  const dataset::test::TempDir scratch("config_bad");
  const auto file = scratch / "bad.yaml";
  std::ofstream(file) << "demo:\n  widht: 3\n";
  try {
    s.loadYaml(file);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("widht"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find(file.string()), std::string::npos);
  }
}

TEST(Camera, ResizeKeepsPixelCentres) {
  PinholeCamera c{640, 480, 500, 500, 319.5, 239.5};
  const auto h = c.scaled(0.5);
  EXPECT_EQ(h.width, 320);
  EXPECT_DOUBLE_EQ(h.fx, 250);
  EXPECT_DOUBLE_EQ(h.cx, 159.5);
  const Vec3 p(0.3, -0.2, 2.0);
  const auto uv = c.project(p).value();
  const auto q = c.backProject(uv.x(), uv.y(), 2.0);
  EXPECT_NEAR((p - q).norm(), 0, 1e-12);
}

}  // namespace
}  // namespace fa
