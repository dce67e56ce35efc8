// Simulated stations against a pool of `hilumi serve` processes, for the
// failover and hot-swap tests (run_pool.sh).
//
//   hilumi_pool_driver --dds fastdds --domain 120 --stations 8 --seconds 6
//       [--rate-hz 10] [--budget-ms 1500] [--servers 2] [--announce-at 2 --announce v2]
//
// All stations share one participant and one server directory (as a load
// test on 2 cores must). Each sends a policy request (N = 10, T = 20) every
// 1/rate s and waits for its answer before the next; every reply is checked
// against its own request (the synthetic backend moves the request's state
// by step_m per action, so an answer to another request shows). With
// --announce-at S the driver announces synthetic policy version --announce
// at S s; each station asks for it once a server serves it.
// Prints one line per outcome class and exits 0 only if every request was
// answered OK, within its budget, by the version it asked for, with the
// samples of its own request, in at most 2 attempts.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/inference/pool_client.h"
#include "hilumi/transport/participant.h"
#include "hilumi/transport/topics.h"

namespace hilumi::interop {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

msg::PolicyRequest Request(const std::string& site, const std::string& station, int index,
                           uint64_t frame, const std::string& version) {
  msg::PolicyRequest r;
  auto& o = r.observation();
  o.id().site(site);
  o.id().station(station);
  o.id().episode("drive");
  o.id().frame(frame);
  o.task("stack-cube");
  for (msg::Image* img : {&o.wrist(), &o.third()}) {
    img->camera(img == &o.wrist() ? "wrist" : "third");
    img->encoding("jpeg");
    img->width(224);
    img->height(224);
    img->data(std::vector<uint8_t>(20000, static_cast<uint8_t>(frame)));  // ~a 224x224 JPEG
  }
  // Different for every station and frame: an answer to another request shows.
  o.state().position().x(0.1 * index + 0.0001 * static_cast<double>(frame % 1000));
  o.state().orientation().w(1.0);
  o.state().gripper(0.5);
  r.prompt("stack the red cube on the blue cube Advantage: positive");
  r.model_version(version);
  r.num_samples(10);
  r.chunk_length(20);
  return r;
}

struct Totals {
  std::mutex mu;
  uint64_t sent = 0, ok = 0, failed = 0, over_budget = 0, wrong_version = 0, wrong_samples = 0,
           three_attempts = 0, failed_over = 0;
  std::map<std::string, uint64_t> by_version, by_server;
  std::vector<double> ms;
  std::vector<std::string> errors;
};

int Run(const std::string& dds, uint32_t domain, int stations, double seconds, double rate_hz,
        int budget_ms, int servers, double announce_at, const std::string& announce,
        double step_m) {
  transport::ParticipantOptions po;
  po.vendor = dds == "cyclonedds" ? transport::Vendor::kCycloneDds : transport::Vendor::kFastDds;
  po.domain_id = domain;
  po.name = "pool-driver";
  auto participant = transport::Participant::Create(po);
  if (!participant.ok()) {
    std::fprintf(stderr, "driver: %s\n", participant.status().ToString().c_str());
    return 2;
  }
  auto directory = inference::ServerDirectory::Create(**participant);
  if (!directory.ok()) return 2;
  if (!(*directory)->WaitFor(msg::MODEL_POLICY, "v1", servers, 20s)) {
    std::fprintf(stderr, "driver: %d servers did not serve v1 within 20 s\n", servers);
    return 2;
  }
  std::unique_ptr<transport::Publisher<msg::ModelVersion>> announcer;
  if (!announce.empty()) {
    auto a = (*participant)->CreatePublisher<msg::ModelVersion>(transport::topics::kModelVersion);
    if (!a.ok()) return 2;
    announcer = std::move(*a);
  }
  std::vector<std::unique_ptr<inference::PoolClient>> clients;
  for (int i = 0; i < stations; ++i) {
    const std::string site = i % 2 == 0 ? "lab-a" : "lab-b";
    auto c = inference::PoolClient::Create(
        **participant, {.client_id = site + "/st-" + std::to_string(i), .seed = uint64_t(i + 1)},
        *directory);
    if (!c.ok()) {
      std::fprintf(stderr, "driver: %s\n", c.status().ToString().c_str());
      return 2;
    }
    clients.push_back(std::move(*c));
  }
  Totals totals;
  const auto start = Clock::now();
  const auto end =
      start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  std::atomic<bool> announced{false};
  std::vector<std::thread> threads;
  for (int i = 0; i < stations; ++i) {
    threads.emplace_back([&, i] {
      const std::string site = i % 2 == 0 ? "lab-a" : "lab-b";
      const std::string station = "st-" + std::to_string(i);
      const auto period =
          std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / rate_hz));
      auto next = Clock::now() + period * i / stations;
      for (uint64_t frame = 1; Clock::now() < end; ++frame) {
        std::this_thread::sleep_until(next);
        next += period;
        std::string version = "v1";
        if (announced && !(*directory)->Serving(msg::MODEL_POLICY, announce).empty()) {
          version = announce;
        }
        auto r = Request(site, station, i, frame, version);
        const double x = r.observation().state().position().x();
        std::promise<inference::PolicyOutcome> done;
        clients[i]->SamplePolicy(r, std::chrono::milliseconds(budget_ms),
                                 [&](inference::PolicyOutcome o) { done.set_value(std::move(o)); });
        auto o = done.get_future().get();
        std::lock_guard<std::mutex> lock(totals.mu);
        ++totals.sent;
        totals.ms.push_back(o.metrics.total_ms);
        if (o.metrics.attempts > 1) ++totals.failed_over;
        if (o.metrics.attempts > 2) ++totals.three_attempts;
        // 20 ms of slack: the callback runs on the executor after the deadline timer.
        if (o.metrics.total_ms > budget_ms + 20) ++totals.over_budget;
        if (!o.result.ok()) {
          ++totals.failed;
          if (totals.errors.size() < 10) totals.errors.push_back(o.result.status().ToString());
          continue;
        }
        ++totals.ok;
        ++totals.by_version[o.result->model_version()];
        ++totals.by_server[o.result->header().server_id()];
        if (o.result->model_version() != version) ++totals.wrong_version;
        const auto& first = o.result->chunks().at(0).actions().at(0);
        if (o.result->chunks().size() != 10 ||
            std::abs(first.position().x() - (x + step_m)) > 1e-9) {
          ++totals.wrong_samples;
        }
      }
    });
  }
  if (!announce.empty()) {
    std::this_thread::sleep_until(start + std::chrono::duration_cast<Clock::duration>(
                                              std::chrono::duration<double>(announce_at)));
    msg::ModelVersion mv;
    mv.model_version(announce);
    mv.kind(msg::MODEL_POLICY);
    mv.backend("synthetic");
    mv.round(2);
    mv.task("stack-cube");
    if (!announcer->Publish(mv).ok()) std::fprintf(stderr, "driver: announce failed\n");
    announced = true;
    std::printf("announced %s at %.1f s\n", announce.c_str(), announce_at);
  }
  for (auto& t : threads) t.join();
  uint64_t late = 0, failovers = 0;
  for (const auto& c : clients) {
    late += c->stats().late_ignored;
    failovers += c->stats().failovers;
  }
  std::sort(totals.ms.begin(), totals.ms.end());
  auto pct = [&](double p) {
    return totals.ms.empty() ? 0.0 : totals.ms[static_cast<size_t>(p * (totals.ms.size() - 1))];
  };
  std::printf(
      "requests=%llu ok=%llu failed=%llu failed_over=%llu failovers=%llu late_ignored=%llu "
      "over_budget=%llu wrong_version=%llu wrong_samples=%llu more_than_2_attempts=%llu\n",
      (unsigned long long)totals.sent, (unsigned long long)totals.ok,
      (unsigned long long)totals.failed, (unsigned long long)totals.failed_over,
      (unsigned long long)failovers, (unsigned long long)late,
      (unsigned long long)totals.over_budget, (unsigned long long)totals.wrong_version,
      (unsigned long long)totals.wrong_samples, (unsigned long long)totals.three_attempts);
  std::printf("latency_ms p50=%.1f p99=%.1f max=%.1f lost_servers=%llu\n", pct(0.5), pct(0.99),
              totals.ms.empty() ? 0.0 : totals.ms.back(),
              (unsigned long long)(*directory)->lost_count());
  for (const auto& [v, n] : totals.by_version)
    std::printf("version %s %llu\n", v.c_str(), (unsigned long long)n);
  for (const auto& [s, n] : totals.by_server)
    std::printf("server %s %llu\n", s.c_str(), (unsigned long long)n);
  for (const auto& e : totals.errors) std::printf("error %s\n", e.c_str());
  std::fflush(stdout);
  const bool pass = totals.sent > 0 && totals.failed == 0 && totals.over_budget == 0 &&
                    totals.wrong_version == 0 && totals.wrong_samples == 0 &&
                    totals.three_attempts == 0;
  clients.clear();
  return pass ? 0 : 1;
}

}  // namespace
}  // namespace hilumi::interop

