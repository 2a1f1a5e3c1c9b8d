// The one translation unit with Boost.Beast in it (see http_server.hpp).
#include "fa/serve/http_server.hpp"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <csignal>
#include <deque>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>

#include <boost/asio.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/beast.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket/ssl.hpp>
#include <fmt/format.h>

namespace fa::serve {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

namespace {

/// Beast 1.74's string_view is Boost's.
std::string_view sv(beast::string_view s) { return {s.data(), s.size()}; }

std::vector<std::string> splitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto b = item.find_first_not_of(" \t"), e = item.find_last_not_of(" \t");
    if (b != std::string::npos) out.push_back(item.substr(b, e - b + 1));
  }
  return out;
}

std::string lower(std::string s) {
  for (auto& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

/// Percent-decoding of a URL path; nullopt for a bad escape or an encoded NUL.
std::optional<std::string> percentDecode(std::string_view in) {
  std::string out;
  out.reserve(in.size());
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (in[i] != '%') {
      out.push_back(in[i]);
      continue;
    }
    if (i + 2 >= in.size() || !std::isxdigit(static_cast<unsigned char>(in[i + 1])) || !std::isxdigit(static_cast<unsigned char>(in[i + 2])))
      return std::nullopt;
    const char c = char(std::stoi(std::string(in.substr(i + 1, 2)), nullptr, 16));
    if (c == '\0') return std::nullopt;
    out.push_back(c);
    i += 2;
  }
  return out;
}

/// The value of `key` in a query string (a=1&b=2), percent-decoded.
std::optional<std::string> queryParam(std::string_view query, std::string_view key) {
  while (!query.empty()) {
    const auto amp = query.find('&');
    const auto part = query.substr(0, amp);
    const auto eq = part.find('=');
    if (part.substr(0, eq) == key) return percentDecode(eq == std::string_view::npos ? std::string_view() : part.substr(eq + 1));
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return std::nullopt;
}

std::optional<std::string> cookie(std::string_view header, std::string_view name) {
  while (!header.empty()) {
    const auto semi = header.find(';');
    auto part = header.substr(0, semi);
    while (!part.empty() && part.front() == ' ') part.remove_prefix(1);
    const auto eq = part.find('=');
    if (eq != std::string_view::npos && part.substr(0, eq) == name) return std::string(part.substr(eq + 1));
    if (semi == std::string_view::npos) break;
    header.remove_prefix(semi + 1);
  }
  return std::nullopt;
}

bool sameToken(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d |= static_cast<unsigned char>(a[i] ^ b[i]);
  return d == 0;
}

/// The host name of a Host header value ("name:port", "[v6]:port").
std::string hostName(std::string_view host) {
  if (!host.empty() && host.front() == '[') {
    const auto e = host.find(']');
    return lower(std::string(host.substr(1, e == std::string_view::npos ? std::string_view::npos : e - 1)));
  }
  return lower(std::string(host.substr(0, host.rfind(':'))));
}

const char* mimeType(const std::filesystem::path& p) {
  const auto e = lower(p.extension().string());
  if (e == ".html") return "text/html; charset=utf-8";
  if (e == ".js" || e == ".mjs") return "text/javascript; charset=utf-8";
  if (e == ".css") return "text/css; charset=utf-8";
  if (e == ".json" || e == ".map") return "application/json";
  if (e == ".png") return "image/png";
  if (e == ".svg") return "image/svg+xml";
  if (e == ".ico") return "image/x-icon";
  if (e == ".wasm") return "application/wasm";
  return "application/octet-stream";
}

}  // namespace

bool isLoopback(const std::string& host) {
  const auto h = lower(host);
  if (h == "localhost" || h == "::1" || h == "[::1]") return true;
  boost::system::error_code ec;
  const auto a = net::ip::make_address(h, ec);
  return !ec && a.is_loopback();
}

void niceThisThread(int by) {
  if (by > 0) setpriority(PRIO_PROCESS, pid_t(syscall(SYS_gettid)), getpriority(PRIO_PROCESS, 0) + by);
}

sigset_t stopSignals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  return set;
}

std::string randomToken() {
  std::random_device rd;
  std::string t;
  for (int i = 0; i < 4; ++i) t += fmt::format("{:08x}", rd());
  return t;
}

