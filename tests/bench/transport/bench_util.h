// What the three transport benchmark programs share, so that hilumi and the
// raw DDS programs are measured in exactly the same way: the round-trip loop
// (pacing, warm-up, timeouts, percentiles), the throughput counters and the
// one-line CSV outputs. No DDS and no hilumi code in here: the raw programs
// include it too.
//
// Threading: RoundTripLoop and PrintRoundTripCsv run on the caller's thread;
// ThroughputCounter::Record may be called from one thread at a time while
// Snapshot is called from another.
#ifndef HILUMI_TESTS_BENCH_TRANSPORT_BENCH_UTIL_H_
#define HILUMI_TESTS_BENCH_TRANSPORT_BENCH_UTIL_H_

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace hilumi::bench {

using Clock = std::chrono::steady_clock;

inline int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch())
      .count();
}

// Bytes of one image for --payload: two of them go in each request (and in
// each throughput sample).
inline size_t ImageBytes(const std::string& payload) {
  if (payload == "jpeg20k") return 20000;         // a 224x224 JPEG at usual quality
  if (payload == "raw224") return 224 * 224 * 3;  // 150528: an uncompressed 224x224 RGB frame
  std::fprintf(stderr, "--payload must be jpeg20k or raw224, got '%s'\n", payload.c_str());
  std::exit(2);
}

// Deterministic, incompressible image bytes (no middleware compresses, but
// zero pages would flatter nothing either way; this is what a JPEG looks like).
inline std::vector<uint8_t> ImageData(size_t n, uint32_t seed) {
  std::vector<uint8_t> bytes(n);
  std::mt19937 rng(seed);
  for (auto& b : bytes) b = static_cast<uint8_t>(rng());
  return bytes;
}

// The reply: N chunks of T actions (10 x 20 ActionPose of 8 doubles).
inline constexpr int kReplyChunks = 10;
inline constexpr int kReplyChunkLength = 20;

