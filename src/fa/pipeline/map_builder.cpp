#include "fa/pipeline/map_builder.hpp"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/features/encoders.hpp"
#include "fa/map/mesher.hpp"
#include "fa/pipeline/inference_worker.hpp"
#include "fa/segments/segmenters.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::pipeline {

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

namespace {

class Stopwatch {
 public:
  Stopwatch() : t0_(std::chrono::steady_clock::now()) {}
  /// Milliseconds since the last lap (or construction).
  double lap() {
    const auto t = std::chrono::steady_clock::now();
    const double ms = std::chrono::duration<double, std::milli>(t - t0_).count();
    t0_ = t;
    return ms;
  }

 private:
  std::chrono::steady_clock::time_point t0_;
};

}  // namespace

void PipelineConfig::validate() const {
  if (mode != "sequential" && mode != "online")
    throw std::invalid_argument(fmt::format("pipeline.mode must be sequential or online, not '{}'", mode));
  if (!(speed > 0)) throw std::invalid_argument("pipeline.speed must be positive");
  if (!(depth_rate_hz > 0)) throw std::invalid_argument("pipeline.depth_rate_hz must be positive");
}

const submap::Submap& MapBuildResult::single() const {
  if (submaps.size() != 1)
    throw std::logic_error(fmt::format("MapBuildResult: a map of {} submaps has no single map; use its submaps", submaps.size()));
  return submaps.submap(0);
}

MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts,
                        const SemanticConfig& sem) {
  const bool gt_ids = opts.segmenter == "gt", no_ids = opts.segmenter == "none";
  const bool tracked = !gt_ids && !no_ids;
  const bool anchored = bool(opts.pose_source);
  // Settings first, before any model loads.
  const PipelineConfig& pipe = sem.pipeline;
  pipe.validate();
  opts.submap.validate();
  const bool online = pipe.mode == "online";
  if (online && !tracked)
    throw std::invalid_argument("pipeline.mode=online runs the networks in their own thread: it needs a segmenter other than gt or none");
  if (online && anchored)
    throw std::invalid_argument("pipeline.mode=online replays recorded poses: use pipeline.mode=sequential with SLAM poses");
  if (anchored && opts.dense_baseline)
    throw std::invalid_argument("the dense per-voxel baseline is built on a monolithic map: use dataset or file poses");
  if (gt_ids && !ds.hasInstances())
    throw std::invalid_argument(fmt::format("segmenter 'gt' needs a dataset with instance images ({} has none)", ds.format()));
  const auto gt = dataset::openGroundTruth(ds);
  std::unique_ptr<segments::Segmenter> segmenter;
  if (tracked) segmenter = segments::makeSegmenter(opts.segmenter, sem.sim_segmenter, sem.graph_segmenter, gt ? &gt->tables() : nullptr,
                                                          sem.efficientsam);
  const auto encoder = features::makeImageEncoder(opts.encoder, sem.sim_encoder, gt ? &gt->tables() : nullptr, sem.clip);
  if (encoder->dim() > 0 && no_ids)
    throw std::invalid_argument("an image encoder needs segments: choose a segmenter other than 'none'");
  MapBuildResult r;
  submap::SubmapConfig submap_cfg = opts.submap;
  if (!anchored) submap_cfg.enabled = false;  // no keyframes to anchor submaps to: one map in W
  r.submaps = submap::SubmapManager(submap_cfg, cfg, encoder->dim(), sem.fusion);
  r.keyframe_anchored = anchored;
  if (!anchored)  // the monolithic map exists from the start, anchored at W, even with no frame
    r.submaps.addSubmap(0, Transform::Identity(), map::OccupancyMap(cfg), features::SegmentTable(encoder->dim(), sem.fusion));
  r.segmenter = opts.segmenter;
  r.encoder = opts.encoder;
  if (opts.dense_baseline) {
    if (encoder->dim() == 0) throw std::invalid_argument("the dense baseline needs an image encoder");
    r.dense = std::make_unique<features::DenseFeatureMap>(encoder->dim(), cfg.voxel_size, opts.dense);
  }
  segments::SegmentTracker tracker(sem.tracking);
  const std::size_t every = std::max<std::size_t>(1, opts.every);
  std::size_t total = (ds.size() + every - 1) / every;
  if (opts.max_frames) total = std::min(total, opts.max_frames);
  Progress bar("map", total);
  // Per-frame buffers, kept across frames.
  RgbdFrame frame;
  dataset::FrameLabels labels;
  cv::Mat ids, map_ids;
  segments::MaskSet masks;
  features::PatchFeatures patches;
  Vec3 down_sum = Vec3::Zero();
  const bool need_labels = (segmenter && segmenter->needsGroundTruth()) || encoder->needsGroundTruth();
  if (need_labels && !gt)
    throw std::invalid_argument(fmt::format("the sim backends read ground-truth labels, and {} has none: use --segmenter graph "
                                            "--encoder none on data without labels",
                                            ds.root().string()));
  auto& T = r.timing_ms;
  const int geometry_every = std::max(1, sem.fusion.geometry_every);
  // Where a frame goes: its pose, keyframe and keyframe pose (monolithic: keyframe 0 at W).
  struct Placement {
    Transform T_WC = Transform::Identity();
    std::uint64_t keyframe_id = 0;
    Transform T_WK = Transform::Identity();
  };
  auto submapInput = [&](const cv::Mat& depth, const cv::Mat* colour, const cv::Mat* frame_ids, const Placement& p) {
    return submap::SubmapInput::registered(depth, opts.colour ? colour : nullptr, frame_ids, ds.camera(), p.T_WC, p.keyframe_id,
                                           p.T_WK);
  };
  // The submap chosen for the frame in flight before its id lookup (the rule ran then).
  std::optional<submap::FrameResult> selected;
  // Step 5: depth, colour (unless disabled) and ids (or none) into the submap the rule picks,
  // timed under `key`.
  auto integrateFrame = [&](const cv::Mat& depth, const cv::Mat& colour, const cv::Mat* frame_ids, const Placement& p,
                            const char* key) {
    Stopwatch sw;
    const auto in = submapInput(depth, &colour, frame_ids, p);
    auto fr = selected ? *selected : r.submaps.select(in);
    selected.reset();
    r.submaps.integrateSelected(in, fr);
    r.stats.push_back(fr.stats);
    T[key].push_back(sw.lap());
    r.last_T_WC = p.T_WC;
    ++r.frames;
  };

  // Steps 3-5 for a frame whose masks (and features) are ready: track against the ids looked
  // up before, fuse, integrate depth, colour and ids.
  auto integrateSemantic = [&](const cv::Mat& depth, const cv::Mat& colour, const Placement& p, const cv::Mat& looked_up,
                               const segments::MaskSet& frame_masks, const features::PatchFeatures& frame_patches,
                               std::size_t i) {
    Stopwatch sw;
    const auto ts = tracker.track(frame_masks, depth, looked_up, r.submaps.nextSegmentId(), ids);
    T["track"].push_back(sw.lap());
    r.masks += std::size_t(ts.masks_kept);
    r.new_ids += std::size_t(ts.new_ids);
    r.submaps.fuseSegments(ids, frame_patches, int(i));  // with dim 0: pixel counts only
    T["fuse"].push_back(sw.lap());
    integrateFrame(depth, colour, &ids, p, "integrate");
    sw.lap();
    if ((r.frames_semantic + 1) % std::size_t(geometry_every) == 0) {
      r.submaps.updateSegmentGeometry();
      T["geometry"].push_back(sw.lap());
    }
    if (r.dense) {
      r.dense->fuse(depth, ds.camera(), p.T_WC, frame_patches, r.submaps.submap(0).map);
      T["dense_fuse"].push_back(sw.lap());
    }
    ++r.frames_semantic;
  };

  std::unique_ptr<InferenceWorker> worker;
  using Clock = std::chrono::steady_clock;
  const auto t_start = Clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(Clock::now() - t_start).count(); };
  double last_depth_only_s = -1e300, first_timestamp = 0;
  if (online) worker = std::make_unique<InferenceWorker>(*segmenter, *encoder);
  // Online: the networks' result, when ready, goes through steps 3-5 in this thread.
  auto collect = [&](bool wait) {
    if (!worker || worker->idle() || (!wait && !worker->finished())) return;
    InferenceWorker::Job& job = worker->take();
    T["segment"].push_back(job.segment_ms);
    if (encoder->dim() > 0) T["encode"].push_back(job.encode_ms);
    T["inference_latency"].push_back((seconds() - job.submitted_s) * 1e3);
    integrateSemantic(job.depth, job.colour, Placement{job.T_KC}, job.map_ids, job.masks, job.patches, job.index);
    worker->release();
  };

  if (online && total > 0) first_timestamp = ds.timestamp(0);
  // Replay: frame k arrives (timestamp - first timestamp) / speed after the start.
  auto arrival = [&](std::size_t k) { return (ds.timestamp(k * every) - first_timestamp) / pipe.speed; };
  for (std::size_t k = 0; k < total; ++k) {
    const std::size_t i = k * every;
    if (online) {
      // Behind the clock (the next frame has arrived already): this one is dropped unread,
      // as a sensor driver drops a stale frame; its pose is kept.
      if (k + 1 < total && seconds() >= arrival(k + 1)) {
        collect(false);
        if (const auto T = opts.poses.empty() ? ds.pose(i) : (i < opts.poses.size() ? opts.poses[i] : std::nullopt)) {
          r.poses_T_WC.push_back(*T);
          ++r.frames_not_integrated;
        } else {
          ++r.skipped_no_pose;
        }
        continue;
      }
      while (seconds() < arrival(k)) {
        collect(false);
        std::this_thread::sleep_for(std::chrono::microseconds(500));
      }
    }
    ds.load(i, frame);
    Placement place;
    if (anchored) {
      FramePose fp = opts.pose_source(i, frame);
      if (!fp.updated.empty()) {
        // The SLAM moved keyframes: their submaps move with them before this frame goes in.
        r.submaps.updateKeyframePoses(fp.updated);
        ++r.pose_updates;
      }
      frame.T_WC = fp.T_WC;
      place.keyframe_id = fp.keyframe_id;
      place.T_WK = fp.T_WK;
    } else if (!opts.poses.empty()) {
      frame.T_WC = i < opts.poses.size() ? opts.poses[i] : std::nullopt;
    }
    if (!frame.T_WC) {
      ++r.skipped_no_pose;
      if (opts.progress) bar.update(k + 1);
      continue;
    }
    place.T_WC = *frame.T_WC;
    r.poses_T_WC.push_back(place.T_WC);
    down_sum += place.T_WC.linear().col(1);  // camera y points down in OpenCV axes
    if (online) {
      collect(false);
      if (worker->idle()) {
        // Hand the newest frame to the networks, with the map's ids as they are now.
        InferenceWorker::Job& job = worker->slot();
        Stopwatch sw;
        r.submaps.lookupSegments(frame.depth, ds.camera(), place.T_WC, job.map_ids);
        T["render_ids"].push_back(sw.lap());
        frame.colour.copyTo(job.colour);
        frame.depth.copyTo(job.depth);
        job.has_labels = need_labels;
        if (need_labels) gt->load(i, job.labels);
        job.index = i;
        job.T_KC = place.T_WC;  // monolithic: K = W
        job.submitted_s = seconds();
        worker->submit();
      } else if (seconds() - last_depth_only_s >= 1.0 / pipe.depth_rate_hz) {
        // The networks are busy: geometry (and colour) goes in without segments.
        integrateFrame(frame.depth, frame.colour, nullptr, place, "integrate_depth_only");
        last_depth_only_s = seconds();
        ++r.frames_depth_only;
      } else {
        ++r.frames_not_integrated;
      }
      if (opts.progress) bar.update(k + 1);
      continue;
    }
    if (need_labels) gt->load(i, labels);
    if (tracked) {
      Stopwatch sw;
      // The submap this frame goes into is chosen first: its ids are the ones tracked against.
      selected = r.submaps.select(submapInput(frame.depth, nullptr, nullptr, place));
      r.submaps.lookupSegments(frame.depth, ds.camera(), place.T_WC, map_ids);
      T["render_ids"].push_back(sw.lap());
      segments::SegmenterInput sin{&frame.colour, &frame.depth, need_labels ? &labels : nullptr, i};
      segmenter->segment(sin, masks);
      T["segment"].push_back(sw.lap());
      if (encoder->dim() > 0) {
        features::EncoderInput ein{&frame.colour, &frame.depth, need_labels ? &labels : nullptr, i};
        encoder->encode(ein, patches);
        T["encode"].push_back(sw.lap());
      }
      integrateSemantic(frame.depth, frame.colour, place, map_ids, masks, patches, i);
    } else {
      if (gt_ids) ids = ds.loadInstances(i);
      integrateFrame(frame.depth, frame.colour, gt_ids ? &ids : nullptr, place, "integrate");
      if (r.dense) {
        Stopwatch sw;
        r.dense->fuse(frame.depth, ds.camera(), place.T_WC, patches, r.submaps.submap(0).map);
        T["dense_fuse"].push_back(sw.lap());
      }
      if (gt_ids) ++r.frames_semantic;
    }
    if (opts.progress) bar.update(k + 1);
  }
  collect(true);  // the last frame the networks took
  worker.reset();
  if (opts.progress) bar.finish();
  // The dataset's instance ids are the segments: a table of ids (no features) per submap.
  if (gt_ids) r.submaps.insertMapSegments();
  r.submaps.updateSegmentGeometry(true);
  if (down_sum.norm() > 0) r.up_W = -down_sum.normalized();
  return r;
}

}  // namespace fa::pipeline

