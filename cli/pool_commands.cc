// `hilumi serve` (one inference server of the pool) and `hilumi query` (one
// request by hand, like openpi's simple client). Thin shells over
// inference_server/: parse flags and config, build, run.
#include <signal.h>

#include <chrono>
#include <cstdio>
#include <future>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "command.h"
#include "dds_flags.h"
#include "hilumi/config/yaml.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/inference/backend.h"
#include "hilumi/inference/observation.h"
#include "hilumi/inference/pool_client.h"
#include "hilumi/inference/server.h"
#include "hilumi/math/advantage.h"
#include "hilumi/transport/participant.h"

namespace hilumi::cli {
namespace {

using namespace std::chrono_literals;

struct ServeFlags {
  std::string backend, server_id, config;
  DdsFlags dds;
  std::string policy_model, policy_version, advantage_model, advantage_version;
  int http_port = 0;
  bool http_port_given = false;
  bool no_follow = false;
};

// Applies the `server:` section and `models:` list of the config file.
Status ReadServeConfig(const YAML::Node& root, inference::ServerOptions& o, YAML::Node* backend) {
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(root, "config", {"server", "backend", "models"}));
  const YAML::Node s = root["server"];
  HILUMI_RETURN_IF_ERROR(
      config::OnlyKeys(s, "server",
                       {"capacity", "max_batch", "batch_wait_ms", "heartbeat_ms", "hang_after_ms",
                        "retire_after_ms", "http_port", "http_address", "host", "id_check_ms"}));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "capacity", &o.capacity, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "max_batch", &o.max_batch, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "batch_wait_ms", &o.batch_wait_ms, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "heartbeat_ms", &o.heartbeat_ms, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "hang_after_ms", &o.hang_after_ms, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "retire_after_ms", &o.retire_after_ms, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "http_port", &o.http_port, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "http_address", &o.http_address, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "host", &o.host, "server"));
  HILUMI_RETURN_IF_ERROR(config::Get(s, "id_check_ms", &o.id_check_ms, "server"));
  // A const node's missing key is an invalid node, and assigning one throws:
  // test for the key first (a config without `backend:` is the normal case).
  if (root.IsMap() && root["backend"]) *backend = root["backend"];
  const YAML::Node models = root["models"];
  if (models && !models.IsNull()) {
    if (!models.IsSequence()) return InvalidArgumentError("config: models must be a list");
    for (size_t i = 0; i < models.size(); ++i) {
      const std::string where = "models[" + std::to_string(i) + "]";
      const YAML::Node m = models[i];
      HILUMI_RETURN_IF_ERROR(config::OnlyKeys(m, where, {"version", "kind", "uri", "sha256"}));
      inference::ModelSpec spec;
      std::string kind = "policy";
      HILUMI_RETURN_IF_ERROR(config::Get(m, "version", &spec.version, where));
      HILUMI_RETURN_IF_ERROR(config::Get(m, "kind", &kind, where));
      HILUMI_RETURN_IF_ERROR(config::Get(m, "uri", &spec.uri, where));
      HILUMI_RETURN_IF_ERROR(config::Get(m, "sha256", &spec.sha256, where));
      if (spec.version.empty()) return InvalidArgumentError(where + ".version is required");
      if (kind != "policy" && kind != "advantage") {
        return InvalidArgumentError(where + ".kind must be policy or advantage, got " + kind);
      }
      spec.kind = kind == "policy" ? msg::MODEL_POLICY : msg::MODEL_ADVANTAGE;
      o.models.push_back(spec);
    }
  }
  return Status::Ok();
}

std::string Join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ",") + s;
  return out;
}

