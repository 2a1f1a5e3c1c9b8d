// Occupancy-map benchmarks (Release, 5 cm voxels, 4 m range unless stated):
//   ./build/bench_map                 (Arg = threads)
// Office0: ../shared/data/replica-office0-sem, 81 frames 1200x680, ground-truth poses, colour
// and instance ids as segments. Synthetic: the embedded demo scene rendered at 640x480.
#include <filesystem>

#include <benchmark/benchmark.h>

#include "fa/dataset/dataset.hpp"
#include "fa/map/occupancy_map.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace {

struct Frames {
  fa::PinholeCamera cam;
  std::vector<cv::Mat> depth, colour, ids;
  std::vector<fa::Transform> T_WC;
  fa::map::IntegrationInput input(std::size_t i) const {
    return fa::map::IntegrationInput::registered(depth[i], &colour[i], &ids[i], cam, T_WC[i]);
  }
};

const Frames* office0() {
  static std::unique_ptr<Frames> f = [] {
    const std::filesystem::path dir = std::filesystem::path(FA_SHARED_DATA_DIR) / "replica-office0-sem";
    if (!std::filesystem::exists(dir)) return std::unique_ptr<Frames>();
    auto ds = fa::dataset::openDataset(dir);
    auto out = std::make_unique<Frames>();
    out->cam = ds->camera();
    for (std::size_t i = 0; i < ds->size(); ++i) {
      auto fr = ds->load(i);
      out->depth.push_back(fr.depth);
      out->colour.push_back(fr.colour);
      out->ids.push_back(ds->loadInstances(i));
      out->T_WC.push_back(*fr.T_WC);
    }
    return out;
  }();
  return f.get();
}

const Frames& synthetic() {
  static std::unique_ptr<Frames> f = [] {
    fa::sim::SimConfig cfg;
    auto scene = fa::sim::generateBuilding(cfg);
    fa::sim::Trajectory traj(scene.path_xy, cfg);
    fa::sim::Renderer renderer(scene, 0);
    auto out = std::make_unique<Frames>();
    out->cam = fa::sim::simCamera(cfg);
    fa::sim::RenderBuffers buf;
    for (int i = 0; i < 100; ++i) {
      const fa::Transform T = traj.T_WC(i / cfg.fps);
      renderer.render(out->cam, T, buf);
      cv::Mat ids;
      buf.instance.convertTo(ids, CV_32S);
      out->depth.push_back(buf.depth.clone());
      out->colour.push_back(buf.colour.clone());
      out->ids.push_back(ids);
      out->T_WC.push_back(T);
    }
    return out;
  }();
  return *f;
}

void integrateSequence(benchmark::State& state, const Frames& f) {
  fa::map::MapConfig cfg;
  cfg.threads = int(state.range(0));
  auto map = std::make_unique<fa::map::OccupancyMap>(cfg);
  std::size_t i = 0;
  for (auto _ : state) {
    if (i == f.depth.size()) {  // start over with an empty map after the last frame
      state.PauseTiming();
      map = std::make_unique<fa::map::OccupancyMap>(cfg);
      i = 0;
      state.ResumeTiming();
    }
    benchmark::DoNotOptimize(map->integrate(f.input(i++)));
  }
  state.counters["MiB"] = double(map->memoryBytes()) / (1 << 20);
  state.counters["blocks"] = double(map->blockCount());
}

void BM_IntegrateOffice0(benchmark::State& state) {
  const Frames* f = office0();
  if (!f) return state.SkipWithError("replica-office0-sem is absent");
  integrateSequence(state, *f);
  state.SetLabel("office0 1200x680, colour + ids");
}
BENCHMARK(BM_IntegrateOffice0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->Iterations(162)->UseRealTime();

void BM_IntegrateSynthetic640(benchmark::State& state) {
  integrateSequence(state, synthetic());
  state.SetLabel("demo scene 640x480, colour + ids");
}
BENCHMARK(BM_IntegrateSynthetic640)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->Iterations(200)->UseRealTime();

// A map built from the whole sequence, queried from one of its frames.
template <class F>
void withFullMap(benchmark::State& state, const Frames& f, F&& query) {
  fa::map::MapConfig cfg;
  cfg.threads = int(state.range(0));
  fa::map::OccupancyMap map(cfg);
  for (std::size_t i = 0; i < f.depth.size(); ++i) map.integrate(f.input(i));
  std::size_t i = 0;
  for (auto _ : state) query(map, i++ % f.depth.size());
}

void BM_LookupSegmentsOffice0(benchmark::State& state) {
  const Frames* f = office0();
  if (!f) return state.SkipWithError("replica-office0-sem is absent");
  cv::Mat ids;
  withFullMap(state, *f, [&](const fa::map::OccupancyMap& m, std::size_t i) { m.lookupSegments(f->depth[i], f->cam, f->T_WC[i], ids); });
  state.SetLabel("1200x680 id lookup");
}
BENCHMARK(BM_LookupSegmentsOffice0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_RenderSynthetic640(benchmark::State& state) {
  const Frames& f = synthetic();
  fa::map::RenderOutput out;
  withFullMap(state, f, [&](const fa::map::OccupancyMap& m, std::size_t i) { m.render(f.cam, f.T_WC[i], out); });
  state.SetLabel("640x480 ray cast: depth, normals, colour, ids");
}
BENCHMARK(BM_RenderSynthetic640)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same views with every ray marched from the near plane (render's reference).
void BM_RenderReferenceSynthetic640(benchmark::State& state) {
  const Frames& f = synthetic();
  fa::map::RenderOutput out;
  withFullMap(state, f, [&](const fa::map::OccupancyMap& m, std::size_t i) { m.renderReference(f.cam, f.T_WC[i], out); });
  state.SetLabel("640x480 ray cast from the near plane");
}
BENCHMARK(BM_RenderReferenceSynthetic640)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// Office0's map (81 frames) rendered at 640x480 from its own poses.
void BM_RenderOffice0At640(benchmark::State& state) {
  const Frames* f = office0();
  if (!f) return state.SkipWithError("replica-office0-sem is absent");
  const fa::PinholeCamera cam = f->cam.resized(640, 480);
  fa::map::RenderOutput out;
  withFullMap(state, *f, [&](const fa::map::OccupancyMap& m, std::size_t i) { m.render(cam, f->T_WC[i], out); });
  state.SetLabel("office0 map, 640x480 ray cast");
}
BENCHMARK(BM_RenderOffice0At640)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