// SIGINT/SIGTERM end repliers and subscribers cleanly (they print their counts).
inline std::atomic<bool>& StopFlag() {
  static std::atomic<bool> stop{false};
  return stop;
}
inline void InstallStopHandlers() {
  std::signal(SIGINT, [](int) { StopFlag().store(true); });
  std::signal(SIGTERM, [](int) { StopFlag().store(true); });
}
// Sleeps until stopped or `lifetime_s` passed; returns true if stopped by a signal.
inline bool WaitForStop(double lifetime_s) {
  const auto end = Clock::now() + std::chrono::duration<double>(lifetime_s);
  while (!StopFlag().load() && Clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return StopFlag().load();
}

// ------------------------------------------------------------ round trips --

enum class Outcome { kOk, kTimeout, kError };

struct Trip {
  Outcome outcome = Outcome::kOk;
  int64_t rtt_ns =
      0;  // from just before the request is handed to the middleware to the reply decoded
};

struct RoundTripOptions {
  std::string payload = "jpeg20k";
  double rate_hz = 0;         // 0 = back-to-back
  int count = 2000;           // measured round trips
  int warmup = 20;            // round trips before measuring (not recorded)
  double max_seconds = 60;    // stop measuring after this long, whatever the count
  int timeout_ms = 2000;      // one round trip's deadline
  double first_reply_s = 20;  // how long to retry until the very first reply comes
};

struct RoundTripResult {
  int requested = 0;
  int ok = 0, timeouts = 0, errors = 0;
  int over_50ms = 0;          // successful trips slower than 50 ms: what a stall looks like
  int first_tries = 0;        // requests sent until the first reply came (250 ms each)
  double first_reply_ms = 0;  // from the first of them to that reply
  double seconds = 0;
  std::vector<int64_t> rtt_ns;  // successful trips, in order
  std::string first_error;
};

// Runs one round trip per call of `once(sequence, timeout)`, which must send
// one request and wait for its reply (or the timeout). Sequence numbers start
// at 1 and never repeat, so a raw program can drop late replies by number.
template <typename Once>
RoundTripResult RoundTripLoop(const RoundTripOptions& o, Once&& once) {
  RoundTripResult r;
  uint64_t sequence = 0;
  // Discovery and the first sample of a fresh volatile writer may be lost
  // (the remote reader has not discovered it yet): retry briefly until the
  // first reply, then warm up.
  const auto first_start = Clock::now();
  const auto first_end = first_start + std::chrono::duration<double>(o.first_reply_s);
  bool got_first = false;
  while (Clock::now() < first_end) {
    ++r.first_tries;
    Trip t = once(++sequence, std::chrono::milliseconds(250));
    if (t.outcome == Outcome::kOk) {
      got_first = true;
      break;
    }
  }
  r.first_reply_ms = std::chrono::duration<double, std::milli>(Clock::now() - first_start).count();
  if (!got_first) {
    r.first_error = "no reply within " + std::to_string(o.first_reply_s) + " s";
    return r;
  }
  for (int i = 0; i < o.warmup; ++i)
    (void)once(++sequence, std::chrono::milliseconds(o.timeout_ms));

  r.requested = o.count;
  r.rtt_ns.reserve(o.count);
  const auto start = Clock::now();
  const auto end = start + std::chrono::duration<double>(o.max_seconds);
  const auto period = o.rate_hz > 0 ? std::chrono::duration_cast<Clock::duration>(
                                          std::chrono::duration<double>(1.0 / o.rate_hz))
                                    : Clock::duration::zero();
  auto next = start;
  for (int i = 0; i < o.count; ++i) {
    if (Clock::now() >= end) break;
    if (o.rate_hz > 0) {
      std::this_thread::sleep_until(next);
      // A slow trip does not cause a burst to catch up: the next request
      // leaves one period after the previous one or at once, whichever is later.
      next = std::max(next + period, Clock::now());
    }
    Trip t = once(++sequence, std::chrono::milliseconds(o.timeout_ms));
    switch (t.outcome) {
      case Outcome::kOk:
        ++r.ok;
        r.rtt_ns.push_back(t.rtt_ns);
        if (t.rtt_ns > 50'000'000) ++r.over_50ms;
        break;
      case Outcome::kTimeout:
        ++r.timeouts;
        break;
      case Outcome::kError:
        ++r.errors;
        break;
    }
  }
  r.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return r;
}

inline double PercentileUs(std::vector<int64_t> v, double q) {
  if (v.empty()) return -1;
  std::sort(v.begin(), v.end());
  // Nearest-rank percentile.
  size_t rank = static_cast<size_t>(q * static_cast<double>(v.size()) + 0.999999);
  rank = std::clamp<size_t>(rank, 1, v.size());
  return static_cast<double>(v[rank - 1]) / 1000.0;
}

inline const char* RoundTripCsvHeader() {
  return "kind,impl,requester,replier,config,payload,rate,requested,ok,timeouts,errors,"
         "p50_us,p90_us,p99_us,max_us,mean_us,over_50ms,seconds,first_tries,first_reply_ms";
}

// One CSV line on stdout (the header too if HILUMI_BENCH_HEADER is set).
inline void PrintRoundTripCsv(const std::string& impl, const std::string& requester,
                              const std::string& replier, const std::string& config,
                              const RoundTripOptions& o, const RoundTripResult& r) {
  if (std::getenv("HILUMI_BENCH_HEADER") != nullptr) std::printf("%s\n", RoundTripCsvHeader());
  double mean = 0;
  for (int64_t x : r.rtt_ns) mean += static_cast<double>(x);
  mean = r.rtt_ns.empty() ? -1 : mean / static_cast<double>(r.rtt_ns.size()) / 1000.0;
  const double max_us =
      r.rtt_ns.empty()
          ? -1
          : static_cast<double>(*std::max_element(r.rtt_ns.begin(), r.rtt_ns.end())) / 1000.0;
  const std::string rate = o.rate_hz > 0 ? std::to_string(static_cast<int>(o.rate_hz)) : "max";
  std::printf("rtt,%s,%s,%s,%s,%s,%s,%d,%d,%d,%d,%.1f,%.1f,%.1f,%.1f,%.1f,%d,%.2f,%d,%.1f\n",
              impl.c_str(), requester.c_str(), replier.c_str(), config.c_str(), o.payload.c_str(),
              rate.c_str(), r.requested, r.ok, r.timeouts, r.errors, PercentileUs(r.rtt_ns, 0.50),
              PercentileUs(r.rtt_ns, 0.90), PercentileUs(r.rtt_ns, 0.99), max_us, mean, r.over_50ms,
              r.seconds, r.first_tries, r.first_reply_ms);
  std::fflush(stdout);
  if (!r.first_error.empty()) std::fprintf(stderr, "round trips: %s\n", r.first_error.c_str());
}

// -------------------------------------------------------------- throughput --

// Counts received samples by frame number: gaps are frames never seen
// between the first and the last one received.
class ThroughputCounter {
 public:
  void Record(uint64_t frame, size_t bytes) {
    const int64_t now = NowNs();
    std::lock_guard<std::mutex> lock(mutex_);
    if (received_ == 0) {
      first_ns_ = now;
      min_frame_ = frame;
      max_frame_ = frame;
    }
    last_ns_ = now;
    if (frame <= max_frame_ && received_ > 0) {
      ++out_of_order_;  // a duplicate or a late one; not a new frame
    } else {
      max_frame_ = frame;
    }
    min_frame_ = std::min(min_frame_, frame);
    ++received_;
    bytes_ += bytes;
  }

  struct Snapshot {
    uint64_t received = 0, out_of_order = 0, gaps = 0, bytes = 0;
    uint64_t first_frame = 0, last_frame = 0;
    int64_t first_ns = 0, last_ns = 0;
  };
  Snapshot Get() const {
    std::lock_guard<std::mutex> lock(mutex_);
    Snapshot s;
    s.received = received_;
    s.out_of_order = out_of_order_;
    s.bytes = bytes_;
    s.first_frame = min_frame_;
    s.last_frame = max_frame_;
    s.first_ns = first_ns_;
    s.last_ns = last_ns_;
    const uint64_t unique = received_ - out_of_order_;
    s.gaps = received_ == 0 ? 0 : (max_frame_ - min_frame_ + 1) - unique;
    return s;
  }

 private:
  mutable std::mutex mutex_;
  uint64_t received_ = 0, out_of_order_ = 0, bytes_ = 0;
  uint64_t min_frame_ = 0, max_frame_ = 0;
  int64_t first_ns_ = 0, last_ns_ = 0;
};

// Waits until samples have come and then stopped for `idle_s`, or a signal,
// or `lifetime_s`; returns the final counts.
inline ThroughputCounter::Snapshot WaitForStreamEnd(const ThroughputCounter& counter, double idle_s,
                                                    double lifetime_s) {
  const auto end = Clock::now() + std::chrono::duration<double>(lifetime_s);
  while (!StopFlag().load() && Clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const auto s = counter.Get();
    if (s.received > 0 && static_cast<double>(NowNs() - s.last_ns) / 1e9 > idle_s) break;
  }
  return counter.Get();
}

inline const char* ThroughputCsvHeader() {
  return "kind,impl,publisher,subscriber,config,profile,received,gaps,out_of_order,mw_lost,"
         "seconds,samples_per_s,mb_per_s";
}

inline void PrintThroughputCsv(const std::string& impl, const std::string& publisher,
                               const std::string& subscriber, const std::string& config,
                               const std::string& profile, const ThroughputCounter::Snapshot& s,
                               uint64_t middleware_lost) {
  if (std::getenv("HILUMI_BENCH_HEADER") != nullptr) std::printf("%s\n", ThroughputCsvHeader());
  const double seconds = static_cast<double>(s.last_ns - s.first_ns) / 1e9;
  const double rate = seconds > 0 ? static_cast<double>(s.received - 1) / seconds : 0;
  const double mbps = seconds > 0 ? static_cast<double>(s.bytes) / seconds / 1e6 : 0;
  std::printf("tput,%s,%s,%s,%s,%s,%llu,%llu,%llu,%llu,%.2f,%.0f,%.1f\n", impl.c_str(),
              publisher.c_str(), subscriber.c_str(), config.c_str(), profile.c_str(),
              static_cast<unsigned long long>(s.received), static_cast<unsigned long long>(s.gaps),
              static_cast<unsigned long long>(s.out_of_order),
              static_cast<unsigned long long>(middleware_lost), seconds, rate, mbps);
  std::fflush(stdout);
}

struct PublishResult {
  uint64_t written = 0, errors = 0;
  int64_t max_write_ns = 0;         // the slowest write() call, failed or not
  int64_t max_failed_write_ns = 0;  // the slowest failed one (did it block first?)
  double seconds = 0;
};

// Calls `write(frame)` (true = written) back-to-back, or at `rate_hz` if > 0,
// for `duration_s`, timing every call. Frame numbers count every attempt, so
// a failed write shows up as a gap at the subscriber too.
template <typename Write>
PublishResult PublishLoop(double duration_s, double rate_hz, Write&& write) {
  PublishResult r;
  const auto start = Clock::now();
  const auto end = start + std::chrono::duration<double>(duration_s);
  const auto period = rate_hz > 0 ? std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(1.0 / rate_hz))
                                  : Clock::duration::zero();
  auto next = start;
  for (uint64_t frame = 0;; ++frame) {
    if (rate_hz > 0) {
      std::this_thread::sleep_until(next);
      next += period;
    }
    const auto t0 = Clock::now();
    if (t0 >= end) break;
    const bool ok = write(frame);
    const int64_t took =
        std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - t0).count();
    r.max_write_ns = std::max(r.max_write_ns, took);
    if (ok) {
      ++r.written;
    } else {
      ++r.errors;
      r.max_failed_write_ns = std::max(r.max_failed_write_ns, took);
    }
  }
  r.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return r;
}