struct HttpServer::Impl {
  ServeConfig cfg;
  std::function<Reply(const Request&)> api;
  std::filesystem::path static_dir;
  WsHandler ws;
  net::io_context ioc;
  std::optional<tcp::acceptor> acceptor;
  std::vector<std::thread> threads;
  std::string address, token;
  int port = 0;
  std::vector<std::string> allow_origins, allow_hosts;
  ServerStats stats;
  std::atomic<std::uint64_t> next_ws_id{1};
  bool running = false;
  /// TLS (serve.tls_cert and serve.tls_key set): every connection is https / wss.
  std::optional<net::ssl::context> tls;

  void accept();

  /// Host, Origin, token: nullopt when the request may go on, else the reply that refuses it.
  std::optional<Reply> admit(const http::request<http::string_body>& req, std::string_view query, bool& set_cookie) const {
    const std::string host(req[http::field::host]);
    const std::string name = hostName(host);
    const bool host_ok = !host.empty() && (isLoopback(name) || name == lower(address) ||
                                           std::find(allow_hosts.begin(), allow_hosts.end(), "*") != allow_hosts.end() ||
                                           std::find(allow_hosts.begin(), allow_hosts.end(), name) != allow_hosts.end());
    if (!host_ok) return Reply::error(403, "Host '" + host + "' is not this server (serve.allow_host lists more names)");
    const auto origin = sv(req[http::field::origin]);
    if (!origin.empty() && !originAllowed(origin, host)) return Reply::error(403, "Origin '" + std::string(origin) + "' is not allowed (serve.allow_origin)");
    if (token.empty()) return std::nullopt;
    if (const auto auth = sv(req[http::field::authorization]); auth.starts_with("Bearer ") && sameToken(std::string(auth.substr(7)), token))
      return std::nullopt;
    if (const auto c = cookie(sv(req[http::field::cookie]), "fa_token"); c && sameToken(*c, token)) return std::nullopt;
    if (const auto q = queryParam(query, "token"); q && sameToken(*q, token)) {
      set_cookie = true;
      return std::nullopt;
    }
    return Reply::error(401, "missing or wrong token (Authorization: Bearer, ?token= or the fa_token cookie)");
  }

  bool originAllowed(std::string_view origin, const std::string& host) const {
    if (origin == (tls ? "https://" : "http://") + host) return true;
    return std::find(allow_origins.begin(), allow_origins.end(), std::string(origin)) != allow_origins.end();
  }

  Reply staticFile(const std::string& path, const std::string& method) const {
    if (method != "GET" && method != "HEAD") return Reply::error(405, "use GET");
    if (static_dir.empty()) return Reply::error(404, "no viewer files installed");
    // Refused outright: parent segments, backslashes, absolute tricks. Then the resolved file
    // must still lie below the viewer's folder (symbolic links included).
    if (path.find("..") != std::string::npos || path.find('\\') != std::string::npos || path.empty() || path[0] != '/')
      return Reply::error(400, "bad path");
    std::filesystem::path rel = path == "/" ? "index.html" : path.substr(1);
    std::error_code ec;
    const auto root = std::filesystem::weakly_canonical(static_dir, ec);
    const auto file = std::filesystem::weakly_canonical(root / rel, ec);
    if (ec) return Reply::error(404, "not found: " + path);
    const auto r = root.string(), f = file.string();
    if (f.size() <= r.size() || f.compare(0, r.size(), r) != 0 || f[r.size()] != '/') return Reply::error(400, "bad path");
    if (!std::filesystem::is_regular_file(file, ec)) return Reply::error(404, "not found: " + path);
    std::ifstream in(file, std::ios::binary);
    std::ostringstream ss;
    ss << in.rdbuf();
    return {200, mimeType(file), ss.str()};
  }

  template <class Body>
  void decorate(http::response<Body>& res, const http::request<http::string_body>& req) const {
    res.set(http::field::server, "findanything");
    res.set("X-Content-Type-Options", "nosniff");
    const auto origin = req[http::field::origin];
    if (!origin.empty() && std::find(allow_origins.begin(), allow_origins.end(), std::string(origin)) != allow_origins.end()) {
      res.set(http::field::access_control_allow_origin, origin);
      res.set(http::field::vary, "Origin");
      res.set(http::field::access_control_allow_credentials, "true");
    }
  }

