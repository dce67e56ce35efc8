// A small HTTP server for a hilumi process: GET /metrics (the registry in
// Prometheus text format), GET /healthz (200 "ok" or 503 with the reason),
// and any extra GET/POST routes a component adds (the coordinator's
// dashboard). Built on cpp-httplib; one listening thread plus httplib's
// bounded worker pool, whatever the number of scrapers.
//
// Threading: Create() starts serving before it returns; handlers run on
// httplib's threads, so what they read must be thread-safe. The destructor
// stops the server and joins its threads.
#ifndef HILUMI_METRICS_HTTP_ENDPOINT_H_
#define HILUMI_METRICS_HTTP_ENDPOINT_H_

#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "hilumi/base/status.h"
#include "hilumi/metrics/registry.h"

namespace httplib {
class Server;
}

namespace hilumi::metrics {

// What /healthz says: OK = 200 "ok"; otherwise 503 with the status message.
using HealthFn = std::function<Status()>;

struct HttpOptions {
  std::string address = "127.0.0.1";  // interface to bind; "0.0.0.0" for every one
  int port = 0;                       // 0 = any free port (see HttpEndpoint::port())
  // Adds a component's own routes (the coordinator's dashboard); called in
  // Create() before the server starts, so no request can race the route table.
  std::function<void(httplib::Server&)> add_routes = nullptr;
};

class HttpEndpoint {
 public:
  // `registry` must outlive the endpoint.
  static Result<std::unique_ptr<HttpEndpoint>> Create(const HttpOptions& options,
                                                      const MetricsRegistry& registry,
                                                      HealthFn health);
  ~HttpEndpoint();
  HttpEndpoint(const HttpEndpoint&) = delete;
  HttpEndpoint& operator=(const HttpEndpoint&) = delete;

  int port() const { return port_; }
  // "http://<address>:<port>".
  std::string url() const;

 private:
  HttpEndpoint() = default;
  std::unique_ptr<httplib::Server> server_;
  std::thread thread_;
  std::string address_;
  int port_ = 0;
};

}  // namespace hilumi::metrics

#endif  // HILUMI_METRICS_HTTP_ENDPOINT_H_