inline const char* PublisherCsvHeader() {
  return "kind,impl,publisher,config,profile,written,write_errors,seconds,written_per_s,"
         "max_write_ms,max_failed_write_ms";
}

// The publisher's line: what it wrote, so the script can count drops as
// written - received for reliable profiles.
inline void PrintPublisherCsv(const std::string& impl, const std::string& publisher,
                              const std::string& config, const std::string& profile,
                              const PublishResult& r) {
  if (std::getenv("HILUMI_BENCH_HEADER") != nullptr) std::printf("%s\n", PublisherCsvHeader());
  std::printf("pub,%s,%s,%s,%s,%llu,%llu,%.2f,%.0f,%.3f,%.3f\n", impl.c_str(), publisher.c_str(),
              config.c_str(), profile.c_str(), static_cast<unsigned long long>(r.written),
              static_cast<unsigned long long>(r.errors), r.seconds,
              r.seconds > 0 ? static_cast<double>(r.written) / r.seconds : 0,
              static_cast<double>(r.max_write_ns) / 1e6,
              static_cast<double>(r.max_failed_write_ns) / 1e6);
  std::fflush(stdout);
}

}  // namespace hilumi::bench

#endif  // HILUMI_TESTS_BENCH_TRANSPORT_BENCH_UTIL_H_