  http::response<http::string_body> respond(const http::request<http::string_body>& req) {
    ++stats.requests;
    const std::string target(req.target());
    const auto qpos = target.find('?');
    const std::string_view query = qpos == std::string::npos ? std::string_view() : std::string_view(target).substr(qpos + 1);
    bool set_cookie = false;
    Reply reply;
    if (auto refused = admit(req, query, set_cookie)) {
      ++stats.rejected;
      reply = std::move(*refused);
    } else if (req.method() == http::verb::options) {
      reply = {204, "text/plain", ""};
    } else if (const auto path = percentDecode(std::string_view(target).substr(0, qpos)); !path) {
      reply = Reply::error(400, "bad percent-encoding in the path");
    } else if (path->starts_with("/api/")) {
      reply = api(Request{std::string(req.method_string()), *path, req.body()});
    } else {
      reply = staticFile(*path, std::string(req.method_string()));
    }
    http::response<http::string_body> res{http::status(reply.status), req.version()};
    decorate(res, req);
    if (req.method() == http::verb::options) {
      res.set(http::field::access_control_allow_methods, "GET, POST, OPTIONS");
      res.set(http::field::access_control_allow_headers, "Authorization, Content-Type");
    }
    res.set(http::field::content_type, reply.content_type);
    if (path_is_api(target)) res.set(http::field::cache_control, "no-store");
    if (set_cookie) res.set(http::field::set_cookie, "fa_token=" + token + "; Path=/; HttpOnly; SameSite=Strict" + (tls ? "; Secure" : ""));
    if (req.method() != http::verb::head) res.body() = std::move(reply.body);
    res.prepare_payload();
    res.keep_alive(req.keep_alive());
    return res;
  }
  static bool path_is_api(const std::string& target) { return target.rfind("/api/", 0) == 0; }
};

namespace {

/// The connection under HTTP: plain TCP, or TLS over it (serve.tls_cert).
using PlainStream = beast::tcp_stream;
using TlsStream = beast::ssl_stream<beast::tcp_stream>;
template <class Stream>
constexpr bool kTls = std::is_same_v<Stream, TlsStream>;

/// A WebSocket client: reads messages to the handler, writes queued messages one at a time
/// on its strand. The queue is bounded (bytes): past the bound the client is closed with
/// 1008 (policy): the protocol layer coalesces before it queues.
template <class Stream>
class WsSession : public WsConnection, public std::enable_shared_from_this<WsSession<Stream>> {
 public:
  WsSession(Stream&& s, HttpServer::Impl& srv) : ws_(std::move(s)), srv_(srv), id_(srv.next_ws_id++) {}
  using std::enable_shared_from_this<WsSession<Stream>>::shared_from_this;

  void run(http::request<http::string_body> req, std::string subprotocol) {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.read_message_max(srv_.cfg.ws_message_limit);
    ws_.set_option(websocket::stream_base::decorator([sp = std::move(subprotocol)](websocket::response_type& res) {
      res.set(http::field::server, "findanything");
      if (!sp.empty()) res.set(http::field::sec_websocket_protocol, sp);
    }));
    ws_.async_accept(req, [self = shared_from_this()](beast::error_code ec) {
      if (ec) return;
      self->open_ = true;
      ++self->srv_.stats.ws_clients;
      if (self->srv_.ws.open) self->srv_.ws.open(self);
      self->read();
    });
  }

  bool send(std::string message, bool binary) override {
    if (closed_) return false;
    queued_bytes_ += message.size();  // counted at once: the caller's backpressure check sees it
    net::post(ws_.get_executor(), [self = shared_from_this(), m = std::move(message), binary]() mutable {
      if (self->closed_) {
        self->queued_bytes_ -= m.size();
        return;
      }
      self->queue_.emplace_back(std::move(m), binary);
      if (self->queued_bytes_ > kMaxQueuedBytes) return self->close(1008, "send queue full: client too slow");
      if (self->queue_.size() == 1) self->write();
    });
    return true;
  }

