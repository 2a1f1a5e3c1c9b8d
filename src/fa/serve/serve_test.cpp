// The operator service: the API on a small map of two submaps (box and floor, with features
// that name them), every bad input answered with its 4xx and a JSON error, the map never
// changed; then the same over a real loopback socket with the server's security checks.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/ssl.h>
#include <openssl/x509.h>

#include "fa/serve/http_server.hpp"
#include "fa/pipeline/mission.hpp"
#include "fa/serve/map_service.hpp"
#include "fa/serve/mesh_codec.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/submap/submap_test_util.hpp"

namespace fa::serve {
namespace {

using json = nlohmann::json;
using map::test::AnalyticScene;

/// The test's text encoder: the two words of the analytic scene's feature space ("floor" =
/// (1, 0), "box" = (0, 1)); any other text lies between, away from both.
class TwoWordEncoder : public features::TextEncoder {
 public:
  int dim() const override { return 2; }
  std::vector<float> embed(const std::string& t) override {
    if (t == "floor") return {1.f, 0.f};
    if (t == "box") return {0.f, 1.f};
    return {0.3f, -0.954f};
  }
};

struct Fixture {
  AnalyticScene scene;
  std::shared_ptr<const pipeline::MapSnapshot> snap = snapshotOf(submap::test::twoSubmapsOfTheBox(scene));
  MapService service{ServeConfig{}, [this] { return snap; }, std::make_unique<TwoWordEncoder>(), {"{}"}};
  Reply post(const std::string& body) { return service.handle({"POST", "/api/query", body}); }
  Reply get(const std::string& path) { return service.handle({"GET", path, ""}); }
};

json body(const Reply& r) { return json::parse(r.body); }

TEST(Serve, QueryRanksLikeFaQueryAndAnswersNoMatchBelowTheThreshold) {
  Fixture f;
  const auto r = f.post(R"({"text": "box", "top": 3})");
  ASSERT_EQ(r.status, 200) << r.body;
  const auto j = body(r);
  EXPECT_TRUE(j["match"].get<bool>());
  ASSERT_FALSE(j["top"].empty());
  EXPECT_EQ(j["top"][0]["segment"].get<std::uint32_t>(), f.scene.box_id);
  EXPECT_NEAR(j["top"][0]["score"].get<double>(), 1.0, 1e-3);
  EXPECT_EQ(j["top"][0]["merged"].size(), 1u) << "the box seen from both submaps is one hit";
  EXPECT_LE(j["top"].size(), 3u);
  // The activation of every segment of every submap, to colour the mesh.
  ASSERT_EQ(j["activation"].size(), 2u);
  for (const auto& a : j["activation"]) {
    ASSERT_EQ(a["segments"].size(), a["scores"].size());
    for (std::size_t k = 0; k < a["segments"].size(); ++k)
      if (a["segments"][k] == f.scene.box_id) {
        EXPECT_NEAR(a["scores"][k].get<double>(), 1.0, 1e-3);
      }
  }
  EXPECT_GE(j["encode_ms"].get<double>(), 0);
  EXPECT_GE(j["rank_ms"].get<double>(), 0);
  EXPECT_EQ(body(f.post(R"({"text": "floor"})"))["top"][0]["segment"].get<std::uint32_t>(), f.scene.floor_id);
  // Nothing like it in the map: "no match", no list.
  const auto none = body(f.post(R"({"text": "giraffe"})"));
  EXPECT_FALSE(none["match"].get<bool>());
  EXPECT_TRUE(none["top"].empty());
  EXPECT_LT(none["best_score"].get<double>(), f.service.config().no_match_below);
}

TEST(Serve, BadInputGetsItsStatusAndAJsonErrorAndNeverChangesTheMap) {
  Fixture f;
  const auto segments_before = f.snap->submaps->segmentCount();
  const std::string long_text(300, 'a');
  const std::vector<std::pair<std::string, int>> posts = {
      {"", 400},
      {"{not json", 400},
      {"[1, 2]", 400},
      {R"({"top": 3})", 400},
      {R"({"text": 7})", 400},
      {R"({"text": ""})", 400},
      {R"({"text": "   "})", 400},
      {R"({"text": ")" + long_text + R"("})", 400},
      {"{\"text\": \"\xff\xfe\"}", 400},
      {"{\"text\": \"\xc0\xaf\"}", 400},  // an overlong '/'
      {R"({"text": "box", "top": 0})", 400},
      {R"({"text": "box", "top": 101})", 400},
      {R"({"text": "box", "top": "3"})", 400},
      {R"({"text": "box", "top": 2.5})", 400},
  };
  for (const auto& [b, want] : posts) {
    const auto r = f.post(b);
    EXPECT_EQ(r.status, want) << b;
    EXPECT_TRUE(body(r).contains("error")) << b;
  }
  EXPECT_EQ(f.get("/api/segments/999999").status, 404);
  EXPECT_EQ(f.get("/api/segments/abc").status, 400);
  EXPECT_EQ(f.get("/api/segments/0").status, 400);
  EXPECT_EQ(f.get("/api/segments/99999999999999").status, 400);
  EXPECT_EQ(f.get("/api/nothing").status, 404);
  EXPECT_EQ(f.get("/api/query").status, 405);
  EXPECT_EQ(f.service.handle({"POST", "/api/status", ""}).status, 405);
  EXPECT_EQ(f.snap->submaps->segmentCount(), segments_before);
  EXPECT_EQ(f.post(R"({"text": "box"})").status, 200) << "still answering";
}

// The mission's commands: 404 without a mission, then each queued on a real MissionControl
// (what fa explore --serve wires), bad bodies refused with their 4xx and nothing queued.
TEST(Serve, MissionCommandsReachTheMissionAndBadOnesAreRefused) {
  Fixture f;
  EXPECT_EQ(f.service.handle({"POST", "/api/mission/stop", ""}).status, 404) << "no mission running";
  auto control = std::make_shared<pipeline::MissionControl>();
  f.service.setMission({[control](std::string t) { control->setQuery(std::move(t)); }, [control] { control->stop(); },
                        [control] { control->returnHome(); }});
  const std::string long_text(300, 'a');
  for (const std::string& b : {std::string(), std::string("{not json"), std::string(R"({"top": 3})"), std::string(R"({"text": 7})"),
                               std::string(R"({"text": ""})"), std::string(R"({"text": "  "})"), R"({"text": ")" + long_text + R"("})",
                               std::string("{\"text\": \"\xff\"}")}) {
    const Reply r = f.service.handle({"POST", "/api/mission/query", b});
    EXPECT_EQ(r.status, 400) << b;
    EXPECT_TRUE(json::parse(r.body).contains("error")) << b;
  }
  EXPECT_EQ(f.service.handle({"GET", "/api/mission/stop", ""}).status, 405);
  EXPECT_EQ(f.service.handle({"POST", "/api/mission/land", ""}).status, 404);
  auto none = control->take();
  EXPECT_FALSE(none.query.has_value()) << "nothing refused was queued";
  EXPECT_EQ(none.motion, pipeline::MissionControl::Motion::None);

  const Reply q = f.service.handle({"POST", "/api/mission/query", R"({"text": "kitchen"})"});
  EXPECT_EQ(q.status, 202);
  EXPECT_EQ(json::parse(q.body)["text"], "kitchen");
  EXPECT_EQ(f.service.handle({"POST", "/api/mission/stop", ""}).status, 202);
  EXPECT_EQ(f.service.handle({"POST", "/api/mission/return", ""}).status, 202);
  auto p = control->take();
  EXPECT_EQ(p.query.value_or(""), "kitchen");
  EXPECT_EQ(p.motion, pipeline::MissionControl::Motion::Return) << "the latest of stop and return wins";
  EXPECT_FALSE(control->take().query.has_value()) << "taken once";
}

TEST(Serve, SegmentsStatusAndMeshDescribeTheMap) {
  Fixture f;
  const auto seg = f.get("/api/segments/" + std::to_string(f.scene.box_id));
  ASSERT_EQ(seg.status, 200) << seg.body;
  const auto s = body(seg);
  ASSERT_EQ(s["parts"].size(), 2u) << "the box is in both submaps";
  for (const auto& p : s["parts"]) {
    const Vec3 c(p["centroid"][0], p["centroid"][1], p["centroid"][2]);
    EXPECT_LT((c - f.scene.box.center()).norm(), 0.4);
  }
  const auto st = body(f.get("/api/status"));
  EXPECT_EQ(st["submaps"].get<int>(), 2);
  EXPECT_EQ(st["segments"].get<std::size_t>(), f.snap->submaps->segmentCount());
  EXPECT_GT(st["rss_bytes"].get<std::size_t>(), 0u);

  const auto mesh = f.get("/api/mesh");
  ASSERT_EQ(mesh.status, 200);
  EXPECT_EQ(mesh.content_type, "application/octet-stream");
  std::uint64_t version = 0;
  const auto parts = decodeMeshes(mesh.body, &version);
  EXPECT_EQ(version, 1u);
  ASSERT_EQ(parts.size(), 2u);
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const auto& sm = f.snap->submaps->submap(i);
    const auto ref = map::extractMesh(sm.map);
    // Block by block: the same triangles, a vertex on a block border once per block.
    EXPECT_GE(parts[i].mesh.vertices_K.size(), ref.vertices_K.size());
    EXPECT_EQ(parts[i].mesh.triangles.size(), ref.triangles.size());
    EXPECT_EQ(std::set<std::uint32_t>(parts[i].mesh.segments.begin(), parts[i].mesh.segments.end()),
              std::set<std::uint32_t>(ref.segments.begin(), ref.segments.end()));
    EXPECT_TRUE(parts[i].T_WK.isApprox(sm.T_WK, 1e-6));
    EXPECT_NE(std::find(ref.segments.begin(), ref.segments.end(), f.scene.box_id), ref.segments.end());
  }
  EXPECT_EQ(f.get("/api/mesh").body, mesh.body) << "cached, the same bytes";
  // A truncated or foreign buffer is refused.
  EXPECT_THROW(decodeMeshes(mesh.body.substr(0, mesh.body.size() - 5)), std::invalid_argument);
  EXPECT_THROW(decodeMeshes("GLTF" + mesh.body), std::invalid_argument);
  // The same mesh as block updates: everything from revision 0, then nothing new.
  const auto blocks = f.get("/api/mesh/blocks/0");
  ASSERT_EQ(blocks.status, 200);
  const auto u = decodeBlockUpdate(blocks.body);
  EXPECT_TRUE(u.full);
  EXPECT_EQ(u.poses.size(), 2u);
  std::size_t triangles = 0;
  for (const auto& b : u.changed) triangles += b.mesh.triangles.size();
  EXPECT_EQ(triangles, parts[0].mesh.triangles.size() + parts[1].mesh.triangles.size());
  EXPECT_TRUE(decodeBlockUpdate(f.get(fmt::format("/api/mesh/blocks/{}", u.revision)).body).changed.empty());
  EXPECT_EQ(f.get("/api/mesh/blocks/x1").status, 400);
  EXPECT_EQ(f.get("/api/mesh/blocks/").status, 400);
}

/// The triangles of a mesh as sorted corner triples (positions rounded to 0.1 mm): two meshes
/// with the same surface compare equal however their vertices are shared or ordered.
std::multiset<std::array<std::int64_t, 9>> triangleSet(const std::vector<const map::Mesh*>& meshes) {
  std::multiset<std::array<std::int64_t, 9>> out;
  for (const auto* m : meshes)
    for (const auto& t : m->triangles) {
      std::array<std::array<std::int64_t, 3>, 3> c;
      for (int k = 0; k < 3; ++k)
        for (int d = 0; d < 3; ++d) c[k][d] = std::llround(double(m->vertices_K[std::size_t(t[k])][d]) * 1e4);
      std::sort(c.begin(), c.end());
      out.insert({c[0][0], c[0][1], c[0][2], c[1][0], c[1][1], c[1][2], c[2][0], c[2][1], c[2][2]});
    }
  return out;
}

/// A one-submap map of the analytic scene fed frame by frame, each integration published as a
/// snapshot with its change list (what the live mapper hands the mesh cache).
struct LiveBoxMap {
  AnalyticScene scene;
  submap::SubmapManager m;
  std::vector<Transform> poses;
  std::shared_ptr<const submap::SubmapManager> prev;
  std::uint64_t version = 0;
  static submap::SubmapConfig oneSubmap() {
    submap::SubmapConfig c;
    c.enabled = false;
    return c;
  }
  static map::MapConfig mapConfig() {
    map::MapConfig mc = map::test::testMapConfig();
    mc.map_size = 512;
    return mc;
  }
  LiveBoxMap() : m(oneSubmap(), mapConfig(), 2), poses(map::test::testPoses(scene)) { m.trackChanges(true); }
  /// Integrates the pose `pose` (frame number `frame`) and publishes.
  std::shared_ptr<pipeline::MapSnapshot> integrate(const Transform& pose, int frame) {
    submap::test::feedWithFeatures(m, scene, pose, 1, Transform::Identity(), frame);
    auto snap = std::make_shared<pipeline::MapSnapshot>();
    snap->submaps = m.snapshot(prev.get(), snap->changes);
    snap->version = ++version;
    prev = snap->submaps;
    return snap;
  }
};

// The fast path (re-mesh only the changed blocks and their neighbours, snapshot by snapshot)
// against the slow reference (the whole submap meshed from scratch), after every snapshot,
// also after a missed one.
TEST(Serve, TheMeshCacheFollowsTheSnapshotsBlockByBlock) {
  LiveBoxMap live;
  const auto& m = live.m;
  MeshCache cache;
  std::uint64_t last_revision = 0;
  for (std::size_t f = 0; f < live.poses.size(); ++f) {
    const auto snap = live.integrate(live.poses[f], int(f));
    if (f == 2) continue;  // a snapshot the cache never sees: the next one re-meshes it all
    cache.onSnapshot(snap);
    ASSERT_EQ(cache.refresh(), snap);
    const auto got = cache.submapMeshes();
    ASSERT_EQ(got.size(), 1u);
    const auto ref = map::extractMesh(snap->submaps->submap(0).map);
    EXPECT_EQ(triangleSet({&got[0].mesh}), triangleSet({&ref})) << "after frame " << f;
    EXPECT_GT(cache.revision(), last_revision);
    last_revision = cache.revision();
    if (f == 1) {
      EXPECT_LT(cache.lastRemeshed(), 3 * m.submap(0).map.blockCount()) << "only what changed, and around it";
    }
  }
  // Catch-up: nothing is newer than the newest revision; everything is newer than 0.
  std::lock_guard lock(cache.mutex());
  std::vector<std::pair<BlockKey, const BlockMesh*>> changed;
  std::vector<BlockKey> removed;
  EXPECT_TRUE(cache.changedSince(cache.revision(), changed, removed));
  EXPECT_TRUE(changed.empty());
  EXPECT_TRUE(cache.changedSince(0, changed, removed));
  EXPECT_EQ(changed.size(), cache.parts());
}

TEST(Serve, BlockUpdatesRebuildTheMeshAndSendOnlyWhatChanged) {
  // A viewer that keeps blocks and applies GET /api/mesh/blocks/{revision} after every
  // snapshot (one skipped: it asks for two snapshots' changes at once) holds the mesh that
  // the cache holds; once up to date it is sent no block; a re-mesh that changes nothing
  // sends nothing.
  LiveBoxMap live;
  const auto& poses = live.poses;
  MeshCache cache;
  std::map<BlockKey, map::Mesh> held;
  std::uint64_t revision = 0;
  std::size_t total_sent = 0;
  for (std::size_t f = 0; f < poses.size(); ++f) {
    const auto snap = live.integrate(poses[f], int(f));
    cache.onSnapshot(snap);
    if (f == 1) continue;  // this client asks only every other time here
    const auto u = decodeBlockUpdate(cache.encodedSince(revision));
    EXPECT_EQ(u.full, revision == 0) << "frame " << f;
    if (u.full) held.clear();
    for (const auto& [id, b] : u.removed) EXPECT_EQ(held.erase(BlockKey{id, b}), 1u) << "only held blocks are removed";
    for (const auto& b : u.changed) held[BlockKey{b.submap, b.block}] = b.mesh;
    total_sent += u.changed.size();
    revision = u.revision;
    ASSERT_EQ(u.poses.size(), 1u);
    EXPECT_TRUE(u.poses[0].second.isApprox(snap->submaps->submap(0).T_WK));
    std::vector<const map::Mesh*> ptrs;
    for (const auto& [k, mesh] : held) ptrs.push_back(&mesh);
    const auto ref = map::extractMesh(snap->submaps->submap(0).map);
    EXPECT_EQ(triangleSet(ptrs), triangleSet({&ref})) << "after frame " << f;
  }
  EXPECT_GT(total_sent, 0u);
  // Up to date: nothing to send.
  EXPECT_TRUE(decodeBlockUpdate(cache.encodedSince(revision)).changed.empty());
  // The last frame integrated again: its blocks are re-meshed, and those whose surface did
  // not move are not sent.
  cache.onSnapshot(live.integrate(poses.back(), int(poses.size())));
  const auto again = decodeBlockUpdate(cache.encodedSince(revision));
  EXPECT_LT(again.changed.size(), cache.lastRemeshed()) << "re-meshed blocks that did not change are not sent";
  // Meshed in the background (the Foxglove pump): a request does not mesh on its own thread,
  // it asks for a refresh and answers from what is meshed.
  cache.onSnapshot(live.integrate(poses.front(), int(poses.size()) + 1));
  cache.setBackground(true);
  const std::uint64_t before = cache.revision();
  (void)cache.encodedSince(revision);
  EXPECT_EQ(cache.revision(), before) << "no meshing on the reader's thread";
  EXPECT_TRUE(cache.takeWanted());
  EXPECT_FALSE(cache.takeWanted());
  cache.refresh();  // the background thread
  EXPECT_GT(cache.revision(), before);
  EXPECT_FALSE(decodeBlockUpdate(cache.encodedSince(revision)).changed.empty());
  MeshCache empty;
  empty.setBackground(true);
  EXPECT_TRUE(empty.encodedSince(0).empty()) << "nothing meshed yet";
  cache.setBackground(false);
  // A revision this cache never had, a foreign buffer.
  EXPECT_TRUE(decodeBlockUpdate(cache.encodedSince(revision + 1000)).full);
  EXPECT_THROW(decodeBlockUpdate("FAMESH01 and more bytes than that......"), std::invalid_argument);
  EXPECT_THROW(decodeBlockUpdate(cache.encodedSince(0).substr(0, 100)), std::invalid_argument);
}

TEST(Serve, Utf8Validation) {
  EXPECT_TRUE(validUtf8("fire extinguisher"));
  EXPECT_TRUE(validUtf8("Feuerl\xc3\xb6scher \xe6\xb6\x88\xe7\x81\xab\xe5\x99\xa8 \xf0\x9f\x94\xa5"));
  EXPECT_FALSE(validUtf8("\x80"));
  EXPECT_FALSE(validUtf8("\xc3"));            // truncated
  EXPECT_FALSE(validUtf8("\xe0\x80\xaf"));    // overlong
  EXPECT_FALSE(validUtf8("\xed\xa0\x80"));    // a surrogate
  EXPECT_FALSE(validUtf8("\xf4\x90\x80\x80"));// past U+10FFFF
}

// ---- over a socket ------------------------------------------------------------------------

struct HttpReply {
  int status = 0;
  std::string headers, body;
};

/// One request on a fresh connection (Connection: close), the whole reply read.
HttpReply roundTrip(int port, const std::string& request) {
  HttpReply out;
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return out;
  }
  for (std::size_t sent = 0; sent < request.size();) {
    const auto n = ::send(fd, request.data() + sent, request.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) break;
    sent += std::size_t(n);
  }
  std::string all;
  char buf[65536];
  for (ssize_t n; (n = ::recv(fd, buf, sizeof buf, 0)) > 0;) all.append(buf, std::size_t(n));
  ::close(fd);
  const auto sp = all.find(' ');
  if (sp == std::string::npos) return out;
  out.status = std::stoi(all.substr(sp + 1, 3));
  const auto end = all.find("\r\n\r\n");
  out.headers = all.substr(0, end);
  if (end != std::string::npos) out.body = all.substr(end + 4);
  return out;
}

