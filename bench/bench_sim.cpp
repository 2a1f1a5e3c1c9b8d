// Simulator rendering speed: colour + depth + labels at 640x480 on the embedded demo scene.
//   ./build/bench_sim --benchmark_counters_tabular=true
// Reports ms per frame and frames per second; Arg = TBB threads.
#include <benchmark/benchmark.h>

#include "fa/sim/building.hpp"
#include "fa/sim/depth_noise.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace {

struct World {
  fa::sim::SimConfig cfg;
  fa::sim::Scene scene;
  std::unique_ptr<fa::sim::Trajectory> traj;
  World() : scene(fa::sim::generateBuilding(cfg)), traj(std::make_unique<fa::sim::Trajectory>(scene.path_xy, cfg)) {}
};
World& world() {
  static World w;
  return w;
}

// One frame at 640x480. Args: threads, colour (1: colour, depth, incidence and the four label
// images, what fa sim writes minus encoding; 0: depth and labels only, i.e. ray casting
// without texturing).
void BM_Render(benchmark::State& state) {
  auto& w = world();
  fa::sim::Renderer renderer(w.scene, int(state.range(0)));
  const bool colour = state.range(1) != 0;
  const auto cam = fa::sim::simCamera(w.cfg);
  fa::sim::RenderBuffers buf;
  std::size_t i = 0;
  for (auto _ : state) {
    const double t = std::fmod(0.37 * double(i++), w.traj->period());  // poses spread over the loop
    renderer.render(cam, w.traj->T_WC(t), buf, true, colour);
    benchmark::DoNotOptimize(buf.depth.data);
  }
  state.counters["fps"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.SetLabel(std::string(colour ? "colour+depth+labels" : "depth+labels") + ", demo scene, " +
                 std::to_string(w.scene.triangleCount()) + " triangles");
}
BENCHMARK(BM_Render)->ArgNames({"threads", "colour"})->ArgsProduct({{1, 2}, {1, 0}})->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthNoiseKinect(benchmark::State& state) {
  auto& w = world();
  fa::sim::Renderer renderer(w.scene, 1);
  const auto cam = fa::sim::simCamera(w.cfg);
  fa::sim::RenderBuffers buf;
  renderer.render(cam, w.traj->T_WC(3.0), buf);
  cv::Mat out;
  std::uint64_t seed = 0;
  for (auto _ : state) fa::sim::applyDepthNoise(w.cfg, buf.depth, buf.cos_incidence, seed++, out);
}
BENCHMARK(BM_DepthNoiseKinect)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
