// `hilumi demo`: the whole system on one machine (docs/demo.md). A coordinator, two
// inference servers, two sites of three simulated stations and the trainer bridge run as
// separate processes on one DDS domain; this process is the lab admin: it makes the base
// data, plans and starts each round through the admin verbs, shows progress, evaluates
// every round's policy in closed loop and writes report.json and index.html.
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <thread>

#include "command.h"
#include "dds_flags.h"
#include "demo_report.h"
#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/coordinator/admin_client.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/models/training_data.h"
#include "hilumi/sim/episodes.h"
#include "hilumi/sim/world.h"
#include "hilumi/trainer_bridge/round_runner.h"
#include "hilumi/transport/topics.h"
#include "reference_eval.h"

namespace hilumi::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

constexpr const char* kToken = "hilumi-demo-admin-token";
const std::vector<std::string> kSites = {"site-a", "site-b"};
constexpr int kStationsPerSite = 3;

struct DemoFlags {
  std::string out = "demo";
  uint32_t rounds = 3;
  uint32_t budget = 240;
  bool compare_sft = false;
  uint32_t seeds = 1;
  uint32_t base_demos = 30;
  uint32_t heldout_demos = 8;
  uint32_t eval_episodes = 10;
  double ood_share = 0.5;
  int round_timeout_s = 300;
  DdsFlags dds;
};

std::atomic<bool> g_interrupted{false};

double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

void Say(const char* fmt, ...) __attribute__((format(printf, 1, 2)));
void Say(const char* fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  std::vfprintf(stdout, fmt, ap);
  va_end(ap);
  std::fputc('\n', stdout);
  std::fflush(stdout);
}

// The demo's child processes, each logging to <out>/logs/<name>.log, stopped together.
class Processes {
 public:
  explicit Processes(std::string log_dir) : log_dir_(std::move(log_dir)) {}
  ~Processes() { StopAll(); }

  // fork + exec rather than posix_spawn, so that each child gets PR_SET_PDEATHSIG: if the
  // demo dies however it dies (SIGKILL included), its children get SIGTERM.
  Status Start(const std::string& name, const std::vector<std::string>& args) {
    const std::string log = log_dir_ + "/" + name + ".log";
    std::vector<std::string> all = {self_};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    const pid_t parent = ::getpid();
    const pid_t pid = ::fork();
    if (pid < 0) return ErrnoStatus(errno, "start " + name);
    if (pid == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGTERM);
      if (::getppid() != parent) ::_exit(127);  // the demo died before prctl
      sigset_t none;
      sigemptyset(&none);
      ::sigprocmask(SIG_SETMASK, &none, nullptr);
      ::signal(SIGINT, SIG_DFL);
      ::signal(SIGTERM, SIG_DFL);
      const int in = ::open("/dev/null", O_RDONLY);
      const int out = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (in < 0 || out < 0) ::_exit(127);
      ::dup2(in, STDIN_FILENO);
      ::dup2(out, STDOUT_FILENO);
      ::dup2(out, STDERR_FILENO);
      ::execv(self_.c_str(), argv.data());
      ::_exit(127);
    }
    children_.push_back({name, pid, log});
    return Status::Ok();
  }

  // The first child that has exited, as "name (exit N), log: ...", or "".
  std::string Dead() {
    for (auto& c : children_) {
      if (c.pid <= 0) continue;
      int status = 0;
      if (::waitpid(c.pid, &status, WNOHANG) == c.pid) {
        c.pid = -1;
        return c.name + " exited (" +
               (WIFEXITED(status) ? "status " + std::to_string(WEXITSTATUS(status))
                                  : "signal " + std::to_string(WTERMSIG(status))) +
               "); its log: " + c.log;
      }
    }
    return "";
  }

  // SIGTERM to all, then SIGKILL to what is left after 15 s.
  void StopAll() {
    for (auto& c : children_) {
      if (c.pid > 0) ::kill(c.pid, SIGTERM);
    }
    const auto until = Clock::now() + 15s;
    for (auto& c : children_) {
      while (c.pid > 0) {
        int status = 0;
        if (::waitpid(c.pid, &status, WNOHANG) == c.pid) {
          c.pid = -1;
        } else if (Clock::now() > until) {
          ::kill(c.pid, SIGKILL);
          ::waitpid(c.pid, &status, 0);
          c.pid = -1;
        } else {
          std::this_thread::sleep_for(50ms);
        }
      }
    }
    children_.clear();
  }

 private:
  struct Child {
    std::string name;
    pid_t pid;
    std::string log;
  };
  std::string log_dir_;
  std::string self_ = fs::read_symlink("/proc/self/exe").string();
  std::vector<Child> children_;
};

