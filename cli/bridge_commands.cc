// `hilumi trainer-bridge`: the trainer bridge (trainer_bridge/), as a DDS service or for one
// round offline.
#include <signal.h>

#include <atomic>
#include <cstdio>
#include <memory>
#include <thread>

#include "command.h"
#include "dds_flags.h"
#include "hilumi/trainer_bridge/config.h"
#include "hilumi/trainer_bridge/round_runner.h"
#include "hilumi/trainer_bridge/service.h"

namespace hilumi::cli {
namespace {

namespace tb = trainer_bridge;

struct BridgeFlags {
  std::string config;
  DdsFlags dds;
  int64_t round = -1;
  int poll_ms = 1000;
  int retry_s = 30;
};

void PrintRound(const tb::RoundResult& r) {
  std::printf("round %u registered: %s (sha256 %.12s, tau_P %.4f), %s (sha256 %.12s, tau_A %.4f)\n",
              r.round, r.policy.version.c_str(), r.policy.sha256.c_str(), r.policy.tau_p,
              r.advantage.version.c_str(), r.advantage.sha256.c_str(), r.advantage.tau_a);
  std::fflush(stdout);
}

void LogLine(const std::string& line) {
  std::fprintf(stderr, "[trainer-bridge] %s\n", line.c_str());
}

int RunBridge(const BridgeFlags& f) {
  auto config = tb::LoadBridgeConfig(f.config);
  if (!config.ok()) return Fail("trainer-bridge", config.status());
  if (f.round >= 0) {
    auto lock = tb::LockWorkDir(*config);  // not beside a running service on the same work_dir
    if (!lock.ok()) return Fail("trainer-bridge --round", lock.status());
    tb::RunHooks hooks;
    hooks.progress = LogLine;
    auto r = tb::RunRound(*config, static_cast<uint32_t>(f.round), hooks);
    if (!r.ok()) return Fail("trainer-bridge --round", r.status());
    PrintRound(*r);
    return kExitOk;
  }
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);  // before any thread starts
  auto participant = JoinDomain(f.dds, config->id);
  if (!participant.ok()) return Fail("trainer-bridge", participant.status());
  std::atomic<bool> stop{false};
  std::thread waiter([&] {
    while (!stop.load()) {
      const timespec every{0, 200 * 1000000L};
      const int sig = sigtimedwait(&stop_signals, nullptr, &every);
      if (sig == SIGINT || sig == SIGTERM) {
        LogLine(
            "stopping: a round being trained stops before its next step (an external "
            "trainer's command is stopped) and resumes at the next start");
        stop = true;
      }
    }
  });
  tb::ServiceOptions o;
  o.poll = std::chrono::milliseconds(f.poll_ms);
  o.retry_after = std::chrono::seconds(f.retry_s);
  o.log = LogLine;
  o.on_registered = PrintRound;
  const Status s = tb::RunBridgeService(**participant, *config, o, stop);
  stop = true;
  waiter.join();
  if (!s.ok()) return Fail("trainer-bridge", s);
  return kExitOk;
}

}  // namespace

void AddBridgeCommands(CLI::App& root, Commands& out) {
  auto f = std::make_shared<BridgeFlags>();
  auto* app = root.add_subcommand(
      "trainer-bridge",
      "train each ready round's models and register them (docs/trainer-bridge.md).\n"
      "On start it trains round 0 from D_0 if it is not registered (psi_0, theta_0, tau_A =\n"
      "kappa_0/2 per task, tau_P from held-out base data) and announces the newest models on\n"
      "hilumi/model_version. Then it asks the coordinator for ready rounds of its task, takes\n"
      "one (phase training), runs its steps (Mix manifests, psi_r, kappa_r labels, ACBC\n"
      "export, theta_r), registers and announces the models and marks the round done. A cut\n"
      "run resumes without redoing finished steps. Stops on SIGINT/SIGTERM.\n"
      "--round R runs round R's steps once, offline (no DDS), and exits.");
  app->add_option("--config,-c", f->config, "bridge.yaml (deploy/bridge.example.yaml)")->required();
  AddDdsFlags(app, f->dds);
  app->add_option("--round", f->round, "run this round's steps offline and exit");
  app->add_option("--poll-ms", f->poll_ms, "how often to ask the coordinator for ready rounds")
      ->check(CLI::Range(50, 600000))
      ->capture_default_str();
  app->add_option("--retry-s", f->retry_s, "wait before training a failed round again")
      ->check(CLI::Range(1, 86400))
      ->capture_default_str();
  out.push_back({app, [f] { return RunBridge(*f); }});
}

}  // namespace hilumi::cli
