#include "hilumi/metrics/http_endpoint.h"

#include <gtest/gtest.h>
#include <httplib.h>

#include <atomic>
#include <string>

namespace hilumi::metrics {
namespace {

TEST(HttpEndpoint, ServesMetricsAndHealthOnAPickedPort) {
  MetricsRegistry m;
  (*m.AddCounter("hits_total", "h"))->Increment();
  std::atomic<bool> healthy{true};
  auto ep = HttpEndpoint::Create(
      {}, m, [&] { return healthy ? Status::Ok() : UnavailableError("model not loaded"); });
  ASSERT_TRUE(ep.ok()) << ep.status().ToString();
  ASSERT_GT((*ep)->port(), 0);
  httplib::Client client("127.0.0.1", (*ep)->port());
  auto metrics = client.Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_EQ(metrics->status, 200);
  EXPECT_NE(metrics->body.find("hits_total 1"), std::string::npos);
  EXPECT_EQ(metrics->get_header_value("Content-Type"), "text/plain; version=0.0.4; charset=utf-8");
  auto ok = client.Get("/healthz");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  healthy = false;
  auto bad = client.Get("/healthz");
  ASSERT_TRUE(bad);
  EXPECT_EQ(bad->status, 503);
  EXPECT_EQ(bad->body, "model not loaded\n");
}

TEST(HttpEndpoint, APortInUseIsAnErrorNotACrash) {
  MetricsRegistry m;
  auto first = HttpEndpoint::Create({}, m, nullptr);
  ASSERT_TRUE(first.ok());
  auto second = HttpEndpoint::Create({"127.0.0.1", (*first)->port()}, m, nullptr);
  ASSERT_FALSE(second.ok());
  EXPECT_NE(second.status().message().find("cannot bind"), std::string::npos);
  EXPECT_FALSE(HttpEndpoint::Create({"127.0.0.1", 70000}, m, nullptr).ok());
}

}  // namespace
}  // namespace hilumi::metrics