Status WriteDemos(const std::string& dir, uint32_t count, uint64_t seed, const std::string& what) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  sim::DemoOptions o;
  for (uint32_t i = 0; i < count; ++i) {
    char id[32];
    std::snprintf(id, sizeof id, "%06u", i);
    HILUMI_ASSIGN_OR_RETURN(
        dataset::Episode e,
        sim::RecordDemonstration(sim::EpisodeSeed(seed, i, sim::SeedSalt::kDemos), o, id));
    HILUMI_RETURN_IF_ERROR(dataset::WriteEpisodeFile(dir + "/" + dataset::EpisodeFileName(id), e));
  }
  HILUMI_ASSIGN_OR_RETURN(dataset::Manifest m, dataset::IndexDataset(dir, what));
  Say("  %s: %u base demonstrations, %zu frames (%s)", what.c_str(), count, m.total_frames,
      dir.c_str());
  return Status::Ok();
}

// Keeps the first `frames` frames of `e` and marks it truncated.
void CutEpisode(dataset::Episode& e, size_t frames) {
  e.qpos.resize(frames);
  e.action.resize(frames);
  e.timestamp.resize(frames);
  e.frame_id.resize(frames);
  e.wrist.resize(frames);
  e.third.resize(frames);
  e.action_tail.clear();  // it followed the old last frame
  e.meta.truncated = true;
}

// SFT collection of round r: whole demonstrations (no trigger, no advantage label) of scenes
// drawn like the stations' (a share ood_share off the base data), B frames in all.
Status WriteSftRound(const std::string& dir, uint32_t round, uint32_t budget, uint64_t seed,
                     double ood_share) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  uint32_t frames = 0;
  std::vector<dataset::Episode> eps;
  for (uint64_t i = 0; frames < budget; ++i) {
    const uint64_t scene = sim::EpisodeSeed(seed * 7919 + round, i, sim::SeedSalt::kDemos);
    sim::DemoOptions o;
    o.situations = sim::DrawSceneSituations(scene, ood_share);
    char id[40];
    std::snprintf(id, sizeof id, "sft-r%u-%04llu", round, static_cast<unsigned long long>(i));
    HILUMI_ASSIGN_OR_RETURN(dataset::Episode e, sim::RecordDemonstration(scene, o, id));
    e.meta.stream = dataset::EpisodeStream::kPolicy;
    e.meta.round = round;
    uint32_t keep = std::min<uint32_t>(static_cast<uint32_t>(e.size()), budget - frames);
    if (keep < 2) {  // a 1-frame tail cannot be an episode: take it from the one before
      CutEpisode(eps.back(), eps.back().size() - 1);
      --frames;
      keep = 2;
    }
    if (keep < e.size()) CutEpisode(e, keep);
    frames += keep;
    eps.push_back(std::move(e));
  }
  for (const auto& e : eps) {
    HILUMI_RETURN_IF_ERROR(
        dataset::WriteEpisodeFile(dir + "/" + dataset::EpisodeFileName(e.meta.episode_id), e));
  }
  HILUMI_ASSIGN_OR_RETURN(dataset::Manifest m,
                          dataset::IndexDataset(dir, "sft-r" + std::to_string(round)));
  if (m.total_frames != budget) {
    return InternalError("SFT round " + std::to_string(round) + " holds " +
                         std::to_string(m.total_frames) + " frames, not " + std::to_string(budget));
  }
  return Status::Ok();
}

// Far from every station's scene seed (seed * 1000 + site * 100 + 1 + station, seed <= 10).
constexpr uint64_t kEvalSeedBase = 1'000'000;

