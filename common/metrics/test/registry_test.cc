#include "hilumi/metrics/registry.h"

#include <gtest/gtest.h>

#include <string>

namespace hilumi::metrics {
namespace {

TEST(Registry, RendersCountersWithHelpTypeAndEscapedLabels) {
  MetricsRegistry m;
  auto c = m.AddCounter("hilumi_errors_total", "Requests refused\nper cause",
                        {{"cause", "bad \"jpeg\"\\x"}});
  ASSERT_TRUE(c.ok());
  (*c)->Increment(3);
  EXPECT_EQ(m.Render(),
            "# HELP hilumi_errors_total Requests refused\\nper cause\n"
            "# TYPE hilumi_errors_total counter\n"
            "hilumi_errors_total{cause=\"bad \\\"jpeg\\\"\\\\x\"} 3\n");
}

TEST(Registry, SameNameAndLabelsGiveTheSameSeries) {
  MetricsRegistry m;
  Counter* a = *m.AddCounter("x_total", "h", {{"k", "v"}});
  Counter* b = *m.AddCounter("x_total", "h", {{"k", "v"}});
  EXPECT_EQ(a, b);
  EXPECT_NE(a, *m.AddCounter("x_total", "h", {{"k", "w"}}));
}

TEST(Registry, RefusesBadNamesLabelsAndMixedTypes) {
  MetricsRegistry m;
  EXPECT_FALSE(m.AddCounter("errors", "h").ok());  // counters end in _total
  EXPECT_FALSE(m.AddGauge("9lives", "h").ok());
  EXPECT_FALSE(m.AddGauge("g", "h", {{"le", "1"}}).ok());
  EXPECT_FALSE(m.AddGauge("g", "h", {{"bad-name", "1"}}).ok());
  ASSERT_TRUE(m.AddGauge("depth", "h", {{"kind", "policy"}}).ok());
  EXPECT_FALSE(m.AddGauge("depth", "h", {{"other", "policy"}}).ok());
  EXPECT_FALSE(m.AddHistogram("depth", "h", {1, 2}, {{"kind", "x"}}).ok());
  EXPECT_FALSE(m.AddHistogram("lat", "h", {2, 1}).ok());
}

TEST(Registry, HistogramBucketsAreCumulativeWithInfSumAndCount) {
  MetricsRegistry m;
  Histogram* h = *m.AddHistogram("lat_ms", "latency", {1, 10});
  h->Observe(0.5);
  h->Observe(1.0);  // le is inclusive
  h->Observe(5);
  h->Observe(50);
  EXPECT_EQ(m.Render(),
            "# HELP lat_ms latency\n# TYPE lat_ms histogram\n"
            "lat_ms_bucket{le=\"1\"} 2\nlat_ms_bucket{le=\"10\"} 3\n"
            "lat_ms_bucket{le=\"+Inf\"} 4\nlat_ms_sum 56.5\nlat_ms_count 4\n");
}

TEST(Registry, CallbackCounterIsReadAtRenderAndMustEndInTotal) {
  MetricsRegistry m;
  uint64_t n = 1;
  EXPECT_FALSE(m.AddCallbackCounter("dropped", "d", {}, [&] { return n; }).ok());
  ASSERT_TRUE(m.AddCallbackCounter("dropped_total", "d", {}, [&] { return n; }).ok());
  n = 5;
  const std::string text = m.Render();
  EXPECT_NE(text.find("# TYPE dropped_total counter\ndropped_total 5\n"), std::string::npos)
      << text;
}

TEST(Registry, CallbackGaugeIsReadAtRender) {
  MetricsRegistry m;
  double depth = 2;
  ASSERT_TRUE(m.AddCallbackGauge("queue", "q", {}, [&] { return depth; }).ok());
  depth = 7;
  EXPECT_NE(m.Render().find("queue 7\n"), std::string::npos);
}

}  // namespace
}  // namespace hilumi::metrics
