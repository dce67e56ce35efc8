// Client side of the pool benchmark (run_pool_bench.sh): times sequential
// requests, one at a time, and prints one CSV line
//   pool_rtt,<mode>,<label>,<n>,<count>,<p50_us>,<p90_us>,<p99_us>,<max_us>,<failed>
// (mode pool also prints server_queue and server_model lines: the queue_ms
// and model_ms the replies carry, in the same fields)
//
//   hilumi_pool_bench pool --dds fastdds --domain 233 --n 10 --count 1000
//     PoolClient -> a `hilumi serve` process (version "r3"), the raw
//     benchmark's request byte for byte (bench_payload.h: two 20,000-byte
//     images), N samples.
//   hilumi_pool_bench openpi --url ws://127.0.0.1:PORT --connections 1 --n 10 --count 50
//     hilumi's openpi backend with `connections` websockets against an
//     openpi-style server that returns one sample per call: N calls per
//     observation, as openpi's client makes them (connections = 1).
// The openpi one sends real 224x224 JPEG frames (about 15 KB each).
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <future>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "hilumi/inference/backend.h"
#include "hilumi/inference/pool_client.h"
#include "hilumi/transport/participant.h"
#include "transport/bench_payload.h"

namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
namespace inference = hilumi::inference;
namespace msg = hilumi::msg;

std::vector<uint8_t> Frame(int shade) {
  cv::Mat img(224, 224, CV_8UC3, cv::Scalar(shade, 200 - shade, 90));
  cv::circle(img, cv::Point(80 + shade % 60, 120), 30, cv::Scalar(20, 20, 230), cv::FILLED);
  cv::randu(img(cv::Rect(0, 0, 224, 60)), 0, 255);  // texture: the JPEG is ~15 KB
  std::vector<uint8_t> out;
  cv::imencode(".jpg", img, out, {cv::IMWRITE_JPEG_QUALITY, 90});
  return out;
}

// The raw ping-pong's request, byte for byte (two 20,000-byte images; the
// synthetic backend does not decode them).
msg::PolicyRequest PoolRequest(uint32_t n) {
  msg::PolicyRequest r = hilumi::bench::MakePolicyRequest(20000);
  r.num_samples(n);
  r.chunk_length(20);
  return r;
}

// For the openpi backend, which decodes and resizes: real 224x224 JPEGs.
msg::PolicyRequest Request(uint32_t n) {
  msg::PolicyRequest r = PoolRequest(n);
  r.observation().wrist().data(Frame(10));
  r.observation().third().data(Frame(40));
  return r;
}

void Print(const std::string& mode, const std::string& label, uint32_t n, std::vector<double> us,
           int failed) {
  std::sort(us.begin(), us.end());
  auto pct = [&](double q) {
    if (us.empty()) return -1.0;
    const size_t rank =
        std::clamp<size_t>(static_cast<size_t>(q * us.size() + 0.999999), 1, us.size());
    return us[rank - 1];
  };
  std::printf("pool_rtt,%s,%s,%u,%zu,%.1f,%.1f,%.1f,%.1f,%d\n", mode.c_str(), label.c_str(), n,
              us.size(), pct(0.5), pct(0.9), pct(0.99), us.empty() ? -1.0 : us.back(), failed);
}

