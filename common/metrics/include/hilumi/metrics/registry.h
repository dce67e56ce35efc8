// Counters, gauges and histograms rendered in the Prometheus text exposition
// format (version 0.0.4), for the /metrics endpoint of every hilumi process.
//
//   MetricsRegistry m;
//   Counter& errors = m.AddCounter("hilumi_server_errors_total", "Requests refused",
//                                  {{"cause", "invalid"}});
//   errors.Increment();
//   std::string text = m.Render();
//
// Metric names must match [a-zA-Z_:][a-zA-Z0-9_:]*, label names
// [a-zA-Z_][a-zA-Z0-9_]*; counters end in _total. Series of one name share
// its help text and type; every series of a name must have the same label
// names. Misuse is a programming error reported by Status at Add time, never
// a malformed exposition.
// Threading: Add* and Render from any thread; Counter/Gauge/Histogram
// updates are lock-free (histogram: one short lock) and safe from any thread.
// Objects returned by Add* live as long as the registry.
#ifndef HILUMI_METRICS_REGISTRY_H_
#define HILUMI_METRICS_REGISTRY_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::metrics {

using Labels = std::vector<std::pair<std::string, std::string>>;

class Counter {
 public:
  void Increment(uint64_t by = 1) { value_.fetch_add(by, std::memory_order_relaxed); }
  uint64_t value() const { return value_.load(std::memory_order_relaxed); }

 private:
  std::atomic<uint64_t> value_{0};
};

class Gauge {
 public:
  void Set(double v) { value_.store(v, std::memory_order_relaxed); }
  double value() const { return value_.load(std::memory_order_relaxed); }

 private:
  std::atomic<double> value_{0.0};
};

class Histogram {
 public:
  explicit Histogram(std::vector<double> upper_bounds);
  void Observe(double value);
  struct Snapshot {
    std::vector<double> bounds;
    std::vector<uint64_t> cumulative;  // per bound, then +Inf
    double sum = 0;
    uint64_t count = 0;
  };
  Snapshot snapshot() const;

 private:
  std::vector<double> bounds_;
  mutable std::mutex mutex_;
  std::vector<uint64_t> counts_;  // per bucket (not cumulative), last = +Inf
  double sum_ = 0;
  uint64_t count_ = 0;
};

class MetricsRegistry {
 public:
  MetricsRegistry() = default;
  MetricsRegistry(const MetricsRegistry&) = delete;
  MetricsRegistry& operator=(const MetricsRegistry&) = delete;

  // Each returns the series of `name` with `labels`, made on first use.
  Result<Counter*> AddCounter(const std::string& name, const std::string& help,
                              const Labels& labels = {});
  Result<Gauge*> AddGauge(const std::string& name, const std::string& help,
                          const Labels& labels = {});
  Result<Histogram*> AddHistogram(const std::string& name, const std::string& help,
                                  std::vector<double> upper_bounds, const Labels& labels = {});
  // A counter kept elsewhere (e.g. by the transport), read by `read` at each Render.
  Status AddCallbackCounter(const std::string& name, const std::string& help, const Labels& labels,
                            std::function<double()> read);
  // A gauge whose value is read by `read` at each Render (e.g. a queue depth).
  Status AddCallbackGauge(const std::string& name, const std::string& help, const Labels& labels,
                          std::function<double()> read);

  std::string Render() const;

 private:
  enum class Type { kCounter, kGauge, kHistogram };
  struct Series {
    Labels labels;
    std::unique_ptr<Counter> counter;
    std::unique_ptr<Gauge> gauge;
    std::unique_ptr<Histogram> histogram;
    std::function<double()> read;
  };
  struct Family {
    Type type;
    std::string help;
    std::vector<std::unique_ptr<Series>> series;
  };
  Result<Series*> Find(const std::string& name, const std::string& help, Type type,
                       const Labels& labels);

  mutable std::mutex mutex_;
  std::map<std::string, Family> families_;
};

// Standard latency buckets in seconds (Prometheus base unit), 0.1 ms .. 10 s.
std::vector<double> LatencyBucketsSeconds();

}  // namespace hilumi::metrics

#endif  // HILUMI_METRICS_REGISTRY_H_
