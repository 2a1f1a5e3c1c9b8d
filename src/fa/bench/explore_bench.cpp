#include "fa/bench/explore_bench.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <numeric>
#include <thread>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"

namespace fa::bench {

using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

struct Job {
  std::string planner, query;  // query empty: the geometric planners score every query
  std::uint64_t seed = 1;
  fs::path dir;
};

std::string shellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double x = p * double(v.size() - 1);
  const std::size_t i = std::size_t(std::floor(x));
  const double f = x - double(i);
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

json bands(const std::vector<double>& v) {
  if (v.empty()) return {{"p10", nullptr}, {"median", nullptr}, {"p90", nullptr}, {"n", 0}};
  return {{"p10", percentile(v, 0.1)}, {"median", percentile(v, 0.5)}, {"p90", percentile(v, 0.9)}, {"n", v.size()}};
}

json readJson(const fs::path& f) {
  std::ifstream in(f);
  if (!in) throw InputError(f, "cannot be read");
  try {
    return json::parse(in);
  } catch (const json::exception& e) {
    throw InputError(f, fmt::format("not valid JSON ({})", e.what()));
  }
}

const std::vector<std::string> kPlanners{"semantic", "geometric", "nearest-frontier"};
const cv::Scalar kColour[3] = {cv::Scalar(40, 40, 220), cv::Scalar(200, 120, 30), cv::Scalar(60, 160, 60)};

}  // namespace

json runExploreBench(const ExploreBenchOptions& o) {
  std::vector<Job> jobs;
  for (int r = 0; r < o.runs; ++r) {
    const std::uint64_t seed = o.seed0 + std::uint64_t(r);
    for (const auto& q : o.queries) jobs.push_back({"semantic", q, seed, o.out / "runs" / fmt::format("semantic-{}-{}", q, seed)});
    jobs.push_back({"geometric", "", seed, o.out / "runs" / fmt::format("geometric-{}", seed)});
  }
  for (int r = 0; r < o.nf_runs; ++r) {
    const std::uint64_t seed = o.seed0 + std::uint64_t(r);
    jobs.push_back({"nearest-frontier", "", seed, o.out / "runs" / fmt::format("nearest-frontier-{}", seed)});
  }
  fs::create_directories(o.out / "runs");
  std::atomic<std::size_t> next{0}, done{0};
  std::mutex print;
  std::vector<std::string> failures;
  const auto t0 = std::chrono::steady_clock::now();
  auto worker = [&] {
    for (std::size_t k; (k = next++) < jobs.size();) {
      const Job& j = jobs[k];
      if (fs::exists(j.dir / "explore.json")) {
        ++done;
        continue;
      }
      std::string cmd = fmt::format("{} explore {} --out {} --minutes {} --seed {} --planner {} --poses {} --no-map -q",
                                    shellQuote(o.exe.string()), shellQuote(o.scene.string()), shellQuote(j.dir.string()), o.minutes,
                                    j.seed, j.planner, shellQuote(o.poses));
      if (!j.query.empty()) {
        cmd += " --query " + shellQuote(j.query);
        for (const auto& q : o.queries)
          if (q != j.query) cmd += " --score " + shellQuote(q);
      } else {
        for (const auto& q : o.queries) cmd += " --score " + shellQuote(q);
      }
      for (const auto& a : o.extra_args) cmd += " " + shellQuote(a);
      cmd += " > " + shellQuote((j.dir.string() + ".log")) + " 2>&1";
      const auto s0 = std::chrono::steady_clock::now();
      const int rc = std::system(cmd.c_str());
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - s0).count();
      const std::size_t n = ++done;
      std::lock_guard<std::mutex> lock(print);
      if (rc != 0) failures.push_back(fmt::format("{} (exit {}, see {}.log)", j.dir.filename().string(), rc, j.dir.string()));
      if (o.progress) {
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        fmt::print(stderr, "bench explore: [{}/{}] {} {} seed {}: {} in {:.0f} s (elapsed {:.0f} s, ETA {:.0f} s)\n", n, jobs.size(), j.planner,
                   j.query.empty() ? "(all targets)" : j.query, j.seed, rc == 0 ? "done" : "FAILED", s, el,
                   el / double(n) * double(jobs.size() - n));
      }
    }
  };
  std::vector<std::thread> pool;
  for (int i = 0; i < std::max(1, o.jobs); ++i) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  json summary = summariseExploreRuns(o.out, o.queries);
  summary["failed_runs"] = failures;
  summary["scene"] = o.scene.string();
  summary["minutes"] = o.minutes;
  summary["jobs"] = o.jobs;
  summary["poses"] = o.poses;
  writeFileAtomic(o.out / "bench_explore.json", summary.dump(1) + "\n");
  plotExploreBench(summary, o.out);
  // One run's picture a person reads at a glance: the first semantic run's top-down map.
  for (const auto& j : jobs)
    if (j.planner == "semantic" && fs::exists(j.dir / "topdown.png")) {
      fs::copy_file(j.dir / "topdown.png", o.out / "topdown.png", fs::copy_options::overwrite_existing);
      break;
    }
  return summary;
}