// Closed-loop evaluation on base scenes and on scenes of each off-base situation, the same
// scenes for every round and arm of a seed, and none that a station of the demo collects on
// (their scene seeds are seed * 1000 + 1..203). "ood" is the mean over the three
// situations; "tps" and "success" weigh base and off-base scenes equally.
Result<nlohmann::json> Evaluate(const std::string& policy_file, uint32_t episodes, uint64_t seed) {
  HILUMI_ASSIGN_OR_RETURN(models::ReferencePolicy policy,
                          models::ReferencePolicy::Load(policy_file));
  const sim::ChunkPolicy run = ReferenceChunkPolicy(policy, seed);
  nlohmann::json out = nlohmann::json::object();
  nlohmann::json by_situation = nlohmann::json::object();
  double ood_tps = 0, ood_success = 0;
  for (const char* name : {"base", "perturbed", "distractor", "drop"}) {
    sim::EvalOptions o;
    o.episodes = episodes;
    o.seed = kEvalSeedBase + seed;
    HILUMI_ASSIGN_OR_RETURN(o.situations, sim::ParseSituations(name));
    HILUMI_ASSIGN_OR_RETURN(sim::EvalReport r, sim::EvaluatePolicy(run, o));
    const nlohmann::json kind = {
        {"success", r.success_rate}, {"tps", r.mean_progress}, {"episodes", episodes}};
    if (std::string(name) == "base") {
      out["base"] = kind;
    } else {
      by_situation[name] = kind;
      ood_tps += r.mean_progress / 3;
      ood_success += r.success_rate / 3;
    }
  }
  out["ood"] = {{"success", ood_success},
                {"tps", ood_tps},
                {"episodes", 3 * episodes},
                {"by_situation", by_situation}};
  out["tps"] = (out["base"]["tps"].get<double>() + ood_tps) / 2;
  out["success"] = (out["base"]["success"].get<double>() + ood_success) / 2;
  return out;
}

// Plain BC on Mix(SFT_r, D_0 + SFT_{<r}), continuing from the previous SFT policy.
Result<std::string> TrainSft(const std::string& dir, uint32_t round, const std::string& base,
                             const std::vector<std::string>& earlier, const std::string& init,
                             uint64_t seed) {
  std::vector<models::DatasetData> sets;
  sets.reserve(earlier.size() + 2);
  HILUMI_ASSIGN_OR_RETURN(models::DatasetData fresh,
                          models::LoadDataset(dir + "/sft/r" + std::to_string(round)));
  sets.push_back(std::move(fresh));
  HILUMI_ASSIGN_OR_RETURN(models::DatasetData d0, models::LoadDataset(base));
  sets.push_back(std::move(d0));
  for (const auto& e : earlier) {
    HILUMI_ASSIGN_OR_RETURN(models::DatasetData d, models::LoadDataset(e));
    sets.push_back(std::move(d));
  }
  std::vector<const models::EpisodeData*> f, h;
  for (size_t i = 0; i < sets.size(); ++i) {
    for (const auto& e : sets[i].episodes) (i == 0 ? f : h).push_back(&e);
  }
  models::PolicyTrainOptions o;
  o.plain_bc = true;
  o.seed = seed + round;
  std::optional<models::ReferencePolicy> prev;
  if (!init.empty()) {
    HILUMI_ASSIGN_OR_RETURN(models::ReferencePolicy p, models::ReferencePolicy::Load(init));
    prev = std::move(p);
  }
  HILUMI_ASSIGN_OR_RETURN(
      models::ReferencePolicy p,
      models::ReferencePolicy::Train(f, h, nullptr, o, prev ? &*prev : nullptr));
  const std::string out = dir + "/sft/policy-r" + std::to_string(round) + ".hlm";
  HILUMI_RETURN_IF_ERROR(p.Save(out, {{"round", round}, {"sft", true}}));
  return out;
}

std::string Yaml(const std::string& s) { return nlohmann::json(s).dump(); }