std::string request(const std::string& method, const std::string& target, int port, const std::string& body = "",
                    const std::string& extra = "", const std::string& host = "") {
  std::string r = method + " " + target + " HTTP/1.1\r\nHost: " + (host.empty() ? "127.0.0.1:" + std::to_string(port) : host) +
                  "\r\nConnection: close\r\n" + extra;
  if (!body.empty() || method == "POST") r += "Content-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) + "\r\n";
  return r + "\r\n" + body;
}

struct ServerFixture : Fixture {
  // A folder of its own: ctest runs the tests of this fixture side by side, in processes of their own.
  dataset::test::TempDir scratch{"serve"};
  std::filesystem::path dir = scratch.path();
  std::unique_ptr<HttpServer> server;
  int port = 0;
  explicit ServerFixture(ServeConfig cfg = {}) {
    std::filesystem::create_directories(dir / "www");
    std::ofstream(dir / "www" / "index.html") << "<!doctype html><title>viewer</title>";
    std::ofstream(dir / "secret.txt") << "secret";
    std::filesystem::create_symlink(dir / "secret.txt", dir / "www" / "link.txt");
    cfg.listen = "127.0.0.1:0";
    server = std::make_unique<HttpServer>(cfg, [this](const Request& r) { return service.handle(r); }, (dir / "www").string());
    port = server->start();
  }
  ~ServerFixture() { server->stop(); }
  HttpReply call(const std::string& method, const std::string& target, const std::string& body = "", const std::string& extra = "",
                 const std::string& host = "") {
    return roundTrip(port, request(method, target, port, body, extra, host));
  }
};