json summariseExploreRuns(const fs::path& out, const std::vector<std::string>& queries) {
  json runs = json::array();
  std::vector<fs::path> files;
  if (fs::exists(out / "runs"))
    for (const auto& e : fs::directory_iterator(out / "runs"))
      if (e.is_directory() && fs::exists(e.path() / "explore.json")) files.push_back(e.path() / "explore.json");
  std::sort(files.begin(), files.end());
  json s;
  s["queries"] = queries;
  // per planner (the semantic planner per query) -> target -> metric -> values
  std::map<std::string, std::map<std::string, std::map<std::string, std::vector<double>>>> t;
  std::map<std::string, std::map<std::string, std::vector<double>>> p;
  std::map<std::string, std::vector<json>> volume;
  for (const auto& f : files) {
    const json r = readJson(f);
    const std::string planner = r.value("planner", "?");
    std::string queried;
    for (const auto& tg : r["targets"])
      if (tg.value("queried", false)) queried = tg["query"];
    const std::string key = planner == "semantic" ? "semantic:" + queried : planner;
    for (const auto& tg : r["targets"]) {
      const std::string q = tg["query"];
      if (planner == "semantic" && q != queried) continue;  // a semantic run is scored on its query
      auto& m = t[planner][q];
      if (!tg["completeness"].is_null()) m["completeness"].push_back(tg["completeness"]);
      if (!tg["rmse_m"].is_null()) m["rmse_m"].push_back(tg["rmse_m"]);
      // never seen: the mission length (a censored time), so medians stay comparable
      m["first_seen_s"].push_back(tg["first_seen_s"].is_null() ? r["sim_s"].get<double>() : tg["first_seen_s"].get<double>());
      m["seen"].push_back(tg["first_seen_s"].is_null() ? 0 : 1);
    }
    auto& pm = p[key];
    for (const char* k : {"explored_m3", "coverage", "path_m", "collisions", "min_clearance_m", "wall_s", "sim_s", "realtime_factor",
                          "peak_rss_bytes"})
      if (r.contains(k) && !r[k].is_null()) pm[k].push_back(r[k].get<double>());
    if (!r["time_to_90_coverage_s"].is_null()) pm["time_to_90_coverage_s"].push_back(r["time_to_90_coverage_s"]);
    if (r.contains("slam")) {  // the SLAM in the loop: its accuracy and losses per run
      if (!r["slam"]["ate_rmse_m"].is_null()) pm["ate_rmse_m"].push_back(r["slam"]["ate_rmse_m"]);
      pm["frames_lost"].push_back(r["slam"].value("frames_lost", 0.0));
      pm["submaps"].push_back(r["slam"].value("submaps", 0.0));
    }
    for (const char* k : {"planning_ms", "frontier_ms"})
      for (const char* q : {"median", "p90"})
        if (!r[k][q].is_null()) pm[std::string(k) + "_" + q].push_back(r[k][q]);
    volume[planner].push_back(r["volume_over_time"]);
    runs.push_back({{"dir", f.parent_path().filename().string()}, {"planner", planner}, {"query", queried}, {"seed", r["seed"]},
                    {"explored_m3", r["explored_m3"]}, {"coverage", r["coverage"]}, {"collisions", r["collisions"]},
                    {"min_clearance_m", r["min_clearance_m"]}, {"targets", r["targets"]}, {"end", r["end"]}});
  }
  for (auto& [planner, per] : t)
    for (auto& [q, m] : per)
      for (auto& [k, v] : m) s["targets"][planner][q][k] = k == "seen" ? json(std::accumulate(v.begin(), v.end(), 0.0)) : bands(v);
  for (auto& [key, m] : p)
    for (auto& [k, v] : m) s["planners"][key][k] = k == "collisions" ? json(std::accumulate(v.begin(), v.end(), 0.0)) : bands(v);
  // Explored volume over time: per planner, percentiles at every stats sample time.
  for (auto& [planner, series] : volume) {
    std::map<long, std::vector<double>> at;
    for (const auto& sr : series)
      for (const auto& e : sr) at[std::lround(e["t_s"].get<double>())].push_back(e["explored_m3"]);
    json curve = json::array();
    for (auto& [ts, v] : at) curve.push_back({{"t_s", ts}, {"p10", percentile(v, 0.1)}, {"median", percentile(v, 0.5)}, {"p90", percentile(v, 0.9)}, {"n", v.size()}});
    s["volume_over_time"][planner] = curve;
  }
  s["runs"] = runs;
  return s;
}