int RunServe(const ServeFlags& f) {
  inference::ServerOptions o;
  o.server_id = f.server_id;
  o.http_port = f.http_port;  // the flag's default; a config's server.http_port overrides it
  o.follow_announcements = !f.no_follow;
  YAML::Node backend_config;
  if (!f.config.empty()) {
    auto root = config::LoadFile(f.config);
    if (!root.ok()) return Fail("serve", root.status());
    const Status s = ReadServeConfig(*root, o, &backend_config);
    if (!s.ok()) return Fail("serve", s.WithContext(f.config));
  }
  if (f.http_port_given) o.http_port = f.http_port;  // the flag wins over the config
  if (!f.policy_model.empty() || !f.policy_version.empty()) {
    o.models.push_back({f.policy_version.empty() ? "policy" : f.policy_version, msg::MODEL_POLICY,
                        f.policy_model, ""});
  }
  if (!f.advantage_model.empty() || !f.advantage_version.empty()) {
    o.models.push_back({f.advantage_version.empty() ? "advantage" : f.advantage_version,
                        msg::MODEL_ADVANTAGE, f.advantage_model, ""});
  }
  auto backend = inference::CreateBackend(f.backend, backend_config);
  if (!backend.ok()) return Fail("serve", backend.status());
  // Block the stop signals before any thread starts, so that only sigtimedwait sees them.
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  auto participant = JoinDomain(f.dds, "hilumi-serve-" + f.server_id);
  if (!participant.ok()) return Fail("serve", participant.status());
  auto server = inference::Server::Create(**participant, std::move(*backend), o);
  if (!server.ok()) return Fail("serve", server.status());
  auto st = (*server)->stats();
  if (st.policy_versions.empty() && st.advantage_versions.empty()) {
    std::printf(
        "note: no model loaded yet; waiting for a hilumi/model_version announcement for "
        "backend %s (or give --policy-version / --advantage-version / models:)\n",
        f.backend.c_str());
  }
  std::printf("serving %s backend=%s dds=%s domain=%u policy=[%s] advantage=[%s] metrics=%s\n",
              f.server_id.c_str(), f.backend.c_str(), f.dds.dds.c_str(), f.dds.domain,
              Join(st.policy_versions).c_str(), Join(st.advantage_versions).c_str(),
              (*server)->metrics_url().c_str());
  std::fflush(stdout);
  const timespec every{10, 0};
  while (true) {
    const int sig = sigtimedwait(&stop, nullptr, &every);
    if (sig == SIGINT || sig == SIGTERM) break;
    st = (*server)->stats();
    std::printf(
        "status %s answered=%llu invalid=%llu wrong_model=%llu unavailable=%llu "
        "exhausted=%llu expired=%llu internal=%llu batches=%llu policy=[%s] "
        "advantage=[%s]\n",
        f.server_id.c_str(), static_cast<unsigned long long>(st.answered),
        static_cast<unsigned long long>(st.invalid),
        static_cast<unsigned long long>(st.wrong_model),
        static_cast<unsigned long long>(st.unavailable),
        static_cast<unsigned long long>(st.exhausted), static_cast<unsigned long long>(st.expired),
        static_cast<unsigned long long>(st.internal), static_cast<unsigned long long>(st.batches),
        Join(st.policy_versions).c_str(), Join(st.advantage_versions).c_str());
    std::fflush(stdout);
  }
  std::printf("draining %s\n", f.server_id.c_str());
  std::fflush(stdout);
  // A running model call cannot be interrupted; do not wait for it for ever.
  std::thread watchdog([] {
    std::this_thread::sleep_for(std::chrono::seconds(10));
    std::fprintf(stderr,
                 "hilumi serve: a model call still runs 10 s after the stop signal; "
                 "exiting without waiting for it\n");
    std::fflush(stdout);
    std::_Exit(kExitProblem);
  });
  watchdog.detach();
  (*server)->Drain(5000);
  st = (*server)->stats();
  std::printf("stopped %s answered=%llu\n", f.server_id.c_str(),
              static_cast<unsigned long long>(st.answered));
  return kExitOk;
}