int RunPool(const std::string& dds, uint32_t domain, uint32_t n, int count, int warmup) {
  hilumi::transport::ParticipantOptions po;
  po.vendor = dds == "cyclonedds" ? hilumi::transport::Vendor::kCycloneDds
                                  : hilumi::transport::Vendor::kFastDds;
  po.domain_id = domain;
  auto participant = hilumi::transport::Participant::Create(po);
  if (!participant.ok()) return 2;
  auto client =
      inference::PoolClient::Create(**participant, {.client_id = "bench/client"}, nullptr);
  if (!client.ok()) return 2;
  if (!(*client)->directory().WaitFor(msg::MODEL_POLICY, "r3", 1, 20s)) {
    std::fprintf(stderr, "pool bench: no server serves r3\n");
    return 2;
  }
  std::vector<double> us, queue_us, model_us;
  int failed = 0;
  // Built once, as the raw programs do: building it between round trips (this
  // benchmark first encoded two JPEGs there, 1.3 ms of CPU) lets the other
  // core fall idle, which on this VM more than doubled the round trip.
  const msg::PolicyRequest base = PoolRequest(n);
  for (int i = 0; i < warmup + count; ++i) {
    msg::PolicyRequest r = base;
    r.observation().id().frame(static_cast<uint64_t>(i));
    std::promise<inference::PolicyOutcome> done;
    const auto start = Clock::now();
    (*client)->SamplePolicy(r, 2000ms,
                            [&](inference::PolicyOutcome o) { done.set_value(std::move(o)); });
    auto o = done.get_future().get();
    const double t = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
    if (i < warmup) continue;
    if (!o.result.ok() || o.result->chunks().size() != n) {
      ++failed;
      continue;
    }
    us.push_back(t);
    queue_us.push_back(o.result->queue_ms() * 1000.0);
    model_us.push_back(o.result->model_ms() * 1000.0);
  }
  Print("pool", dds, n, us, failed);
  // What the server says of its own share: time in its queue (executor hand-
  // over to the lane worker included) and in the model call.
  Print("server_queue", dds, n, queue_us, 0);
  Print("server_model", dds, n, model_us, 0);
  return failed == 0 ? 0 : 1;
}

int RunOpenpi(const std::string& url, uint32_t connections, uint32_t n, int count, int warmup) {
  YAML::Node config;
  config["url"] = url;
  config["connections"] = connections;
  auto backend = inference::CreateBackend("openpi", config);
  if (!backend.ok()) {
    std::fprintf(stderr, "openpi bench: %s\n", backend.status().ToString().c_str());
    return 2;
  }
  auto model = (*backend)->LoadPolicy({"openpi", msg::MODEL_POLICY, "", ""});
  if (!model.ok()) {
    std::fprintf(stderr, "openpi bench: %s\n", model.status().ToString().c_str());
    return 2;
  }
  std::vector<double> us;
  int failed = 0;
  const msg::PolicyRequest r = Request(n);
  const msg::PolicyRequest* batch[] = {&r};
  for (int i = 0; i < warmup + count; ++i) {
    const auto start = Clock::now();
    auto out = (*model)->Sample(batch);
    const double t = std::chrono::duration<double, std::micro>(Clock::now() - start).count();
    if (i < warmup) continue;
    if (out.size() != 1 || !out[0].ok() || out[0]->size() != n) {
      ++failed;
      if (!out.empty() && !out[0].ok())
        std::fprintf(stderr, "%s\n", out[0].status().ToString().c_str());
      continue;
    }
    us.push_back(t);
  }
  Print("openpi", "connections=" + std::to_string(connections), n, us, failed);
  return failed == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Client side of the inference pool benchmark"};
  app.require_subcommand(1);
  std::string dds = "fastdds", url;
  uint32_t domain = 233, n = 10, connections = 1;
  int count = 500, warmup = 20;
  auto* pool = app.add_subcommand("pool", "PoolClient against hilumi serve");
  pool->add_option("--dds", dds)->check(CLI::IsMember({"fastdds", "cyclonedds"}));
  pool->add_option("--domain", domain);
  auto* openpi = app.add_subcommand("openpi", "the openpi backend against an openpi-style server");
  openpi->add_option("--url", url)->required();
  openpi->add_option("--connections", connections)->check(CLI::Range(1u, 64u));
  for (auto* sub : {pool, openpi}) {
    sub->add_option("--n", n, "samples per observation")->check(CLI::Range(2u, 64u));
    sub->add_option("--count", count, "timed requests")->check(CLI::Range(1, 1000000));
    sub->add_option("--warmup", warmup, "untimed requests first")->check(CLI::Range(0, 100000));
  }
  CLI11_PARSE(app, argc, argv);
  if (pool->parsed()) return RunPool(dds, domain, n, count, warmup);
  return RunOpenpi(url, connections, n, count, warmup);
}
