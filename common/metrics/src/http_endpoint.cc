#include "hilumi/metrics/http_endpoint.h"

#include <httplib.h>
#include <sys/socket.h>

#include <chrono>

namespace hilumi::metrics {

Result<std::unique_ptr<HttpEndpoint>> HttpEndpoint::Create(const HttpOptions& options,
                                                           const MetricsRegistry& registry,
                                                           HealthFn health) {
  if (options.port < 0 || options.port > 65535) {
    return InvalidArgumentError("HTTP port must be 0..65535, got " + std::to_string(options.port));
  }
  std::unique_ptr<HttpEndpoint> self(new HttpEndpoint());
  self->server_ = std::make_unique<httplib::Server>();
  httplib::Server& s = *self->server_;
  s.set_read_timeout(5, 0);
  s.set_write_timeout(5, 0);
  s.set_keep_alive_timeout(5);
  // httplib's default also sets SO_REUSEPORT, with which a second process
  // binds the same port without error and steals half the scrapes.
  s.set_socket_options([](int sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  });
  const MetricsRegistry* reg = &registry;
  s.Get("/metrics", [reg](const httplib::Request&, httplib::Response& res) {
    res.set_content(reg->Render(), "text/plain; version=0.0.4; charset=utf-8");
  });
  s.Get("/healthz", [health](const httplib::Request&, httplib::Response& res) {
    const Status st = health ? health() : Status::Ok();
    res.status = st.ok() ? 200 : 503;
    res.set_content(st.ok() ? "ok\n" : st.message() + "\n", "text/plain; charset=utf-8");
  });
  if (options.add_routes) options.add_routes(s);
  if (options.port == 0) {
    self->port_ = s.bind_to_any_port(options.address);
    if (self->port_ <= 0) {
      return UnavailableError("HTTP: cannot bind any port on " + options.address);
    }
  } else {
    if (!s.bind_to_port(options.address, options.port)) {
      return UnavailableError("HTTP: cannot bind " + options.address + ":" +
                              std::to_string(options.port) + " (in use, or not this host's?)");
    }
    self->port_ = options.port;
  }
  self->address_ = options.address;
  self->thread_ = std::thread([raw = &s] { raw->listen_after_bind(); });
  // stop() before the listening loop has started is lost and the loop then
  // runs for ever; so Create returns only once it runs (or fails after 5 s).
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (!s.is_running()) {
    if (std::chrono::steady_clock::now() > end) {
      return UnavailableError("HTTP: the server on port " + std::to_string(self->port_) +
                              " did not start within 5 s");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return self;
}

HttpEndpoint::~HttpEndpoint() {
  if (server_) server_->stop();
  if (thread_.joinable()) thread_.join();
}

std::string HttpEndpoint::url() const { return "http://" + address_ + ":" + std::to_string(port_); }

}  // namespace hilumi::metrics