  void close(int code, const std::string& reason) override {
    net::post(ws_.get_executor(), [self = shared_from_this(), code, reason] {
      if (self->closed_) return;
      self->closed_ = true;
      self->ws_.async_close(websocket::close_reason(websocket::close_code(code), reason), [self](beast::error_code) { self->finish(); });
    });
  }
  std::uint64_t id() const override { return id_; }
  std::size_t queuedBytes() const override { return queued_bytes_.load(); }

 private:
  static constexpr std::size_t kMaxQueuedBytes = std::size_t(256) << 20;

  void read() {
    ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->finish();
      const std::string msg = beast::buffers_to_string(self->buffer_.data());
      self->buffer_.consume(self->buffer_.size());
      if (self->srv_.ws.message) self->srv_.ws.message(self, msg, !self->ws_.got_text());
      self->read();
    });
  }

  void write() {
    auto& [msg, binary] = queue_.front();
    ws_.binary(binary);
    ws_.async_write(net::buffer(msg), [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->finish();
      self->queued_bytes_ -= self->queue_.front().first.size();
      self->queue_.pop_front();
      if (!self->queue_.empty() && !self->closed_) self->write();
    });
  }

  void finish() {
    closed_ = true;
    if (open_) {
      open_ = false;
      --srv_.stats.ws_clients;
      if (srv_.ws.closed) srv_.ws.closed(shared_from_this());
    }
  }

  websocket::stream<Stream> ws_;
  HttpServer::Impl& srv_;
  std::uint64_t id_;
  beast::flat_buffer buffer_;
  std::deque<std::pair<std::string, bool>> queue_;
  std::atomic<std::size_t> queued_bytes_{0};
  std::atomic<bool> closed_{false};
  bool open_ = false;
};

template <class Stream>
class HttpSession : public std::enable_shared_from_this<HttpSession<Stream>> {
 public:
  HttpSession(tcp::socket&& s, HttpServer::Impl& srv) requires(!kTls<Stream>) : stream_(std::move(s)), srv_(srv) {}
  HttpSession(tcp::socket&& s, HttpServer::Impl& srv) requires(kTls<Stream>) : stream_(std::move(s), *srv.tls), srv_(srv) {}
  using std::enable_shared_from_this<HttpSession<Stream>>::shared_from_this;
  void run() {
    net::dispatch(stream_.get_executor(), [self = shared_from_this()] {
      if constexpr (kTls<Stream>) {
        // The TLS handshake first, within the same timeout (a plain-HTTP client fails here).
        beast::get_lowest_layer(self->stream_).expires_after(std::chrono::milliseconds(std::int64_t(self->srv_.cfg.timeout_s * 1000)));
        self->stream_.async_handshake(net::ssl::stream_base::server, [self](beast::error_code ec) {
          if (ec) {
            ++self->srv_.stats.tls_failures;
            return;
          }
          self->read();
        });
      } else {
        self->read();
      }
    });
  }

 private:
  /// Ends the connection after the last reply: a TCP half-close, or TLS's close_notify first.
  void shutdown() {
    if constexpr (kTls<Stream>) {
      beast::get_lowest_layer(stream_).expires_after(std::chrono::seconds(2));
      stream_.async_shutdown([self = shared_from_this()](beast::error_code) {});
    } else {
      beast::error_code e;
      stream_.socket().shutdown(tcp::socket::shutdown_send, e);
    }
  }

