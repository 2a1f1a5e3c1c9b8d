#pragma once
// The operator service's one embedded server: HTTP (the JSON API, the viewer's static files)
// and WebSocket on one port, Boost.Beast (Debian's Boost 1.74) on an io_context with a small
// thread pool. All of Beast lives in http_server.cpp (it is slow to compile); this header
// has none of it.
//
// Security (operator-service.md): a token guards everything when set (always off loopback),
// accepted as "Authorization: Bearer T", ?token=T (answered with an fa_token cookie, so the
// page's own requests carry it) or the fa_token cookie; Host must name this machine (DNS
// rebinding); a request with an Origin must come from the server's own origin or one listed
// in serve.allow_origin (CORS headers only for those); body, header and message limits, and
// an idle timeout. Static files are served only from below the viewer's folder. Optional
// TLS (serve.tls_cert, serve.tls_key): then every connection is https / wss on the same port.
#include <atomic>
#include <functional>
#include <csignal>
#include <memory>
#include <string>

#include "fa/serve/map_service.hpp"
#include "fa/serve/serve_config.hpp"

namespace fa::serve {

/// A WebSocket client's connection as a handler sees it.
class WsConnection {
 public:
  virtual ~WsConnection() = default;
  /// Queues a message (text or binary); never blocks. Returns false once the connection is closed.
  virtual bool send(std::string message, bool binary) = 0;
  /// Closes with a WebSocket close code and reason.
  virtual void close(int code, const std::string& reason) = 0;
  virtual std::uint64_t id() const = 0;
  /// Bytes queued and not yet written (backpressure).
  virtual std::size_t queuedBytes() const = 0;
};

/// What the server does with WebSocket clients (the Foxglove protocol's channels, later).
struct WsHandler {
  std::string path = "/ws";
  std::string subprotocol;  ///< offered by the client and echoed, e.g. foxglove.websocket.v1; empty = any
  std::function<void(std::shared_ptr<WsConnection>)> open;
  std::function<void(const std::shared_ptr<WsConnection>&, const std::string& message, bool binary)> message;
  std::function<void(const std::shared_ptr<WsConnection>&)> closed;
};

struct ServerStats {
  std::atomic<std::uint64_t> requests{0}, rejected{0}, ws_clients{0};
  std::atomic<std::uint64_t> tls_failures{0};  ///< connections whose TLS handshake failed (a plain-HTTP client, a bad certificate)
};

class HttpServer {
 public:
  /// `api` answers /api/*; files below `static_dir` answer the rest ("/" = index.html).
  HttpServer(ServeConfig cfg, std::function<Reply(const Request&)> api, std::string static_dir, WsHandler ws = {});
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  /// Binds and starts the I/O threads; throws fa::InputError-like std::runtime_error naming the
  /// address when it cannot bind. Returns the port (the one picked for port 0).
  int start();
  void stop();
  int port() const;
  /// http://ADDR:PORT/ (https with TLS) with ?token=... when a token is needed.
  std::string url() const;
  /// The token in force (configured or generated); empty when none is needed.
  const std::string& token() const;
  const ServerStats& stats() const;

  struct Impl;  // Beast's part (http_server.cpp)

 private:
  std::unique_ptr<Impl> impl_;
};

/// True for addresses of this machine only (127.0.0.0/8, ::1, localhost).
bool isLoopback(const std::string& host);
/// 32 random hex digits from the system's random device.
std::string randomToken();
/// Raises the calling thread's niceness by `by` (Linux: a thread's niceness is its own;
/// raising it needs no privilege): the server's threads run below the mapper's.
void niceThisThread(int by);
/// The signals that stop a server (SIGINT, SIGTERM): its I/O threads block them, the thread
/// that waits for them (sigwait) takes them.
sigset_t stopSignals();

}  // namespace fa::serve