struct QueryFlags {
  std::string episode, server, version, prompt;
  size_t frame = 0;
  uint32_t n = 10, t = 20, k = 50;
  int timeout_ms = 5000;
  bool json = false;
  DdsFlags dds;
};

nlohmann::json PoseJson(const msg::ActionPose& p) {
  return {p.position().x(),    p.position().y(),    p.position().z(),    p.orientation().w(),
          p.orientation().x(), p.orientation().y(), p.orientation().z(), p.gripper()};
}

// The version to ask for: the one given, else the newest one a serving server lists.
Result<std::string> PickVersion(inference::ServerDirectory& dir, msg::ModelKind kind,
                                const QueryFlags& f) {
  if (!f.version.empty()) return f.version;
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(f.timeout_ms);
  while (std::chrono::steady_clock::now() < end) {
    for (const auto& v : dir.Servers()) {
      if (!v.alive || v.status.state() != msg::SERVER_SERVING) continue;
      if (!f.server.empty() && v.status.server_id() != f.server) continue;
      const auto& list =
          kind == msg::MODEL_POLICY ? v.status.policy_versions() : v.status.advantage_versions();
      if (!list.empty()) return list.back();
    }
    std::this_thread::sleep_for(20ms);
  }
  return UnavailableError(
      std::string("no serving server") + (f.server.empty() ? "" : " '" + f.server + "'") +
      " lists a " + (kind == msg::MODEL_POLICY ? "policy" : "advantage") + " version within " +
      std::to_string(f.timeout_ms) + " ms (is `hilumi serve` running on --dds " + f.dds.dds +
      " --domain " + std::to_string(f.dds.domain) + "?)");
}