TEST(Serve, TheServerAnswersOverLoopbackAndRefusesWhatItMust) {
  ServerFixture s;
  ASSERT_GT(s.port, 0);
  EXPECT_EQ(s.server->token(), "") << "loopback needs no token";
  EXPECT_EQ(s.call("GET", "/api/status").status, 200);
  const auto q = s.call("POST", "/api/query", R"({"text": "box", "top": 2})");
  ASSERT_EQ(q.status, 200) << q.body;
  EXPECT_EQ(json::parse(q.body)["top"][0]["segment"].get<std::uint32_t>(), s.scene.box_id);
  EXPECT_EQ(s.call("POST", "/api/query", "{bad").status, 400);
  // Body limit: 413, with a JSON error.
  const auto big = s.call("POST", "/api/query", R"({"text": ")" + std::string(100000, 'a') + R"("})");
  EXPECT_EQ(big.status, 413);
  EXPECT_NE(big.body.find("error"), std::string::npos);
  // DNS rebinding: a foreign Host; a foreign Origin (no CORS by default).
  EXPECT_EQ(s.call("GET", "/api/status", "", "", "evil.example:80").status, 403);
  EXPECT_EQ(s.call("GET", "/api/status", "", "Origin: http://evil.example\r\n").status, 403);
  EXPECT_EQ(s.call("GET", "/api/status", "", "Origin: http://127.0.0.1:" + std::to_string(s.port) + "\r\n").status, 200) << "same origin";
  EXPECT_EQ(s.call("GET", "/api/status", "", "", "localhost:" + std::to_string(s.port)).status, 200);
  // Static files, and nothing outside their folder.
  const auto page = s.call("GET", "/");
  EXPECT_EQ(page.status, 200);
  EXPECT_NE(page.body.find("viewer"), std::string::npos);
  EXPECT_NE(page.headers.find("text/html"), std::string::npos);
  EXPECT_EQ(s.call("GET", "/../secret.txt").status, 400);
  EXPECT_EQ(s.call("GET", "/%2e%2e/secret.txt").status, 400);
  EXPECT_EQ(s.call("GET", "/link.txt").status, 400) << "a link out of the folder";
  EXPECT_EQ(s.call("GET", "/missing.js").status, 404);
  EXPECT_EQ(s.call("GET", "/%zz").status, 400);
  EXPECT_EQ(s.call("DELETE", "/index.html").status, 405);
  // A malformed request line.
  EXPECT_EQ(roundTrip(s.port, "NOT HTTP AT ALL\r\n\r\n").status, 400);
  EXPECT_GE(s.server->stats().rejected.load(), 4u) << "413, two 403s, the malformed 400";
  EXPECT_EQ(s.call("GET", "/api/status").status, 200) << "still serving";
}