// One seed of the demo: fresh processes, data, rounds 0..R.
Result<nlohmann::json> RunSeed(const DemoFlags& f, uint32_t seed, const std::string& dir,
                               uint32_t domain) {
  const auto t0 = Clock::now();
  std::error_code ec;
  fs::create_directories(dir + "/logs", ec);
  nlohmann::json report = {{"seed", seed}, {"rounds", nlohmann::json::array()}};
  Say("seed %u: base data", seed);
  HILUMI_RETURN_IF_ERROR(WriteDemos(dir + "/D0", f.base_demos, seed, "D_0"));
  HILUMI_RETURN_IF_ERROR(WriteDemos(dir + "/heldout", f.heldout_demos, seed + 500, "held-out"));
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(dir + "/token", std::string(kToken) + "\n"));
  std::string stations;
  for (const auto& site : kSites) {
    for (int i = 0; i < kStationsPerSite; ++i) {
      char id[64];
      std::snprintf(id, sizeof id, "%s/sim-%03d", site.c_str(), i);
      stations +=
          std::string(stations.empty() ? "" : ", ") + "{id: " + id + ", site: " + site + "}";
    }
  }
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(
      dir + "/coordinator.yaml", "coordinator: {admin_token_file: " + Yaml(dir + "/token") +
                                     ", tick_ms: 100, state_every_ms: 500, http_port: -1}\n"
                                     "sites: [{name: site-a}, {name: site-b}]\nstations: [" +
                                     stations + "]\n"));
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(
      dir + "/bridge.yaml",
      "bridge:\n  task: " + Yaml(sim::kTaskPrompt) +
          "\n  coordinator_data: data\n  base_data: D0\n  heldout_data: heldout\n"
          "  work_dir: bridge\n  registry: models\n  admin_token_file: token\n"
          "  version_prefix: demo\ntraining: {seed: " +
          std::to_string(seed) + "}\n"));
  trainer_bridge::BridgeConfig bc;
  bc.task = sim::kTaskPrompt;
  bc.registry = dir + "/models";
  bc.version_prefix = "demo";

  Processes procs(dir + "/logs");
  std::vector<std::string> dds = {"--dds", f.dds.dds, "--domain", std::to_string(domain)};
  for (const auto& i : f.dds.interfaces) dds.insert(dds.end(), {"--interface", i});
  for (const auto& p : f.dds.peers) dds.insert(dds.end(), {"--peer", p});
  auto with = [&](std::vector<std::string> a) {
    a.insert(a.end(), dds.begin(), dds.end());
    return a;
  };
  HILUMI_RETURN_IF_ERROR(
      procs.Start("coordinator", with({"coordinator", "--config", dir + "/coordinator.yaml", "--db",
                                       dir + "/ledger.db", "--data", dir + "/data"})));
  HILUMI_RETURN_IF_ERROR(
      procs.Start("trainer-bridge", with({"trainer-bridge", "--config", dir + "/bridge.yaml",
                                          "--poll-ms", "500", "--retry-s", "5"})));
  for (const char* id : {"gpu-1", "gpu-2"}) {
    HILUMI_RETURN_IF_ERROR(procs.Start(
        std::string("server-") + id,
        with({"serve", "--backend", "reference", "--server-id", id, "--http-port", "-1"})));
  }
  // The admin's own connection.
  DdsFlags mine = f.dds;
  mine.domain = domain;
  HILUMI_ASSIGN_OR_RETURN(auto participant, JoinDomain(mine, "hilumi-demo"));
  HILUMI_ASSIGN_OR_RETURN(
      auto admin, coordinator::AdminClient::Create(*participant, "demo", "coordinator", kToken));
  // ES as the stations report it (station_status, about once a second per station).
  std::mutex es_mutex;
  nlohmann::json es = nlohmann::json::array();
  std::map<std::string, double> last_es;
  transport::SubscriberCallbacks<msg::StationStatus> cb;
  cb.on_sample = [&](const msg::StationStatus& s, const transport::SampleInfo&) {
    if (!std::isfinite(s.last_energy_score()) || s.round() == 0) return;
    std::lock_guard<std::mutex> lock(es_mutex);
    // A station repeats its latest ES in every status; keep the new values only.
    double& last = last_es[s.station_key()];
    if (last == s.last_energy_score()) return;
    last = s.last_energy_score();
    if (es.size() < 200000) {
      es.push_back({Since(t0), s.station_key(), s.round(), s.last_energy_score()});
    }
  };
  HILUMI_ASSIGN_OR_RETURN(auto status_sub, participant->CreateSubscriber<msg::StationStatus>(
                                               transport::topics::kStationStatus, cb));

  auto check_alive = [&]() -> Status {
    if (g_interrupted) return UnavailableError("interrupted");
    const std::string dead = procs.Dead();
    if (!dead.empty()) return UnavailableError(dead);
    return Status::Ok();
  };
  // Round 0: the bridge trains psi_0 and theta_0 from D_0 when it starts.
  Say("seed %u: round 0 (the trainer bridge trains psi_0, theta_0 and calibrates tau_A, tau_P)",
      seed);
  Result<trainer_bridge::RoundResult> r0 = NotFoundError("");
  for (const auto until = Clock::now() + std::chrono::seconds(f.round_timeout_s);
       Clock::now() < until;) {
    HILUMI_RETURN_IF_ERROR(check_alive());
    r0 = trainer_bridge::ReadRegistered(bc, 0);
    if (r0.ok()) break;
    std::this_thread::sleep_for(200ms);
  }
  if (!r0.ok()) {
    return DeadlineExceededError(
        "round 0 was not registered within " + std::to_string(f.round_timeout_s) +
        " s (--round-timeout-s); the bridge's log: " + dir + "/logs/trainer-bridge.log");
  }
  const auto& lineage0 = r0->state;
  Say("  tau_A = %.4f: kappa_0 / 2, kappa_0 = the top-30%% cutoff of f_psi0 over every 50-apart "
      "pair of D_0",
      r0->advantage.tau_a);
  Say("  tau_P = %.4f: %s", r0->policy.tau_p,
      lineage0["policy"].value("tau_p_how", std::string("?")).c_str());
  report["tau_a"] = r0->advantage.tau_a;
  report["tau_p"] = r0->policy.tau_p;
  report["tau_p_how"] = lineage0["policy"].value("tau_p_how", "");
  HILUMI_ASSIGN_OR_RETURN(nlohmann::json eval0, Evaluate(r0->policy.uri, f.eval_episodes, seed));
  Say("  theta_0 closed loop: TPS %.2f (base %.2f, off-base %.2f)", eval0["tps"].get<double>(),
      eval0["base"]["tps"].get<double>(), eval0["ood"]["tps"].get<double>());
  report["rounds"].push_back({{"round", 0},
                              {"eval", eval0},
                              {"advantage_loss", lineage0["advantage"]["final_loss"]},
                              {"policy_version", r0->policy.version}});
  std::string sft_prev = r0->policy.uri;
  std::vector<std::string> sft_dirs;

  // Stations join once theta_0 is served.
  for (size_t i = 0; i < kSites.size(); ++i) {
    HILUMI_RETURN_IF_ERROR(
        procs.Start("stations-" + kSites[i],
                    with({"station", "--sim", "--count", std::to_string(kStationsPerSite),
                          "--sites", kSites[i], "--seed", std::to_string(seed * 1000 + i * 100 + 1),
                          "--ood-share", std::to_string(f.ood_share), "--spool",
                          dir + "/spool-" + kSites[i], "--log-every-s", "5"})));
  }
  trainer_bridge::RoundResult prev = *r0;
  for (uint32_t r = 1; r <= f.rounds; ++r) {
    const auto tr = Clock::now();
    nlohmann::json plan = {{"task", sim::kTaskPrompt},
                           {"budget", f.budget},
                           {"sites", kSites},
                           {"order", "parallel"},
                           {"tau_p", prev.policy.tau_p},
                           {"tau_a", prev.advantage.tau_a},
                           {"policy_version", prev.policy.version},
                           {"advantage_version", prev.advantage.version},
                           // A quarter of B: two stations of a site can record at once,
                           // and a lease (60 frames at B = 240) holds a segment up to the
                           // end of its subtask more often than not.
                           {"lease_frames", std::max<uint32_t>(2, f.budget / 4)},
                           {"lease_ttl_ms", 60000},
                           {"rebalance_after_ms", 20000}};
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json planned, admin->Call("round.plan", plan, 10s));
    const uint32_t round = planned.value("round", 0u);
    if (round != r) {
      return InternalError("the coordinator numbered the round " + std::to_string(round) +
                           ", expected " + std::to_string(r));
    }
    HILUMI_RETURN_IF_ERROR(admin->Call("round.start", {{"round", r}}, 10s).status());
    Say("round %u: planned and started (B = %u per stream, %zu sites, theta_%u, psi_%u, tau_P "
        "%.4f, tau_A %.4f)",
        r, f.budget, kSites.size(), prev.round, prev.round, prev.policy.tau_p,
        prev.advantage.tau_a);
    std::string phase, last_line;
    nlohmann::json status;
    const auto deadline = Clock::now() + std::chrono::seconds(f.round_timeout_s);
    while (phase != "done") {
      HILUMI_RETURN_IF_ERROR(check_alive());
      if (Clock::now() > deadline) {
        return DeadlineExceededError("round " + std::to_string(r) + " is still " + phase +
                                     " after " + std::to_string(f.round_timeout_s) +
                                     " s; logs in " + dir + "/logs");
      }
      auto s = admin->Call("round.status", {{"round", r}}, 5s);
      if (s.ok()) {
        status = *s;
        phase = status.value("phase", "");
        std::string line =
            "  " + phase + ": D^A " + std::to_string(status.value("stored_advantage", 0u)) + "/" +
            std::to_string(f.budget) + ", D^P " +
            std::to_string(status.value("stored_policy", 0u)) + "/" + std::to_string(f.budget);
        for (const auto& p : status.value("progress", nlohmann::json::array())) {
          line += "  " + p.value("site", "") + " " +
                  std::to_string(p["advantage"].value("stored", 0u)) + "+" +
                  std::to_string(p["policy"].value("stored", 0u));
        }
        if (line != last_line) {
          Say("%s  (%.0f s)", line.c_str(), Since(tr));
          last_line = line;
        }
      }
      std::this_thread::sleep_for(500ms);
    }
    HILUMI_ASSIGN_OR_RETURN(trainer_bridge::RoundResult reg, trainer_bridge::ReadRegistered(bc, r));
    const double seconds = Since(tr);
    // What the coordinator stored, per stream and site.
    HILUMI_ASSIGN_OR_RETURN(
        std::string text,
        ReadFileBytes(dir + "/data/rounds/" + std::to_string(r) + "/round.json", 1 << 24));
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json round_json, ParseJson(text, "round.json"));
    nlohmann::json sites = nlohmann::json::object();
    for (const char* stream : {"advantage", "policy"}) {
      for (const auto& [site, v] : round_json[stream]["sites"].items()) {
        sites[site][stream] = v["frames"];
      }
    }
    HILUMI_ASSIGN_OR_RETURN(nlohmann::json eval, Evaluate(reg.policy.uri, f.eval_episodes, seed));
    nlohmann::json row = {
        {"round", r},
        {"seconds", seconds},
        {"advantage_frames", round_json["advantage"]["frames"]},
        {"policy_frames", round_json["policy"]["frames"]},
        {"sites", sites},
        {"advantage_loss", reg.state["advantage"]["final_loss"]},
        {"kappa", reg.state["policy"]["kappa_by_task"].value(sim::kTaskPrompt, 0.0)},
        {"policy_version", reg.policy.version},
        {"eval", eval}};
    Say("  round %u done in %.0f s: |D^A| = %u, |D^P| = %u; theta_%u closed loop: TPS %.2f (base "
        "%.2f, off-base %.2f)",
        r, seconds, round_json["advantage"]["frames"].get<uint32_t>(),
        round_json["policy"]["frames"].get<uint32_t>(), r, eval["tps"].get<double>(),
        eval["base"]["tps"].get<double>(), eval["ood"]["tps"].get<double>());
    if (f.compare_sft) {
      const std::string sdir = dir + "/sft/r" + std::to_string(r);
      HILUMI_RETURN_IF_ERROR(WriteSftRound(sdir, r, f.budget, seed, f.ood_share));
      HILUMI_ASSIGN_OR_RETURN(std::string pol,
                              TrainSft(dir, r, dir + "/D0", sft_dirs, sft_prev, seed));
      sft_dirs.push_back(sdir);
      sft_prev = pol;
      HILUMI_ASSIGN_OR_RETURN(nlohmann::json se, Evaluate(pol, f.eval_episodes, seed));
      row["sft_eval"] = se;
      Say("  SFT round %u (%u frames of whole demonstrations, plain BC): TPS %.2f (base %.2f, "
          "off-base %.2f)",
          r, f.budget, se["tps"].get<double>(), se["base"]["tps"].get<double>(),
          se["ood"]["tps"].get<double>());
    }
    report["rounds"].push_back(std::move(row));
    prev = reg;
  }
  {
    std::lock_guard<std::mutex> lock(es_mutex);
    report["energy_scores"] = es;
  }
  report["seconds"] = Since(t0);
  status_sub.reset();
  procs.StopAll();
  return report;
}

