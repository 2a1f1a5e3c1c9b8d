#pragma once
// Tunables of the operator service (fa serve, fa map/explore --serve), with default and unit.
// Security defaults follow the Jupyter / foxglove_bridge conventions (operator-service.md):
// loopback only unless a token guards the port, Host and Origin checked, bounded bodies,
// messages, queues and idle times.
#include <string>
#include <vector>

namespace fa::serve {

struct ServeConfig {
  std::string listen = "127.0.0.1:8080";  ///< ADDR:PORT; port 0 picks a free one
  /// Required for any address but loopback; empty there = generated and printed (a random
  /// 32-hex-digit token). Accepted as "Authorization: Bearer T", ?token=T or the fa_token cookie.
  std::string token;
  /// Comma-separated origins (scheme://host:port) allowed besides the page's own; empty = none.
  std::string allow_origin;
  /// Comma-separated host names (without port) the Host header may carry besides loopback's
  /// names and the listen address (the DNS-rebinding check); "*" = any (behind a token).
  std::string allow_host;
  std::size_t body_limit = 64 * 1024;        ///< bytes of a request body (larger: 413)
  std::size_t ws_message_limit = 64 * 1024;  ///< bytes of a client WebSocket message (larger: close 1009)
  double timeout_s = 10;                     ///< s a client may take to send a request or read a reply
  int threads = 2;                           ///< server I/O threads (mapping never runs on them)
  std::size_t text_max_bytes = 256;          ///< bytes of a query text
  int top_max = 100;                         ///< largest `top` of a query
  /// A query whose best score is below this answers "no match" (the sim encoder's cosines of
  /// unrelated classes sit near 0.2-0.35, a match at 0.5 and above; CLIP's run lower: set per encoder).
  double no_match_below = 0.4;
  std::string static_dir;                    ///< the viewer's files (empty: the build or install tree's)
  std::size_t ws_queue_limit = 16u << 20;    ///< bytes queued to one WebSocket client before it is skipped (backpressure)
  double ws_period_s = 0.1;                  ///< s between the Foxglove channels' updates
  /// Niceness added to the thread that meshes and encodes the streamed map (the Foxglove
  /// pump): on a robot the mapper comes first, the operators' stream takes what is left.
  int stream_nice = 10;
  /// Niceness added to the I/O threads (HTTP replies, queries, WebSocket writes): the mapper
  /// wins a contended core; queries are ranked on these threads (make bench-serve, 8 clients:
  /// 3 frames of 998 dropped with 5 against 13 and 30 with 0, query p99 13.6 against 13-21 ms).
  int io_nice = 5;
  /// TLS: the certificate chain and its private key, PEM files; both empty = plain HTTP.
  /// Browsers need TLS for a server that is not on loopback to keep the token off the air.
  std::string tls_cert, tls_key;

  template <class V>
  void visit(V&& v) {
    v("listen", listen, "", "ADDR:PORT the server listens on (127.0.0.1 = this machine only; port 0 = any free port)");
    v("token", token, "", "access token (required off loopback; empty = generated and printed)");
    v("allow_origin", allow_origin, "", "comma-separated web origins allowed besides the server's own (e.g. a Lichtblick page)");
    v("allow_host", allow_host, "", "comma-separated host names the Host header may name besides loopback and the listen address (* = any)");
    v("body_limit", body_limit, "bytes", "largest request body (413 beyond)");
    v("ws_message_limit", ws_message_limit, "bytes", "largest client WebSocket message (close 1009 beyond)");
    v("timeout_s", timeout_s, "s", "time a client may take to send a request or read a reply");
    v("threads", threads, "threads", "server I/O threads");
    v("text_max_bytes", text_max_bytes, "bytes", "longest query text");
    v("top_max", top_max, "", "largest number of hits a query may ask for");
    v("no_match_below", no_match_below, "", "a query whose best cosine is below this answers no match");
    v("static_dir", static_dir, "", "folder of the viewer's files (empty: next to the binary)");
    v("ws_queue_limit", ws_queue_limit, "bytes", "bytes queued to one WebSocket client before its updates are skipped (coalesced)");
    v("ws_period_s", ws_period_s, "s", "time between updates of the Foxglove channels");
    v("stream_nice", stream_nice, "", "niceness added to the map-streaming thread (0-19; the mapper keeps its own)");
    v("io_nice", io_nice, "", "niceness added to the server's I/O threads (0-19; queries run there)");
    v("tls_cert", tls_cert, "", "PEM certificate chain for https / wss (empty = plain HTTP; needs tls_key)");
    v("tls_key", tls_key, "", "PEM private key of tls_cert");
  }
  /// Throws std::invalid_argument naming the field (serve.*) for a value out of range.
  void validate() const;
};

}  // namespace fa::serve
