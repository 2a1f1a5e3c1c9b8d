// fa serve MAP_DIR [--listen ADDR:PORT]: the operator service on a saved map (the JSON API,
// the browser viewer). fa map / fa explore --serve run the same service on the live map.
#include <csignal>
#include <cstdio>
#include <filesystem>

#include <fmt/format.h>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/features/encoders.hpp"
#include "fa/pipeline/map_folder.hpp"
#include "fa/serve/foxglove_bridge.hpp"
#include "fa/serve/http_server.hpp"
#include "fa/serve/map_service.hpp"

namespace fa::app {

std::string viewerDir(const std::string& configured) {
  if (!configured.empty()) {
    if (!std::filesystem::is_directory(configured)) throw InputError(configured, "serve.static_dir: no such folder");
    return configured;
  }
  for (const auto& p : {std::filesystem::path(FA_VIEWER_BUILD_DIR), std::filesystem::path(FA_VIEWER_INSTALL_DIR)})
    if (std::filesystem::exists(p / "index.html")) return p.string();
  return {};
}

int waitForSignal() {
  // The server's threads run; this one waits for Ctrl-C or a TERM, then the caller stops it.
  const sigset_t set = serve::stopSignals();
  int sig = 0;
  sigwait(&set, &sig);
  return sig;
}

void blockStopSignals() {
  // Before any thread starts, so every thread inherits the mask and sigwait() receives them.
  const sigset_t set = serve::stopSignals();
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
}

LiveService::LiveService(Settings& s, const std::string& encoder, features::ClipConfig clip) : settings_(s) {
  s.serve.validate();
  cache_ = std::make_shared<serve::MeshCache>();
  std::unique_ptr<features::TextEncoder> text;
  if (encoder != "none") text = features::makeTextEncoder(encoder, s.semantic.sim_encoder, nullptr, clip);
  service_ = std::make_unique<serve::MapService>(s.serve, [this] {
    std::lock_guard lock(mutex_);
    return latest_;
  }, std::move(text), std::vector<std::string>{}, s.query, cache_);
  service_->setStatusExtra([this]() -> nlohmann::json {
    std::lock_guard lock(mutex_);
    nlohmann::json j = status_;
    if (!events_.empty()) j["events"] = events_;
    return j;
  });
  bridge_ = std::make_unique<serve::FoxgloveBridge>(s.serve, *service_, [this] {
    std::lock_guard lock(mutex_);
    return latest_;
  });
  service_->setQueryListener([b = bridge_.get()](const nlohmann::json& j) { b->onQuery(j); });
  service_->setStreamStats([b = bridge_.get()] { return b->stats(); });
  server_ = std::make_unique<serve::HttpServer>(s.serve, [this](const serve::Request& r) { return service_->handle(r); },
                                                viewerDir(s.serve.static_dir), bridge_->handler());
  server_->start();
  bridge_->start();
  std::fprintf(stderr, "serve: the live map at %s\n", server_->url().c_str());
}

LiveService::~LiveService() {
  bridge_->stop();
  server_->stop();
}

std::function<void(pipeline::SemanticMapper*)> LiveService::hook() {
  return [this](pipeline::SemanticMapper* m) {
    if (!m) return;
    m->setPublishListener([this](const std::shared_ptr<const pipeline::MapSnapshot>& snap) {
      cache_->onSnapshot(snap);  // merges the change list; meshing happens when a client asks
      std::lock_guard lock(mutex_);
      latest_ = snap;
    });
  };
}

void LiveService::setStatus(nlohmann::json j) {
  std::lock_guard lock(mutex_);
  status_ = std::move(j);
}

void LiveService::setMission(serve::MissionCommands m) { service_->setMission(std::move(m)); }

void LiveService::onEvent(const nlohmann::json& e) {
  {
    std::lock_guard lock(mutex_);
    events_.push_back(e);
    if (events_.size() > 32) events_.erase(events_.begin());
  }
  bridge_->onEvent(e);
}

void LiveService::serveUntilSignal() {
  blockStopSignals();
  std::fprintf(stderr, "serve: done; still serving the map at %s (Ctrl-C stops)\n", server_->url().c_str());
  std::fflush(stderr);
  const int sig = waitForSignal();
  std::fprintf(stderr, "serve: signal %d: stopping\n", sig);
  bridge_->stop();
  server_->stop();
}

namespace {

struct ServeOptions {
  ConfigOptions cfg;
  std::string map;
};

void runServe(Settings& s, const ServeOptions& o) {
  resolveConfig(s, o.cfg, "");
  printConfig(s, o.cfg);
  s.serve.validate();
  s.query.validate();
  auto m = pipeline::loadMapFolder(o.map);
  if (m.submaps.featureDim() == 0) std::fprintf(stderr, "serve: %s has no features (built with --encoder none): queries will answer 400\n", o.map.c_str());
  auto text = features::makeTextEncoder(m.encoder.empty() ? "sim" : m.encoder, s.semantic.sim_encoder, nullptr, s.semantic.clip);
  const auto snap = serve::snapshotOf(std::move(m.submaps), m.up_W);
  serve::MapService service(s.serve, [snap] { return snap; }, std::move(text), {}, s.query);
  const auto dir = viewerDir(s.serve.static_dir);
  (void)service.handle({"GET", "/api/mesh", ""});  // meshed once before the first viewer asks
  blockStopSignals();
  serve::FoxgloveBridge bridge(s.serve, service, [snap] { return snap; });
  service.setQueryListener([&bridge](const nlohmann::json& j) { bridge.onQuery(j); });
  service.setStreamStats([&bridge] { return bridge.stats(); });
  serve::HttpServer server(s.serve, [&service](const serve::Request& r) { return service.handle(r); }, dir, bridge.handler());
  server.start();
  bridge.start();
  std::fprintf(stderr, "%s", fmt::format("serve: {} ({} submaps, {} segments) at {}\n{}", o.map, snap->submaps->size(),
                                         snap->submaps->segmentCount(), server.url(),
                                         dir.empty() ? "serve: no viewer files found (build them with make; the API answers)\n" : "")
                                  .c_str());
  std::fflush(stderr);
  const int sig = waitForSignal();
  std::fprintf(stderr, "serve: signal %d: stopping (%llu requests, %llu refused)\n", sig,
               static_cast<unsigned long long>(server.stats().requests.load()), static_cast<unsigned long long>(server.stats().rejected.load()));
  bridge.stop();
  server.stop();
}

}  // namespace

void registerServe(CLI::App& app, Settings& s) {
  auto o = std::make_shared<ServeOptions>();
  auto* cmd = app.add_subcommand("serve", "serve a saved map to a browser and to API clients (query, segments, mesh, status)");
  cmd->add_option("map", o->map, "map folder written by fa map or fa explore")->required();
  addConfigOptions(cmd, o->cfg);
  addSetOption(cmd, o->cfg, "--listen", "ADDR:PORT to listen on (default 127.0.0.1:8080)", {"serve.listen"});
  addSetOption(cmd, o->cfg, "--token", "access token (required off loopback; generated when empty)", {"serve.token"});
  addSetOption(cmd, o->cfg, "--allow-origin", "comma-separated web origins allowed to call the API", {"serve.allow_origin"});
  addSetOption(cmd, o->cfg, "--tls-cert", "PEM certificate chain: serve https and wss (needs --tls-key)", {"serve.tls_cert"});
  addSetOption(cmd, o->cfg, "--tls-key", "PEM private key of --tls-cert", {"serve.tls_key"});
  cmd->callback([&s, o] { runServe(s, *o); });
}

}  // namespace fa::app