Status WriteDemoReport(const std::string& out, const nlohmann::json& report) {
  if (Status st = WriteFileAtomically(out + "/report.json", report.dump(1) + "\n"); !st.ok()) {
    return st;
  }
  return WriteFileAtomically(out + "/index.html", DemoHtml(report));
}

int RunDemo(const DemoFlags& f) {
  const auto t0 = Clock::now();
  if (f.rounds < 1 || f.rounds > 10)
    return Fail("demo", InvalidArgumentError("--rounds must be 1..10"));
  if (f.budget < 2 * kSites.size()) {
    return Fail("demo", InvalidArgumentError("--budget must be at least 4 (2 frames per site)"));
  }
  std::error_code ec;
  if (fs::exists(f.out, ec) && !fs::is_empty(f.out, ec)) {
    if (!fs::exists(fs::path(f.out) / ".hilumi-demo")) {
      return Fail("demo", AlreadyExistsError("--out " + f.out +
                                             " exists and is not an earlier demo's directory"));
    }
    fs::remove_all(f.out, ec);
  }
  fs::create_directories(f.out, ec);
  if (ec) return Fail("demo", UnavailableError("cannot create " + f.out + ": " + ec.message()));
  (void)WriteFileAtomically(f.out + "/.hilumi-demo",
                            "written by hilumi demo; removed by the next\n");
  const uint32_t domain = f.dds.domain;
  Say("hilumi demo: %u round(s) after round 0, B = %u frames per stream and round, 2 sites x %d "
      "simulated stations, %u seed(s)%s; DDS domain %u; output in %s",
      f.rounds, f.budget, kStationsPerSite, f.seeds,
      f.compare_sft ? ", with the SFT comparison" : "", domain, f.out.c_str());
  nlohmann::json report = {{"schema", "hilumi.demo_report"},
                           {"schema_version", 1},
                           {"rounds", f.rounds},
                           {"budget", f.budget},
                           {"sites", kSites},
                           {"stations_per_site", kStationsPerSite},
                           {"base_demos", f.base_demos},
                           {"eval_episodes", f.eval_episodes},
                           {"ood_share", f.ood_share},
                           {"compare_sft", f.compare_sft},
                           {"seeds", nlohmann::json::array()}};
  for (uint32_t s = 1; s <= f.seeds; ++s) {
    Result<nlohmann::json> r = InternalError("not run");
    if (g_interrupted) {
      r = UnavailableError("interrupted before it began");
    } else {
      try {
        r = RunSeed(f, s, fs::absolute(f.out).string() + "/seed-" + std::to_string(s), domain);
      } catch (const std::exception& e) {  // e.g. a report field of an unexpected type
        r = InternalError(std::string("unexpected: ") + e.what());
      }
    }
    if (!r.ok()) {
      const Status failed = r.status().WithContext("seed " + std::to_string(s));
      // The seeds already finished took minutes each: keep their figures in a report
      // marked incomplete rather than leaving them only in the log.
      if (!report["seeds"].empty()) {
        report["incomplete"] = {
            {"failed_seed", s}, {"seeds_requested", f.seeds}, {"error", failed.ToString()}};
        report["seconds"] = Since(t0);
        SummariseDemo(report);
        if (Status st = WriteDemoReport(f.out, report); st.ok()) {
          std::printf("\n%s\n", DemoTable(report).c_str());
          const std::string done = s == 2 ? "seed 1" : "seeds 1.." + std::to_string(s - 1);
          Say("seed %u failed; the report of %s is in %s/report.json, marked incomplete", s,
              done.c_str(), f.out.c_str());
        } else {
          Say("seed %u failed, and the report of the seeds before it could not be written: %s", s,
              st.ToString().c_str());
        }
      }
      return Fail("demo", failed);
    }
    report["seeds"].push_back(std::move(*r));
  }
  report["seconds"] = Since(t0);
  SummariseDemo(report);
  if (Status st = WriteDemoReport(f.out, report); !st.ok()) return Fail("demo", st);
  std::printf("\n%s\n", DemoTable(report).c_str());
  Say("report: %s/report.json, %s/index.html (%.0f s in all)", f.out.c_str(), f.out.c_str(),
      Since(t0));
  return kExitOk;
}

}  // namespace