TEST(Serve, ATokenGuardsEveryRequestAsHeaderQueryOrCookie) {
  ServeConfig cfg;
  cfg.token = "s3cret-token-1234";
  ServerFixture s(cfg);
  EXPECT_EQ(s.call("GET", "/api/status").status, 401);
  EXPECT_EQ(s.call("GET", "/api/status?token=wrong-token-xyz").status, 401);
  EXPECT_EQ(s.call("GET", "/api/status", "", "Authorization: Bearer s3cret-token-1234\r\n").status, 200);
  const auto viaQuery = s.call("GET", "/?token=s3cret-token-1234");
  EXPECT_EQ(viaQuery.status, 200);
  EXPECT_NE(viaQuery.headers.find("Set-Cookie: fa_token=s3cret-token-1234"), std::string::npos) << viaQuery.headers;
  EXPECT_EQ(s.call("GET", "/api/status", "", "Cookie: other=1; fa_token=s3cret-token-1234\r\n").status, 200);
  EXPECT_NE(s.server->url().find("?token=s3cret-token-1234"), std::string::npos);
  // Off loopback, a token is generated when none is given.
  ServeConfig any;
  any.listen = "0.0.0.0:0";
  HttpServer open(any, [](const Request&) { return Reply::error(404, "x"); }, "");
  EXPECT_EQ(open.token().size(), 32u);
  EXPECT_TRUE(isLoopback("127.0.0.1") && isLoopback("localhost") && isLoopback("::1") && !isLoopback("10.0.0.1"));
}