namespace fa::pipeline {

namespace {
/// A stable, distinct colour per segment id (for pictures).
cv::Vec3b idColour(std::uint32_t id) {
  std::uint64_t h = id * 0x9E3779B97F4A7C15ULL;
  h ^= h >> 29;
  return {std::uint8_t(64 + (h & 0xBF)), std::uint8_t(64 + ((h >> 8) & 0xBF)), std::uint8_t(64 + ((h >> 16) & 0xBF))};
}
}  // namespace

MapOutputs writeMapOutputs(const MapBuildResult& r, const dataset::Dataset& ds, const std::filesystem::path& out,
                           const nlohmann::json& extra) {
  std::filesystem::create_directories(out);
  const auto& cfg = r.submaps.mapConfig();
  const bool as_submaps = r.keyframe_anchored;
  // The other layout's files of an earlier run into this folder would be read instead (or
  // beside) this map: removed once this map is written.
  std::error_code ec;
  if (as_submaps) {
    r.submaps.save(out);
    for (const char* f : {"map.famap", "segments.fasegs"}) std::filesystem::remove(out / f, ec);
  } else {
    r.map().save(out / "map.famap");
    r.segments().save(out / "segments.fasegs");
    std::filesystem::remove(out / "submaps.json", ec);
    std::filesystem::remove_all(out / "submaps", ec);
  }
  const auto mesh = r.submaps.mesh();
  map::writeMeshPly(mesh, out / "mesh.ply");
  viz::writeMeshOverviewPng(mesh, r.up_W, out / "mesh.png");
  MapOutputs o;
  o.mesh_vertices = mesh.vertices_K.size();
  o.mesh_triangles = mesh.triangles.size();
  o.integrate_ms_median = median(r.timing_ms.count("integrate") ? r.timing_ms.at("integrate") : std::vector<double>{});
  if (r.frames) {
    map::RenderOutput view;
    const auto t0 = std::chrono::steady_clock::now();
    r.submaps.render(ds.camera(), r.last_T_WC, view);
    o.render_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    cv::Mat d8, dcol, seg(view.segments.size(), CV_8UC3, cv::Scalar(0, 0, 0)), both;
    view.depth.convertTo(d8, CV_8U, 255.0 / cfg.far_plane);
    cv::applyColorMap(d8, dcol, cv::COLORMAP_TURBO);
    dcol.setTo(cv::Scalar(0, 0, 0), view.depth == 0);
    for (int v = 0; v < seg.rows; ++v)
      for (int u = 0; u < seg.cols; ++u) {
        const auto id = std::uint32_t(view.segments.at<std::int32_t>(v, u));
        if (id != map::kNoId && id != map::kNotMapped) seg.at<cv::Vec3b>(v, u) = idColour(id);
      }
    cv::hconcat(std::vector<cv::Mat>{view.colour, dcol, seg}, both);
    writeImage(out / "render.png", both);
  }
  nlohmann::json j;
  j["dataset"] = ds.root().string();
  j["format"] = ds.format();
  j["segmenter"] = r.segmenter;
  j["encoder"] = r.encoder;
  j["layout"] = as_submaps ? "submaps" : "monolithic";
  j["submaps"] = r.submaps.size();
  j["submap_pose_updates"] = r.pose_updates;
  j["frames_integrated"] = r.frames;
  j["frames_without_pose"] = r.skipped_no_pose;
  j["frames_semantic"] = r.frames_semantic;
  j["frames_depth_only"] = r.frames_depth_only;
  j["frames_not_integrated"] = r.frames_not_integrated;
  j["width"] = ds.camera().width;
  j["height"] = ds.camera().height;
  j["voxel_size_m"] = cfg.voxel_size;
  j["far_plane_m"] = cfg.far_plane;
  j["threads"] = cfg.threads;
  j["integrate_ms_median"] = o.integrate_ms_median;
  for (const auto& [stage, ms] : r.timing_ms) j["timing_ms"][stage]["median"] = median(ms);
  j["render_ms"] = o.render_ms;
  j["blocks"] = r.submaps.blockCount();
  if (!as_submaps) j["nodes"] = r.map().nodeCount();
  j["map_bytes"] = r.submaps.mapBytes();
  j["segments"] = r.submaps.segmentCount();
  j["segment_table_bytes"] = r.submaps.segmentBytes();
  j["mesh_vertices"] = o.mesh_vertices;
  j["mesh_triangles"] = o.mesh_triangles;
  j["up_W"] = {r.up_W.x(), r.up_W.y(), r.up_W.z()};
  const Transform& T = r.last_T_WC;
  j["last_T_WC"] = std::vector<double>(T.matrix().data(), T.matrix().data() + 16);  // column-major 4x4
  if (extra.is_object()) j.update(extra);
  writeFileAtomic(out / "map.json", j.dump(2) + "\n");
  return o;
}

namespace {
/// A column-major 4x4 from JSON, or nullopt when the key is absent. Throws fa::InputError.
std::optional<Mat4> matrixFrom(const nlohmann::json& j, const char* key, const std::filesystem::path& file) {
  if (!j.contains(key)) return std::nullopt;
  const auto& a = j[key];
  if (!a.is_array() || a.size() != 16) throw InputError(file, fmt::format("{} must list 16 numbers", key));
  Mat4 M;
  for (int k = 0; k < 16; ++k) {
    if (!a[std::size_t(k)].is_number()) throw InputError(file, fmt::format("{} holds a non-number", key));
    M.data()[k] = a[std::size_t(k)].get<double>();
  }
  if (!M.allFinite()) throw InputError(file, fmt::format("{} is not finite", key));
  return M;
}
}  // namespace

LoadedMap loadMapFolder(const std::filesystem::path& dir_or_file) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::is_directory(dir_or_file) ? dir_or_file : dir_or_file.parent_path();
  LoadedMap out;
  const bool folder = fs::is_directory(dir_or_file);
  // map.json names the layout; without it (or without the field), the files present decide.
  std::string layout;
  const fs::path info = dir / "map.json";
  nlohmann::json j;
  if (fs::exists(info)) {
    std::ifstream in(info);
    j = nlohmann::json::parse(in, nullptr, false);
    if (j.is_discarded() || !j.is_object()) throw InputError(info, "not valid JSON");
    if (j.contains("layout") && j["layout"].is_string()) layout = j["layout"].get<std::string>();
  }
  if (layout.empty()) layout = folder && fs::exists(dir / "submaps.json") ? "submaps" : "monolithic";
  if (folder && layout == "submaps") {
    out.submaps = submap::SubmapManager::load(dir);
  } else {
    const fs::path map_file = folder ? dir / "map.famap" : dir_or_file;
    auto map = map::OccupancyMap::load(map_file);
    // A map.famap named alone may come without its table (a map without segments); a map
    // folder must have it.
    const fs::path seg_file = dir / "segments.fasegs";
    if (folder && !fs::exists(seg_file)) throw InputError(seg_file, "missing: the map folder's segment table");
    auto table = fs::exists(seg_file) ? features::SegmentTable::load(seg_file) : features::SegmentTable();
    submap::SubmapConfig mono;
    mono.enabled = false;
    out.submaps = submap::SubmapManager(mono, map.config(), table.dim(), table.config());
    out.submaps.addSubmap(0, Transform::Identity(), std::move(map), std::move(table));
  }
  if (j.is_object()) {
    // up_K / last_T_KC: the names before maps had submaps (K = W then).
    for (const char* key : {"up_W", "up_K"})
      if (j.contains(key) && j[key].is_array() && j[key].size() == 3) {
        for (int k = 0; k < 3; ++k)
          if (!j[key][std::size_t(k)].is_number()) throw InputError(info, fmt::format("{} holds a non-number", key));
        out.up_W = Vec3(j[key][0].get<double>(), j[key][1].get<double>(), j[key][2].get<double>());
        break;
      }
    if (j.contains("encoder") && !j["encoder"].is_string()) throw InputError(info, "encoder must be a string");
    out.encoder = j.value("encoder", "");
    if (auto M = matrixFrom(j, "last_T_WC", info)) out.last_T_WC = fromMatrix(*M);
    else if (auto M2 = matrixFrom(j, "last_T_KC", info)) out.last_T_WC = fromMatrix(*M2);
    out.S_gt_W = matrixFrom(j, "S_gt_W", info);
  }
  return out;
}

}  // namespace fa::pipeline