  void read() {
    parser_.emplace();
    parser_->body_limit(srv_.cfg.body_limit);
    parser_->header_limit(16 * 1024);
    beast::get_lowest_layer(stream_).expires_after(std::chrono::milliseconds(std::int64_t(srv_.cfg.timeout_s * 1000)));
    http::async_read(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code ec, std::size_t) { self->onRead(ec); });
  }

  void onRead(beast::error_code ec) {
    if (ec == http::error::body_limit) return fail(413, fmt::format("request body over {} bytes (serve.body_limit)", srv_.cfg.body_limit));
    if (ec == http::error::header_limit) return fail(431, "request header over 16 KiB");
    if (ec == http::error::end_of_stream || ec) {
      if (ec && ec != http::error::end_of_stream && ec != beast::error::timeout && ec != net::error::operation_aborted &&
          ec != net::error::connection_reset && parser_ && parser_->is_header_done() == false && buffer_.size() > 0)
        return fail(400, "malformed HTTP request");
      return shutdown();
    }
    auto req = parser_->release();
    if (websocket::is_upgrade(req)) return upgrade(std::move(req));
    auto res = std::make_shared<http::response<http::string_body>>(srv_.respond(req));
    write(res);
  }

  void upgrade(http::request<http::string_body> req) {
    const std::string target(req.target());
    const auto qpos = target.find('?');
    bool set_cookie = false;
    std::optional<Reply> refused = srv_.admit(req, qpos == std::string::npos ? std::string_view() : std::string_view(target).substr(qpos + 1), set_cookie);
    if (!refused && (!srv_.ws.open || target.substr(0, qpos) != srv_.ws.path)) refused = Reply::error(404, "no WebSocket endpoint at " + target.substr(0, qpos));
    std::string chosen;
    if (!refused && !srv_.ws.subprotocol.empty()) {
      const auto offered = splitList(std::string(req[http::field::sec_websocket_protocol]));
      if (std::find(offered.begin(), offered.end(), srv_.ws.subprotocol) == offered.end())
        refused = Reply::error(400, "the WebSocket subprotocol " + srv_.ws.subprotocol + " is required");
      chosen = srv_.ws.subprotocol;
    }
    if (refused) {
      ++srv_.stats.rejected;
      auto res = std::make_shared<http::response<http::string_body>>(http::status(refused->status), req.version());
      res->set(http::field::content_type, refused->content_type);
      res->body() = refused->body;
      res->prepare_payload();
      res->keep_alive(false);
      return write(res);
    }
    beast::get_lowest_layer(stream_).expires_never();
    std::make_shared<WsSession<Stream>>(std::move(stream_), srv_)->run(std::move(req), chosen);
  }

  void fail(int status, const std::string& message) {
    ++srv_.stats.rejected;
    auto res = std::make_shared<http::response<http::string_body>>(http::status(status), 11);
    res->set(http::field::server, "findanything");
    res->set(http::field::content_type, "application/json");
    res->body() = Reply::error(status, message).body;
    res->prepare_payload();
    res->keep_alive(false);
    write(res);
  }

  void write(std::shared_ptr<http::response<http::string_body>> res) {
    beast::get_lowest_layer(stream_).expires_after(std::chrono::milliseconds(std::int64_t(srv_.cfg.timeout_s * 1000)));
    http::async_write(stream_, *res, [self = shared_from_this(), res](beast::error_code ec, std::size_t) {
      if (ec) return;
      if (!res->keep_alive()) return self->shutdown();
      self->read();
    });
  }

  Stream stream_;
  HttpServer::Impl& srv_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace

void HttpServer::Impl::accept() {
  acceptor->async_accept(net::make_strand(ioc), [this](beast::error_code ec, tcp::socket s) {
    if (ec == net::error::operation_aborted) return;
    if (!ec) {
      if (tls) std::make_shared<HttpSession<TlsStream>>(std::move(s), *this)->run();
      else std::make_shared<HttpSession<PlainStream>>(std::move(s), *this)->run();
    }
    if (acceptor && acceptor->is_open()) accept();
  });
}