// ---- TLS -------------------------------------------------------------------------------

/// A P-256 key and a self-signed certificate for CN=localhost, written as PEM files.
void writeSelfSigned(const std::filesystem::path& cert_file, const std::filesystem::path& key_file) {
  EVP_PKEY* key = EVP_EC_gen("P-256");
  ASSERT_NE(key, nullptr);
  X509* x = X509_new();
  ASN1_INTEGER_set(X509_get_serialNumber(x), 1);
  X509_gmtime_adj(X509_getm_notBefore(x), -60);
  X509_gmtime_adj(X509_getm_notAfter(x), 3600);
  X509_set_pubkey(x, key);
  X509_NAME* name = X509_get_subject_name(x);
  X509_NAME_add_entry_by_txt(name, "CN", MBSTRING_ASC, reinterpret_cast<const unsigned char*>("localhost"), -1, -1, 0);
  X509_set_issuer_name(x, name);
  ASSERT_GT(X509_sign(x, key, EVP_sha256()), 0);
  FILE* f = std::fopen(cert_file.c_str(), "w");
  PEM_write_X509(f, x);
  std::fclose(f);
  f = std::fopen(key_file.c_str(), "w");
  PEM_write_PrivateKey(f, key, nullptr, nullptr, 0, nullptr, nullptr);
  std::fclose(f);
  X509_free(x);
  EVP_PKEY_free(key);
}