int RunQuery(const QueryFlags& f, msg::ModelKind kind) {
  const char* what = kind == msg::MODEL_POLICY ? "query policy" : "query advantage";
  auto episode = dataset::ReadEpisodeFile(f.episode);
  if (!episode.ok()) return Fail(what, episode.status());
  if (kind == msg::MODEL_ADVANTAGE && f.frame < f.k) {
    return Fail(what, InvalidArgumentError("--frame " + std::to_string(f.frame) + " < --k " +
                                           std::to_string(f.k) + ": o_{t-K} does not exist"));
  }
  auto current = inference::ObservationFromEpisode(*episode, f.frame);
  if (!current.ok()) return Fail(what, current.status());
  auto participant = JoinDomain(f.dds, "hilumi-query");
  if (!participant.ok()) return Fail(what, participant.status());
  auto client = inference::PoolClient::Create(
      **participant, {.client_id = "admin/query", .max_attempts = 2}, nullptr);
  if (!client.ok()) return Fail(what, client.status());
  const auto started = std::chrono::steady_clock::now();
  auto version = PickVersion((*client)->directory(), kind, f);
  if (!version.ok()) return Fail(what, version.status());
  const std::string instruction = f.prompt.empty() ? episode->meta.task : f.prompt;
  // One budget for discovery and the answer.
  const auto budget = std::max(std::chrono::milliseconds(1),
                               std::chrono::milliseconds(f.timeout_ms) -
                                   std::chrono::duration_cast<std::chrono::milliseconds>(
                                       std::chrono::steady_clock::now() - started));
  nlohmann::json out;
  inference::CallMetrics metrics;
  Status status;
  if (kind == msg::MODEL_POLICY) {
    msg::PolicyRequest r;
    r.observation(*current);
    r.prompt(math::TagPrompt(instruction, true));
    r.model_version(*version);
    r.num_samples(f.n);
    r.chunk_length(f.t);
    std::promise<inference::PolicyOutcome> done;
    (*client)->SamplePolicy(
        r, budget, [&](inference::PolicyOutcome o) { done.set_value(std::move(o)); }, f.server);
    auto o = done.get_future().get();
    metrics = o.metrics;
    if (o.result.ok()) {
      out["model_version"] = o.result->model_version();
      out["server"] = o.result->header().server_id();
      nlohmann::json samples = nlohmann::json::array();
      for (const auto& c : o.result->chunks()) {
        nlohmann::json chunk = nlohmann::json::array();
        for (const auto& a : c.actions()) chunk.push_back(PoseJson(a));
        samples.push_back(chunk);
      }
      out["samples"] = samples;
      out["batch_size"] = o.result->batch_size();
    } else {
      status = o.result.status();
    }
  } else {
    auto earlier = inference::ObservationFromEpisode(*episode, f.frame - f.k);
    if (!earlier.ok()) return Fail(what, earlier.status());
    msg::AdvantageRequest r;
    r.earlier(*earlier);
    r.current(*current);
    r.horizon_k(f.k);
    r.prompt(instruction);
    r.model_version(*version);
    std::promise<inference::AdvantageOutcome> done;
    (*client)->ScoreAdvantage(
        r, budget, [&](inference::AdvantageOutcome o) { done.set_value(std::move(o)); }, f.server);
    auto o = done.get_future().get();
    metrics = o.metrics;
    if (o.result.ok()) {
      out["model_version"] = o.result->model_version();
      out["server"] = o.result->header().server_id();
      out["advantage"] = o.result->advantage();
      out["batch_size"] = o.result->batch_size();
    } else {
      status = o.result.status();
    }
  }
  if (!status.ok()) {
    std::fprintf(stderr, "hilumi %s: %s (%d attempt(s), %.1f ms)\n", what,
                 status.ToString().c_str(), metrics.attempts, metrics.total_ms);
    return kExitProblem;
  }
  out["episode"] = episode->meta.episode_id;
  out["frame"] = f.frame;
  out["timings_ms"] = {
      {"total", metrics.total_ms}, {"queue", metrics.queue_ms}, {"model", metrics.model_ms}};
  out["attempts"] = metrics.attempts;
  if (f.json) {
    std::cout << out.dump() << "\n";
    return kExitOk;
  }
  std::printf("%s frame %zu: server %s, version %s\n", episode->meta.episode_id.c_str(), f.frame,
              out["server"].get<std::string>().c_str(),
              out["model_version"].get<std::string>().c_str());
  if (kind == msg::MODEL_POLICY) {
    const auto& samples = out["samples"];
    for (size_t i = 0; i < samples.size(); ++i) {
      const auto& first = samples[i].front();
      const auto& last = samples[i].back();
      std::printf("  sample %2zu: first (%.4f %.4f %.4f g=%.3f)  last (%.4f %.4f %.4f g=%.3f)\n", i,
                  first[0].get<double>(), first[1].get<double>(), first[2].get<double>(),
                  first[7].get<double>(), last[0].get<double>(), last[1].get<double>(),
                  last[2].get<double>(), last[7].get<double>());
    }
  } else {
    std::printf("  advantage A = %.6f (K = %u)\n", out["advantage"].get<double>(), f.k);
  }
  std::printf("  total %.1f ms (queue %.1f, model %.1f, batch of %d), %d attempt(s)\n",
              metrics.total_ms, metrics.queue_ms, metrics.model_ms, out["batch_size"].get<int>(),
              metrics.attempts);
  return kExitOk;
}

}  // namespace