void AddDemoCommand(CLI::App& root, Commands& out) {
  auto f = std::make_shared<DemoFlags>();
  auto* app = root.add_subcommand(
      "demo",
      "run the local multi-site demo (docs/demo.md): a coordinator, two inference servers,\n"
      "two sites of three simulated stations and the trainer bridge as separate processes\n"
      "over DDS. Makes base demonstrations, has the bridge train round 0 and calibrate tau_P\n"
      "and tau_A, runs --rounds rounds of B frames per stream through the admin verbs with\n"
      "live progress, evaluates every round's policy in the simulator and writes\n"
      "DIR/report.json and DIR/index.html.");
  app->add_option("--out,-o", f->out, "output directory (an earlier demo's is replaced)")
      ->capture_default_str();
  app->add_option("--rounds", f->rounds, "rounds after round 0")
      ->check(CLI::Range(1, 10))
      ->capture_default_str();
  app->add_option("--budget", f->budget, "B: frames per stream and round (>= 4)")
      ->check(CLI::Range(4, 1000000))
      ->capture_default_str();
  app->add_flag("--compare-sft", f->compare_sft,
                "also run plain SFT collection (whole demonstrations, no triggers, no advantage "
                "labels) with the same B per round, and compare");
  app->add_option("--seeds", f->seeds, "repeat everything with seeds 1..N (spread in the report)")
      ->check(CLI::Range(1, 10))
      ->capture_default_str();
  app->add_option("--base-demos", f->base_demos, "base demonstrations in D_0")
      ->check(CLI::Range(4, 500))
      ->capture_default_str();
  app->add_option(
         "--eval-episodes", f->eval_episodes,
         "closed-loop episodes per round and scene kind (base, perturbed, distractor, drop)")
      ->check(CLI::Range(1, 200))
      ->capture_default_str();
  app->add_option("--ood-share", f->ood_share, "share of the stations' scenes off the base data")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  app->add_option("--round-timeout-s", f->round_timeout_s,
                  "give up on a round (round 0's training included) after this many seconds")
      ->check(CLI::Range(10, 3600))
      ->capture_default_str();
  f->dds.domain = 90;  // away from the test suite's domains
  AddDdsFlags(app, f->dds);
  out.push_back({app, [f] {
                   struct sigaction sa {};
                   // The first signal stops the demo at its next check (a wait for a
                   // round, a process or a file), which can be minutes away during an
                   // in-process evaluation or SFT training; a second quits at once, and
                   // the children then get SIGTERM through PR_SET_PDEATHSIG.
                   sa.sa_handler = [](int sig) {
                     if (g_interrupted.exchange(true)) {
                       static const char kNow[] = "hilumi demo: interrupted again, quitting\n";
                       (void)!::write(STDERR_FILENO, kNow, sizeof kNow - 1);
                       ::_exit(128 + sig);
                     }
                     static const char kSoon[] =
                         "hilumi demo: stopping after the current step (interrupt again to quit "
                         "now)\n";
                     (void)!::write(STDERR_FILENO, kSoon, sizeof kSoon - 1);
                   };
                   sigaction(SIGINT, &sa, nullptr);
                   sigaction(SIGTERM, &sa, nullptr);
                   return RunDemo(*f);
                 }});
}

}  // namespace hilumi::cli