int main(int argc, char** argv) {
  CLI::App app{"Simulated stations against a pool of hilumi serve processes"};
  std::string dds = "fastdds", announce;
  uint32_t domain = 120;
  int stations = 8, budget_ms = 1500, servers = 2;
  double seconds = 6, rate_hz = 10, announce_at = 2, step_m = 0.001;
  app.add_option("--dds", dds)->check(CLI::IsMember({"fastdds", "cyclonedds"}));
  app.add_option("--domain", domain);
  app.add_option("--stations", stations)->check(CLI::Range(1, 1000));
  app.add_option("--seconds", seconds);
  app.add_option("--rate-hz", rate_hz)->check(CLI::Range(0.1, 1000.0));
  app.add_option("--budget-ms", budget_ms)->check(CLI::Range(10, 60000));
  app.add_option("--servers", servers, "servers that must serve v1 before starting");
  app.add_option("--announce", announce, "policy version to announce mid-run");
  app.add_option("--announce-at", announce_at, "seconds after the start");
  app.add_option("--step-m", step_m, "the servers' synthetic step_m");
  CLI11_PARSE(app, argc, argv);
  return hilumi::interop::Run(dds, domain, stations, seconds, rate_hz, budget_ms, servers,
                              announce_at, announce, step_m);
}