/// Bytes over TLS to 127.0.0.1:port, the server's certificate verified against `ca_file`;
/// reads until the server closes or `until` appears. Empty when the handshake fails.
std::string tlsExchange(int port, const std::string& ca_file, const std::string& out, const std::string& until = "") {
  SSL_CTX* ctx = SSL_CTX_new(TLS_client_method());
  SSL_CTX_load_verify_locations(ctx, ca_file.c_str(), nullptr);
  SSL_CTX_set_verify(ctx, SSL_VERIFY_PEER, nullptr);
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::string all;
  SSL* ssl = SSL_new(ctx);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0) {
    SSL_set_fd(ssl, fd);
    if (SSL_connect(ssl) == 1 && SSL_write(ssl, out.data(), int(out.size())) == int(out.size())) {
      char buf[65536];
      for (int n; (until.empty() || all.find(until) == std::string::npos) && (n = SSL_read(ssl, buf, sizeof buf)) > 0;)
        all.append(buf, std::size_t(n));
    }
  }
  SSL_free(ssl);
  ::close(fd);
  SSL_CTX_free(ctx);
  return all;
}

int statusOf(const std::string& reply) { return reply.size() > 12 && reply.rfind("HTTP/1.1 ", 0) == 0 ? std::stoi(reply.substr(9, 3)) : 0; }