namespace {

struct Axes {
  cv::Rect r;
  double x0, x1, y0, y1;
  cv::Point at(double x, double y) const {
    return {r.x + int((x - x0) / (x1 - x0) * r.width), r.y + r.height - int((y - y0) / (y1 - y0) * r.height)};
  }
};

void frame(cv::Mat& img, const Axes& a, const std::string& title, const std::string& ylabel, int yticks) {
  cv::rectangle(img, a.r, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, title, {a.r.x, a.r.y - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, ylabel, {a.r.x - 55, a.r.y - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(60, 60, 60), 1);
  for (int k = 0; k <= yticks; ++k) {
    const double y = a.y0 + (a.y1 - a.y0) * k / yticks;
    const cv::Point p = a.at(a.x0, y);
    cv::line(img, p, p + cv::Point(-4, 0), cv::Scalar(0, 0, 0), 1);
    cv::line(img, p, a.at(a.x1, y), cv::Scalar(225, 225, 225), 1);
    cv::putText(img, fmt::format("{:.3g}", y), p + cv::Point(-48, 4), cv::FONT_HERSHEY_SIMPLEX, 0.38, cv::Scalar(0, 0, 0), 1);
  }
}

}  // namespace

namespace {
/// j[k], or null where j is no object or has no k (missing metrics: a target never seen).
const json& field(const json& j, const std::string& k) {
  static const json null;
  return j.is_object() && j.contains(k) ? j[k] : null;
}
const json& field(const json& j, std::initializer_list<std::string> path) {
  const json* p = &j;
  for (const auto& k : path) p = &field(*p, k);
  return *p;
}
}  // namespace

void plotExploreBench(const json& s, const fs::path& out) {
  // targets.png: per query, completeness and RMSE; per planner a bar at the median and a
  // whisker from the 10th to the 90th percentile.
  const auto queries = s["queries"].get<std::vector<std::string>>();
  const int pw = 300, ph = 220, mx = 80, my = 50;
  cv::Mat img(my + 2 * (ph + my) + 30, mx + int(queries.size()) * (pw + mx), CV_8UC3, cv::Scalar(255, 255, 255));
  for (std::size_t qi = 0; qi < queries.size(); ++qi) {
    for (int row = 0; row < 2; ++row) {
      const std::string metric = row == 0 ? "completeness" : "rmse_m";
      double ymax = row == 0 ? 100 : 0.0;
      if (row == 1) {
        for (const auto& pl : kPlanners) {
          const json& p90 = field(s, {"targets", pl, queries[qi], metric, "p90"});
          if (p90.is_number()) ymax = std::max(ymax, p90.get<double>());
        }
        ymax = ymax > 0 ? ymax * 1.2 : 0.05;
      }
      Axes a{cv::Rect(mx + int(qi) * (pw + mx), my + row * (ph + my), pw, ph), 0, 3, 0, ymax};
      frame(img, a, fmt::format("'{}': {}", queries[qi], row == 0 ? "completeness (%)" : "accuracy RMSE (m)"), "", 5);
      for (int k = 0; k < 3; ++k) {
        const auto& pl = kPlanners[std::size_t(k)];
        const cv::Point lab = a.at(k + 0.15, 0) + cv::Point(0, 16);
        cv::putText(img, pl == "nearest-frontier" ? "nearest" : pl, lab, cv::FONT_HERSHEY_SIMPLEX, 0.4, kColour[k], 1);
        const json& b = field(s, {"targets", pl, queries[qi], metric});
        if (!field(b, "median").is_number() || !field(b, "p10").is_number() || !field(b, "p90").is_number()) continue;
        const double med = b["median"], lo = b["p10"], hi = b["p90"];
        cv::rectangle(img, a.at(k + 0.25, 0), a.at(k + 0.75, med), kColour[k], cv::FILLED);
        cv::line(img, a.at(k + 0.5, lo), a.at(k + 0.5, hi), cv::Scalar(0, 0, 0), 2);
        cv::line(img, a.at(k + 0.4, lo), a.at(k + 0.6, lo), cv::Scalar(0, 0, 0), 2);
        cv::line(img, a.at(k + 0.4, hi), a.at(k + 0.6, hi), cv::Scalar(0, 0, 0), 2);
        cv::putText(img, fmt::format("n={}", b["n"].get<int>()), a.at(k + 0.3, med) + cv::Point(0, -6), cv::FONT_HERSHEY_SIMPLEX, 0.35,
                    cv::Scalar(0, 0, 0), 1);
      }
    }
  }
  cv::putText(img, "bars: median over runs; whiskers: 10th-90th percentile (semantic: runs querying that target)",
              {10, img.rows - 10}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  writeImage(out / "targets.png", img);

  // volume.png: explored volume over time per planner, median with a 10th-90th band.
  double tmax = 1, vmax = 1;
  for (const auto& [pl, curve] : field(s, "volume_over_time").items())
    for (const auto& e : curve) tmax = std::max(tmax, e["t_s"].get<double>()), vmax = std::max(vmax, e["p90"].get<double>());
  cv::Mat v(420, 640, CV_8UC3, cv::Scalar(255, 255, 255));
  Axes a{cv::Rect(80, 40, 520, 320), 0, tmax, 0, vmax * 1.1};
  frame(v, a, "explored volume (m3) over sim time (s): median, 10-90th pct band", "", 5);
  for (int k = 0; k <= 5; ++k) {
    const double t = tmax * k / 5;
    cv::putText(v, fmt::format("{:.0f}", t), a.at(t, 0) + cv::Point(-10, 16), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  }
  for (int k = 0; k < 3; ++k) {
    const auto& pl = kPlanners[std::size_t(k)];
    const json& curve = field(s, {"volume_over_time", pl});
    if (!curve.is_array()) continue;
    std::vector<cv::Point> band, line;
    for (const auto& e : curve) band.push_back(a.at(e["t_s"].get<double>(), e["p90"].get<double>()));
    for (auto it = curve.rbegin(); it != curve.rend(); ++it) band.push_back(a.at((*it)["t_s"].get<double>(), (*it)["p10"].get<double>()));
    for (const auto& e : curve) line.push_back(a.at(e["t_s"].get<double>(), e["median"].get<double>()));
    cv::Mat overlay = v.clone();
    if (band.size() >= 3) cv::fillPoly(overlay, std::vector<std::vector<cv::Point>>{band}, kColour[k]);
    cv::addWeighted(overlay, 0.25, v, 0.75, 0, v);
    cv::polylines(v, std::vector<std::vector<cv::Point>>{line}, false, kColour[k], 2);
    cv::putText(v, pl, {100, 70 + 18 * k}, cv::FONT_HERSHEY_SIMPLEX, 0.5, kColour[k], 2);
  }
  writeImage(out / "volume.png", v);
}

}  // namespace fa::bench