void AddPoolCommands(CLI::App& root, Commands& out) {
  auto sf = std::make_shared<ServeFlags>();
  std::string names;
  for (const auto& n : inference::BackendNames()) names += (names.empty() ? "" : " | ") + n;
  auto* serve = root.add_subcommand(
      "serve",
      "Run one inference server of the pool: answers the policy and advantage requests\n"
      "addressed to it (micro-batched), publishes its status every heartbeat, loads model\n"
      "versions announced on hilumi/model_version for its backend (hot-swap), and serves\n"
      "/metrics and /healthz over HTTP. Stops on SIGINT/SIGTERM after draining.\n"
      "Config file (YAML, all optional): server: {capacity, max_batch, batch_wait_ms,\n"
      "heartbeat_ms, hang_after_ms, retire_after_ms, http_port, http_address, host,\n"
      "id_check_ms},\n"
      "backend: {the backend's own keys}, models: [{version, kind, uri, sha256}].\n"
      "See docs/inference-server.md.");
  serve->add_option("--backend", sf->backend, "backend: " + names)
      ->required()
      ->check(CLI::IsMember(inference::BackendNames()));
  serve->add_option("--server-id", sf->server_id, "unique id in the pool ([A-Za-z0-9._/-], 1..64)")
      ->required();
  serve->add_option("--config", sf->config, "YAML config file");
  AddDdsFlags(serve, sf->dds);
  serve->add_option("--policy-model", sf->policy_model, "policy model to load at start (uri)");
  serve->add_option("--policy-version", sf->policy_version, "its version id (default \"policy\")");
  serve->add_option("--advantage-model", sf->advantage_model, "advantage model to load (uri)");
  serve->add_option("--advantage-version", sf->advantage_version,
                    "its version id (default \"advantage\")");
  CLI::Option* http =
      serve
          ->add_option("--http-port", sf->http_port,
                       "port of /metrics and /healthz (0 = any free port, -1 = off; "
                       "overrides server.http_port)")
          ->check(CLI::Range(-1, 65535))
          ->capture_default_str();
  serve->add_flag("--no-follow", sf->no_follow, "ignore model-version announcements");
  out.push_back({serve, [sf, http] {
                   sf->http_port_given = http->count() > 0;
                   return RunServe(*sf);
                 }});

  auto* query = root.add_subcommand(
      "query",
      "policy | advantage: one request from a recorded episode frame to the pool, answer\n"
      "and timings printed (like openpi's simple client; for checking a server by hand).");
  query->require_subcommand(1);
  for (msg::ModelKind kind : {msg::MODEL_POLICY, msg::MODEL_ADVANTAGE}) {
    auto qf = std::make_shared<QueryFlags>();
    const bool policy = kind == msg::MODEL_POLICY;
    auto* sub =
        query->add_subcommand(policy ? "policy" : "advantage",
                              policy ? "N sampled action chunks at frame K of the episode"
                                     : "the advantage f(o_{K-k}, o_K, c) between frames K-k and K");
    sub->add_option("--episode", qf->episode, "episode HDF5 file")->required();
    sub->add_option("--frame", qf->frame, "frame index K (0-based)")
        ->required()
        ->check(CLI::Validator(
            [](std::string& v) {
              return v.rfind('-', 0) == 0 ? std::string("a frame index is >= 0, got " + v)
                                          : std::string();
            },
            "K >= 0"));
    if (policy) {
      sub->add_option("--n", qf->n, "samples N")
          ->check(CLI::Range(2u, inference::kMaxSamples))
          ->capture_default_str();
      sub->add_option("--t", qf->t, "chunk length T")
          ->check(CLI::Range(1u, inference::kMaxChunkLength))
          ->capture_default_str();
    } else {
      sub->add_option("--k", qf->k, "horizon k in frames")
          ->check(CLI::Range(1u, 100000u))
          ->capture_default_str();
    }
    sub->add_option("--server", qf->server, "ask this server only (default: the pool chooses)");
    sub->add_option("--version", qf->version,
                    "model version (default: the newest a serving server lists)");
    sub->add_option("--prompt", qf->prompt, "instruction (default: the episode's task)");
    sub->add_option("--timeout-ms", qf->timeout_ms, "time budget for discovery and the answer")
        ->check(CLI::Range(1, 600000))
        ->capture_default_str();
    sub->add_flag("--json", qf->json, "print one JSON object");
    AddDdsFlags(sub, qf->dds);
    out.push_back({sub, [qf, kind] { return RunQuery(*qf, kind); }});
  }
}

}  // namespace hilumi::cli