TEST(Serve, TlsServesHttpsAndWssAndRefusesPlainHttpAndBadKeyFiles) {
  const dataset::test::TempDir scratch("serve_tls");
  const auto& dir = scratch.path();
  const auto cert = dir / "cert.pem", key = dir / "key.pem", other_cert = dir / "other.pem", other_key = dir / "other-key.pem";
  writeSelfSigned(cert, key);
  writeSelfSigned(other_cert, other_key);
  {
    ServeConfig cfg;
    cfg.tls_cert = cert.string();
    cfg.tls_key = key.string();
    cfg.token = "tls-token-5678";
    ServerFixture s(cfg);
    EXPECT_EQ(s.server->url().rfind("https://127.0.0.1:", 0), 0u) << s.server->url();
    const std::string auth = "Authorization: Bearer tls-token-5678\r\n";
    const auto status = tlsExchange(s.port, cert.string(), request("GET", "/api/status", s.port, "", auth));
    EXPECT_EQ(statusOf(status), 200) << status.substr(0, 200);
    const auto q = tlsExchange(s.port, cert.string(), request("POST", "/api/query", s.port, R"({"text": "box", "top": 1})", auth));
    ASSERT_EQ(statusOf(q), 200);
    EXPECT_EQ(json::parse(q.substr(q.find("\r\n\r\n") + 4))["top"][0]["segment"].get<std::uint32_t>(), s.scene.box_id);
    EXPECT_EQ(statusOf(tlsExchange(s.port, cert.string(), request("GET", "/api/status", s.port))), 401) << "the token still guards it";
    const auto cookie = tlsExchange(s.port, cert.string(), request("GET", "/?token=tls-token-5678", s.port));
    EXPECT_NE(cookie.find("SameSite=Strict; Secure"), std::string::npos) << "the cookie stays on https";
    // The same origin is now https's.
    EXPECT_EQ(statusOf(tlsExchange(s.port, cert.string(), request("GET", "/api/status", s.port, "", auth + "Origin: https://127.0.0.1:" +
                                                                                                    std::to_string(s.port) + "\r\n"))), 200);
    EXPECT_EQ(statusOf(tlsExchange(s.port, cert.string(), request("GET", "/api/status", s.port, "", auth + "Origin: http://127.0.0.1:" +
                                                                                                    std::to_string(s.port) + "\r\n"))), 403);
    // A client that does not trust this certificate gets nothing; plain HTTP gets no reply.
    EXPECT_EQ(tlsExchange(s.port, other_cert.string(), request("GET", "/api/status", s.port, "", auth)), "");
    EXPECT_EQ(s.call("GET", "/api/status", "", auth).status, 0);
    EXPECT_GE(s.server->stats().tls_failures.load(), 1u);
    EXPECT_EQ(statusOf(tlsExchange(s.port, cert.string(), request("GET", "/api/status", s.port, "", auth))), 200) << "still serving";
  }
  {
    // wss: the WebSocket handshake and a first message over the same TLS port.
    ServeConfig cfg;
    cfg.listen = "127.0.0.1:0";
    cfg.tls_cert = cert.string();
    cfg.tls_key = key.string();
    WsHandler ws;
    ws.open = [](std::shared_ptr<WsConnection> c) { c->send("hello over wss", false); };
    HttpServer server(cfg, [](const Request&) { return Reply::error(404, "none"); }, "", ws);
    const int port = server.start();
    const std::string upgrade = "GET /ws HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port) +
                                "\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                                "Sec-WebSocket-Version: 13\r\n\r\n";
    const auto reply = tlsExchange(port, cert.string(), upgrade, "hello over wss");
    EXPECT_EQ(statusOf(reply), 101) << reply.substr(0, 200);
    EXPECT_NE(reply.find("s3pPLMBiTxaQ9kYGzzhZRbK+xOo="), std::string::npos) << "RFC 6455's accept key";
    // The server's first frame: FIN + text, unmasked, its length, the payload.
    const auto frame = reply.find("\x81\x0ehello over wss");
    EXPECT_NE(frame, std::string::npos);
    server.stop();
  }
  // Bad files: each named, the server never starts.
  auto refused = [](const std::string& c, const std::string& k) -> std::string {
    ServeConfig cfg;
    cfg.listen = "127.0.0.1:0";
    cfg.tls_cert = c;
    cfg.tls_key = k;
    try {
      HttpServer server(cfg, [](const Request&) { return Reply::error(404, "none"); }, "");
    } catch (const std::exception& e) {
      return e.what();
    }
    return "";
  };
  std::ofstream(dir / "junk.pem") << "not a certificate";
  EXPECT_NE(refused((dir / "missing.pem").string(), key.string()).find("missing.pem"), std::string::npos);
  EXPECT_NE(refused((dir / "junk.pem").string(), key.string()).find("junk.pem: not a PEM certificate"), std::string::npos);
  EXPECT_NE(refused(cert.string(), (dir / "junk.pem").string()).find("junk.pem: not a PEM private key"), std::string::npos);
  const auto mismatch = refused(cert.string(), other_key.string());
  EXPECT_NE(mismatch.find("other-key.pem: not a PEM private key of the certificate in"), std::string::npos) << mismatch;
  EXPECT_NE(refused(cert.string(), "").find("serve.tls_key"), std::string::npos);
}

}  // namespace
}  // namespace fa::serve