HttpServer::HttpServer(ServeConfig cfg, std::function<Reply(const Request&)> api, std::string static_dir, WsHandler ws)
    : impl_(std::make_unique<Impl>()) {
  cfg.validate();
  impl_->cfg = std::move(cfg);
  impl_->api = std::move(api);
  impl_->static_dir = std::move(static_dir);
  impl_->ws = std::move(ws);
  impl_->allow_origins = splitList(impl_->cfg.allow_origin);
  impl_->allow_hosts = splitList(lower(impl_->cfg.allow_host));
  const auto& l = impl_->cfg.listen;
  const auto colon = l.rfind(':');
  impl_->address = l.substr(0, colon);
  if (impl_->address.size() > 2 && impl_->address.front() == '[') impl_->address = impl_->address.substr(1, impl_->address.size() - 2);
  impl_->port = std::stoi(l.substr(colon + 1));
  impl_->token = impl_->cfg.token;
  if (impl_->token.empty() && !isLoopback(impl_->address)) impl_->token = randomToken();
  if (!impl_->cfg.tls_cert.empty()) {
    // TLS 1.2 and later only; the certificate chain and key as PEM files (what certbot or
    // `openssl req -x509` write). A file that is missing or not PEM fails here, named.
    auto& ctx = impl_->tls.emplace(net::ssl::context::tls_server);
    ctx.set_options(net::ssl::context::default_workarounds | net::ssl::context::no_sslv2 | net::ssl::context::no_sslv3 |
                    net::ssl::context::no_tlsv1 | net::ssl::context::no_tlsv1_1 | net::ssl::context::single_dh_use);
    boost::system::error_code ec;
    auto readable = [](const std::string& f, const char* field) {
      std::ifstream in(f);
      if (!in) throw std::runtime_error(fmt::format("serve.{} {}: cannot read the file", field, f));
    };
    readable(impl_->cfg.tls_cert, "tls_cert");
    readable(impl_->cfg.tls_key, "tls_key");
    ctx.use_certificate_chain_file(impl_->cfg.tls_cert, ec);
    if (ec) throw std::runtime_error(fmt::format("serve.tls_cert {}: not a PEM certificate chain ({})", impl_->cfg.tls_cert, ec.message()));
    ctx.use_private_key_file(impl_->cfg.tls_key, net::ssl::context::pem, ec);
    if (ec)
      throw std::runtime_error(fmt::format("serve.tls_key {}: not a PEM private key of the certificate in {} ({})", impl_->cfg.tls_key,
                                           impl_->cfg.tls_cert, ec.message()));
    if (SSL_CTX_check_private_key(ctx.native_handle()) != 1)
      throw std::runtime_error(fmt::format("serve.tls_key {}: does not match the certificate in {}", impl_->cfg.tls_key, impl_->cfg.tls_cert));
  }
}

HttpServer::~HttpServer() { stop(); }

int HttpServer::start() {
  auto& I = *impl_;
  boost::system::error_code ec;
  const auto addr = net::ip::make_address(I.address == "localhost" ? "127.0.0.1" : I.address, ec);
  if (ec) throw std::runtime_error(fmt::format("serve.listen {}: '{}' is not an IP address", I.cfg.listen, I.address));
  I.acceptor.emplace(I.ioc);
  const tcp::endpoint ep(addr, static_cast<unsigned short>(I.port));
  I.acceptor->open(ep.protocol(), ec);
  if (!ec) I.acceptor->set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) I.acceptor->bind(ep, ec);
  if (!ec) I.acceptor->listen(net::socket_base::max_listen_connections, ec);
  if (ec) throw std::runtime_error(fmt::format("serve.listen {}: cannot listen there: {}", I.cfg.listen, ec.message()));
  I.port = I.acceptor->local_endpoint().port();
  I.accept();
  I.running = true;
  // The I/O threads never take Ctrl-C or TERM: the thread that waits for them does (fa serve).
  sigset_t stop = stopSignals(), old;
  pthread_sigmask(SIG_BLOCK, &stop, &old);
  for (int i = 0; i < I.cfg.threads; ++i)
    I.threads.emplace_back([&I] {
      niceThisThread(I.cfg.io_nice);  // below the mapper (serve.io_nice)
      I.ioc.run();
    });
  pthread_sigmask(SIG_SETMASK, &old, nullptr);
  return I.port;
}

void HttpServer::stop() {
  auto& I = *impl_;
  if (!I.running) return;
  I.running = false;
  net::post(I.ioc, [&I] {
    boost::system::error_code ec;
    if (I.acceptor) I.acceptor->close(ec);
  });
  I.ioc.stop();
  for (auto& t : I.threads) t.join();
  I.threads.clear();
}

int HttpServer::port() const { return impl_->port; }
const std::string& HttpServer::token() const { return impl_->token; }
const ServerStats& HttpServer::stats() const { return impl_->stats; }

std::string HttpServer::url() const {
  const auto& a = impl_->address;
  const std::string host = a == "0.0.0.0" ? "127.0.0.1" : (a.find(':') != std::string::npos ? "[" + a + "]" : a);
  return fmt::format("{}://{}:{}/{}", impl_->tls ? "https" : "http", host, impl_->port, impl_->token.empty() ? "" : "?token=" + impl_->token);
}

}  // namespace fa::serve
