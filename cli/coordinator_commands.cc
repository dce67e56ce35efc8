// `hilumi coordinator` (the round coordinator) and `hilumi admin` (the lab
// admin's commands to it). Thin shells over coordinator/.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "command.h"
#include "dds_flags.h"
#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/config/yaml.h"
#include "hilumi/coordinator/admin_client.h"
#include "hilumi/coordinator/coordinator.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"

namespace hilumi::cli {
namespace {

using namespace std::chrono_literals;
namespace co = coordinator;

// "08:00-18:00" -> minutes of the day.
Status ParseWindow(const std::string& text, co::SiteSpec& site) {
  int h1 = 0, m1 = 0, h2 = 0, m2 = 0;
  char tail = 0;
  if (std::sscanf(text.c_str(), "%d:%d-%d:%d%c", &h1, &m1, &h2, &m2, &tail) != 4 || h1 < 0 ||
      h1 > 23 || h2 < 0 || h2 > 23 || m1 < 0 || m1 > 59 || m2 < 0 || m2 > 59) {
    return InvalidArgumentError("site " + site.name + ": window must be HH:MM-HH:MM, got '" + text +
                                "'");
  }
  site.window_start_min = h1 * 60 + m1;
  site.window_end_min = h2 * 60 + m2;
  return Status::Ok();
}

struct CoordinatorFlags {
  std::string config, db, data, token_file;
  int http_port = 0;
  bool http_port_given = false;
  DdsFlags dds;
};

// Reads coordinator.yaml: options, sites and enrolled stations.
Status ReadCoordinatorConfig(const std::string& path, co::CoordinatorOptions& o,
                             std::vector<co::SiteSpec>& sites,
                             std::vector<std::pair<std::string, std::string>>& stations,
                             std::string& token_file) {
  HILUMI_ASSIGN_OR_RETURN(YAML::Node root, config::LoadFile(path));
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(root, path, {"coordinator", "sites", "stations"}));
  const YAML::Node c = root["coordinator"];
  HILUMI_RETURN_IF_ERROR(
      config::OnlyKeys(c, "coordinator",
                       {"id", "tick_ms", "state_every_ms", "check_episodes", "check_threads",
                        "admin_token_file", "max_segment_bytes", "http_port", "http_address"}));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "id", &o.coordinator_id, "coordinator"));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "tick_ms", &o.tick_ms, "coordinator"));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "state_every_ms", &o.state_every_ms, "coordinator"));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "check_episodes", &o.check_episodes, "coordinator"));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "check_threads", &o.check_threads, "coordinator"));
  if (o.check_threads > 8) {
    return InvalidArgumentError("coordinator: check_threads must be 0..8");
  }
  HILUMI_RETURN_IF_ERROR(config::Get(c, "max_segment_bytes", &o.max_segment_bytes, "coordinator"));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "admin_token_file", &token_file, "coordinator"));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "http_port", &o.http_port, "coordinator"));
  HILUMI_RETURN_IF_ERROR(config::Get(c, "http_address", &o.http_address, "coordinator"));
  if (o.http_port < -1 || o.http_port > 65535) {
    return InvalidArgumentError("coordinator: http_port must be -1 (no HTTP), 0 (any) or a port");
  }
  if (o.tick_ms < 10 || o.tick_ms > 60000) {
    return InvalidArgumentError("coordinator: tick_ms must be 10..60000");
  }
  const YAML::Node s = root["sites"];
  if (s && !s.IsNull()) {
    if (!s.IsSequence()) return InvalidArgumentError(path + ": sites must be a list");
    for (size_t i = 0; i < s.size(); ++i) {
      const std::string where = "sites[" + std::to_string(i) + "]";
      HILUMI_RETURN_IF_ERROR(config::OnlyKeys(s[i], where, {"name", "utc_offset_min", "window"}));
      co::SiteSpec site;
      std::string window;
      HILUMI_RETURN_IF_ERROR(config::Get(s[i], "name", &site.name, where));
      HILUMI_RETURN_IF_ERROR(config::Get(s[i], "utc_offset_min", &site.utc_offset_min, where));
      HILUMI_RETURN_IF_ERROR(config::Get(s[i], "window", &window, where));
      if (site.name.empty()) return InvalidArgumentError(where + ".name is required");
      if (!window.empty()) HILUMI_RETURN_IF_ERROR(ParseWindow(window, site));
      sites.push_back(site);
    }
  }
  const YAML::Node st = root["stations"];
  if (st && !st.IsNull()) {
    if (!st.IsSequence()) return InvalidArgumentError(path + ": stations must be a list");
    for (size_t i = 0; i < st.size(); ++i) {
      const std::string where = "stations[" + std::to_string(i) + "]";
      HILUMI_RETURN_IF_ERROR(config::OnlyKeys(st[i], where, {"id", "site"}));
      std::string id, site;
      HILUMI_RETURN_IF_ERROR(config::Get(st[i], "id", &id, where));
      HILUMI_RETURN_IF_ERROR(config::Get(st[i], "site", &site, where));
      if (id.empty() || site.empty()) return InvalidArgumentError(where + " needs id and site");
      stations.emplace_back(id, site);
    }
  }
  return Status::Ok();
}

int RunCoordinator(const CoordinatorFlags& f) {
  co::CoordinatorOptions o;
  o.http_port = f.http_port;  // the flag's default; a config's coordinator.http_port overrides it
  std::vector<co::SiteSpec> sites;
  std::vector<std::pair<std::string, std::string>> stations;
  std::string token_file = f.token_file;
  if (!f.config.empty()) {
    std::string from_config;
    Status s = ReadCoordinatorConfig(f.config, o, sites, stations, from_config);
    if (!s.ok()) return Fail("coordinator", s);
    if (token_file.empty()) token_file = from_config;
  }
  if (f.http_port_given) o.http_port = f.http_port;  // the flag wins over the config
  o.ledger_path = f.db;
  o.data_dir = f.data;
  if (!token_file.empty()) {
    auto token = ReadTokenFile(token_file);
    if (!token.ok()) return Fail("coordinator", token.status());
    o.admin_token = *token;
  } else if (const char* env = std::getenv("HILUMI_ADMIN_TOKEN"); env != nullptr) {
    o.admin_token = env;
  }
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  auto participant = JoinDomain(f.dds, "hilumi-coordinator");
  if (!participant.ok()) return Fail("coordinator", participant.status());
  auto c = co::Coordinator::Create(**participant, o);
  if (!c.ok()) return Fail("coordinator", c.status());
  for (const auto& site : sites) {
    if (Status s = (*c)->AddSite(site); !s.ok()) return Fail("coordinator", s);
  }
  for (const auto& [station, site] : stations) {
    if (Status s = (*c)->EnrollStation(station, site); !s.ok()) return Fail("coordinator", s);
  }
  if (o.admin_token.empty()) {
    std::fprintf(stderr,
                 "hilumi coordinator: no admin token (--admin-token-file, admin_token_file: or "
                 "HILUMI_ADMIN_TOKEN): every admin command will be refused\n");
  }
  std::printf(
      "coordinator %s epoch=%llu ledger=%s data=%s dds=%s domain=%u sites=%zu stations=%zu "
      "http=%s\n",
      o.coordinator_id.c_str(), static_cast<unsigned long long>((*c)->epoch()),
      o.ledger_path.c_str(), o.data_dir.c_str(), f.dds.dds.c_str(), f.dds.domain, sites.size(),
      stations.size(), (*c)->http_url().empty() ? "off" : (*c)->http_url().c_str());
  std::fflush(stdout);
  const timespec every{10, 0};
  while (true) {
    const int sig = sigtimedwait(&stop, nullptr, &every);
    if (sig == SIGINT || sig == SIGTERM) break;
    const co::CoordinatorStats st = (*c)->stats();
    std::printf(
        "status grants=%llu empty=%llu refused=%llu returns=%llu expired=%llu stored=%llu "
        "again=%llu rejected=%llu admin=%llu admin_refused=%llu\n",
        (unsigned long long)st.grants, (unsigned long long)st.grants_empty,
        (unsigned long long)st.leases_refused, (unsigned long long)st.returns,
        (unsigned long long)st.leases_expired, (unsigned long long)st.segments_stored,
        (unsigned long long)st.segments_again, (unsigned long long)st.segments_rejected,
        (unsigned long long)st.admin_commands, (unsigned long long)st.admin_refused);
    std::fflush(stdout);
  }
  c->reset();
  std::printf("stopped %s\n", o.coordinator_id.c_str());
  return kExitOk;
}

// ------------------------------------------------------------------ admin

struct AdminFlags {
  DdsFlags dds;
  std::string coordinator = "coordinator";
  std::string token;
  std::string client = "admin";
  int timeout_ms = 5000;
  bool json = false;
};

// One admin connection: a participant and a requester, joined once and kept for a watch.
class AdminSession {
 public:
  static Result<std::unique_ptr<AdminSession>> Open(const AdminFlags& f) {
    auto session = std::unique_ptr<AdminSession>(new AdminSession(f));
    if (session->token_.empty()) {
      if (const char* env = std::getenv("HILUMI_ADMIN_TOKEN"); env != nullptr) {
        session->token_ = env;
      }
    }
    if (session->token_.empty()) {
      return InvalidArgumentError("no admin token: give --token or set HILUMI_ADMIN_TOKEN");
    }
    HILUMI_ASSIGN_OR_RETURN(session->participant_, JoinDomain(f.dds, "hilumi-admin"));
    HILUMI_ASSIGN_OR_RETURN(
        session->client_,
        co::AdminClient::Create(*session->participant_, f.client, f.coordinator, session->token_));
    return session;
  }

  // Sends one verb and returns the result's JSON; waits at most --timeout-ms for the
  // coordinator to be found and as long for its answer.
  Result<nlohmann::json> Call(const std::string& verb, nlohmann::json args) {
    auto r = client_->Call(verb, std::move(args), std::chrono::milliseconds(f_.timeout_ms));
    if (!r.ok() && r.status().code() == StatusCode::kUnavailable &&
        r.status().message().rfind("no coordinator", 0) == 0) {
      return UnavailableError(r.status().message() + " on " + f_.dds.dds + " domain " +
                              std::to_string(f_.dds.domain));
    }
    return r;
  }

 private:
  explicit AdminSession(const AdminFlags& f) : f_(f), token_(f.token) {}
  const AdminFlags& f_;
  std::string token_;
  std::unique_ptr<transport::Participant> participant_;
  std::unique_ptr<co::AdminClient> client_;
};

// Sends one verb on a connection of its own.
Result<nlohmann::json> Send(const AdminFlags& f, const std::string& verb, nlohmann::json args) {
  HILUMI_ASSIGN_OR_RETURN(auto session, AdminSession::Open(f));
  return session->Call(verb, std::move(args));
}

std::string Table(const nlohmann::json& rounds) {
  std::string out = "round  phase       task                 B       D^A      D^P\n";
  for (const auto& r : rounds) {
    char line[256];
    std::snprintf(line, sizeof(line), "%-6u %-11s %-20s %-7u %-8u %-8u\n", r.value("round", 0u),
                  r.value("phase", "").c_str(), r.value("task", "").substr(0, 20).c_str(),
                  r.value("budget_frames", 0u), r.value("stored_advantage", 0u),
                  r.value("stored_policy", 0u));
    out += line;
  }
  return out;
}

std::string StatusText(const nlohmann::json& r) {
  std::string out = Table(nlohmann::json::array({r}));
  out += "\nsite        stream     share    stored   leased   open leases\n";
  for (const auto& s : r.value("progress", nlohmann::json::array())) {
    for (const char* stream : {"advantage", "policy"}) {
      const auto& p = s[stream];
      char line[160];
      std::snprintf(line, sizeof(line), "%-11s %-10s %-8u %-8u %-8u %u\n",
                    s.value("site", "").c_str(), stream, p.value("share", 0u),
                    p.value("stored", 0u), p.value("reserved", 0u), p.value("open_leases", 0u));
      out += line;
    }
  }
  out += "\nphase changes:\n";
  for (const auto& t : r.value("transitions", nlohmann::json::array())) {
    out += "  " + t.value("from", "") + " -> " + t.value("to", "") + "  by " +
           t.value("actor", "") + ": " + t.value("cause", "") + "\n";
  }
  const auto moves = r.value("rebalances", nlohmann::json::array());
  if (!moves.empty()) {
    out += "\nshares moved:\n";
    for (const auto& m : moves) {
      out += "  " + m.value("stream", "") + " " + std::to_string(m.value("frames", 0u)) +
             " frames " + m.value("from", "") + " -> " + m.value("to", "") + ": " +
             m.value("cause", "") + "\n";
    }
  }
  return out;
}

// Text another process announced, fit for a terminal table: at most `max` characters,
// control characters (escape sequences) as '?'.
std::string Plain(const std::string& text, size_t max) {
  std::string out = text.substr(0, max);
  for (char& c : out) {
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
  }
  return out;
}

// A number of a JSON answer for a table: null (none yet) is "-".
std::string Num(const nlohmann::json& v, const char* fmt) {
  if (!v.is_number()) return "-";
  char buf[32];
  std::snprintf(buf, sizeof(buf), fmt, v.get<double>());
  return buf;
}

// round status --watch: the round line, then per site and stream the ledger's counts next to
// what the stations say (docs/coordinator.md, "Watching a round").
std::string WatchText(const nlohmann::json& r) {
  const std::time_t now = std::time(nullptr);
  char when[32];
  std::strftime(when, sizeof(when), "%H:%M:%S UTC", std::gmtime(&now));
  char head[256];
  std::snprintf(head, sizeof(head), "round %u  %s  %s  B=%u  D^A %u/%u  D^P %u/%u  %s\n",
                r.value("round", 0u), r.value("task", "").c_str(), r.value("phase", "").c_str(),
                r.value("budget_frames", 0u), r.value("stored_advantage", 0u),
                r.value("budget_frames", 0u), r.value("stored_policy", 0u),
                r.value("budget_frames", 0u), when);
  std::string out = head;
  out += "site         stream     share   leased  recorded  uploaded  ms/frame  trig/min  online\n";
  for (const auto& site : r.value("progress", nlohmann::json::array())) {
    for (const char* stream : {"advantage", "policy"}) {
      const auto& p = site[stream];
      const nlohmann::json live = site.contains("live") ? site["live"][stream] : nlohmann::json();
      char line[256];
      std::snprintf(
          line, sizeof(line), "%-12s %-10s %-7u %-7u %-9s %-9u %-9s %-9s %s\n",
          site.value("site", "").substr(0, 12).c_str(), stream, p.value("share", 0u),
          p.value("reserved", 0u), Num(live.value("recorded", nlohmann::json()), "%.0f").c_str(),
          p.value("stored", 0u), Num(live.value("ms_per_frame", nlohmann::json()), "%.1f").c_str(),
          Num(live.value("triggers_per_min", nlohmann::json()), "%.0f").c_str(),
          Num(live.value("stations_online", nlohmann::json()), "%.0f").c_str());
      out += line;
    }
  }
  return out;
}

// Re-asks round.status every `interval_ms` and redraws (a TTY) or prints a block per refresh
// (a pipe; with --json one JSON line each). Ends when the round is ready, training, done or
// aborted (exit 0), on SIGINT/SIGTERM (exit 0), or when the coordinator has not answered for
// `give_up_ms` (exit 1).
int WatchRound(const AdminFlags& f, uint32_t round, int interval_ms, int give_up_ms) {
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  auto session = AdminSession::Open(f);
  if (!session.ok()) return Fail("admin round status --watch", session.status());
  const bool tty = isatty(STDOUT_FILENO) == 1;
  auto last_answer = std::chrono::steady_clock::now();
  while (true) {
    Result<nlohmann::json> r = (*session)->Call("round.status", {{"round", round}});
    if (r.ok()) {
      last_answer = std::chrono::steady_clock::now();
      if (f.json) {
        std::printf("%s\n", r->dump().c_str());
      } else {
        std::printf("%s%s%s", tty ? "\033[H\033[2J" : "", WatchText(*r).c_str(), tty ? "" : "\n");
      }
      std::fflush(stdout);
      const std::string phase = r->value("phase", "");
      if (phase == "ready" || phase == "training" || phase == "done" || phase == "aborted") {
        return kExitOk;
      }
    } else if (r.status().code() != StatusCode::kUnavailable &&
               r.status().code() != StatusCode::kDeadlineExceeded) {
      return Fail("admin round status --watch", r.status());  // unknown round, wrong token
    } else {
      const auto quiet = std::chrono::duration_cast<std::chrono::milliseconds>(
                             std::chrono::steady_clock::now() - last_answer)
                             .count();
      std::fprintf(stderr, "hilumi admin round status --watch: %s (no answer for %lld ms)\n",
                   r.status().message().c_str(), static_cast<long long>(quiet));
      if (quiet >= give_up_ms) {
        std::fprintf(stderr,
                     "hilumi admin round status --watch: the coordinator has not answered for "
                     "%lld ms; giving up\n",
                     static_cast<long long>(quiet));
        return kExitProblem;
      }
    }
    const timespec wait{interval_ms / 1000, (interval_ms % 1000) * 1000000L};
    const int sig = sigtimedwait(&stop, nullptr, &wait);
    if (sig == SIGINT || sig == SIGTERM) return kExitOk;
  }
}

int Print(const AdminFlags& f, const std::string& what, const Result<nlohmann::json>& r,
          const std::function<std::string(const nlohmann::json&)>& text) {
  if (!r.ok()) return Fail("admin " + what, r.status());
  std::printf("%s\n", f.json ? r->dump().c_str() : text(*r).c_str());
  return kExitOk;
}

// "2026-12-15T08:30:00Z" (UTC) -> Unix ns.
Result<int64_t> ParseUtc(const std::string& text) {
  std::tm tm{};
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, s = 0;
  char z = 0;
  if (std::sscanf(text.c_str(), "%d-%d-%dT%d:%d:%d%c", &y, &mo, &d, &h, &mi, &s, &z) != 7 ||
      z != 'Z' || mo < 1 || mo > 12 || d < 1 || d > 31 || h < 0 || h > 23 || mi < 0 || mi > 59 ||
      s < 0 || s > 59) {
    return InvalidArgumentError("--at must be UTC like 2026-12-15T08:30:00Z, got '" + text + "'");
  }
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  tm.tm_sec = s;
  const time_t t = timegm(&tm);
  if (t < 0 || tm.tm_mday != d) {  // timegm moved 31 February into March
    return InvalidArgumentError("--at names no such date: '" + text + "'");
  }
  if (t < std::time(nullptr)) {
    return InvalidArgumentError("--at " + text +
                                " is in the past; use `round plan` and `round start` to start now");
  }
  return static_cast<int64_t>(t) * 1000000000LL;
}

struct PlanFlags {
  std::string task, sites, order = "sequential", policy_version, advantage_version, at;
  uint32_t budget = 0, lease_frames = 300;
  int64_t lease_ttl_ms = 120000, rebalance_after_ms = 0;
  double tau_p = 0, tau_a = 0;
  bool after_previous = false;
};

void AddPlanFlags(CLI::App* app, PlanFlags& p, bool schedule) {
  app->add_option("--task", p.task, "instruction c of the round")->required();
  app->add_option("--budget", p.budget, "B: frames per stream (D^A_r and D^P_r)")->required();
  app->add_option("--sites", p.sites, "participating sites, comma separated")->required();
  app->add_option("--order", p.order, "sequential (D^A then D^P, the paper) or parallel")
      ->check(CLI::IsMember({"sequential", "parallel"}))
      ->capture_default_str();
  app->add_option("--tau-p", p.tau_p, "tau_P for the stations");
  app->add_option("--tau-a", p.tau_a, "tau_A for the stations");
  app->add_option("--policy-version", p.policy_version, "theta_{r-1} to collect with");
  app->add_option("--advantage-version", p.advantage_version, "psi_{r-1} to collect with");
  app->add_option("--lease-frames", p.lease_frames, "frames per lease at most")
      ->capture_default_str();
  app->add_option("--lease-ttl-ms", p.lease_ttl_ms, "a lease expires after this")
      ->capture_default_str();
  app->add_option("--rebalance-after-ms", p.rebalance_after_ms,
                  "move the unused share of a site silent this long (no lease request, no "
                  "upload) to the live sites; 0 = never")
      ->capture_default_str();
  app->add_flag("--after-previous", p.after_previous,
                "start by itself once the round before is ready");
  if (schedule) {
    app->add_option("--at", p.at, "start time, UTC: 2026-12-15T08:30:00Z")->required();
  }
}

Result<nlohmann::json> PlanArgs(const PlanFlags& p) {
  nlohmann::json a = {{"task", p.task},
                      {"budget", p.budget},
                      {"order", p.order},
                      {"tau_p", p.tau_p},
                      {"tau_a", p.tau_a},
                      {"policy_version", p.policy_version},
                      {"advantage_version", p.advantage_version},
                      {"lease_frames", p.lease_frames},
                      {"lease_ttl_ms", p.lease_ttl_ms},
                      {"rebalance_after_ms", p.rebalance_after_ms},
                      {"after_previous", p.after_previous}};
  nlohmann::json sites = nlohmann::json::array();
  std::string rest = p.sites;
  while (!rest.empty()) {
    const size_t comma = rest.find(',');
    const std::string one = rest.substr(0, comma);
    if (!one.empty()) sites.push_back(one);
    rest = comma == std::string::npos ? "" : rest.substr(comma + 1);
  }
  a["sites"] = sites;
  if (!p.at.empty()) {
    HILUMI_ASSIGN_OR_RETURN(const int64_t ns, ParseUtc(p.at));
    a["start_at_ns"] = ns;
  }
  return a;
}

}  // namespace

void AddCoordinatorCommands(CLI::App& root, Commands& out) {
  auto cf = std::make_shared<CoordinatorFlags>();
  CLI::App* c = root.add_subcommand(
      "coordinator",
      "Run the round coordinator: SQLite ledger, equal per-site budgets per stream, frame\n"
      "leases, segment ingest into DATA/rounds/<r>/<stream>/<site>/, round phases, admin\n"
      "commands (hilumi admin). Stops on SIGINT/SIGTERM; a restart continues from the ledger.\n"
      "Config (YAML, optional): coordinator: {id, tick_ms, state_every_ms, check_episodes,\n"
      "check_threads, "
      "max_segment_bytes, admin_token_file, http_port, http_address}, sites: [{name,\n"
      "utc_offset_min, window: \"08:00-18:00\"}], stations: [{id, site}]. HTTP: GET /metrics,\n"
      "/healthz. See docs/coordinator.md.");
  c->add_option("--config", cf->config, "coordinator.yaml")->check(CLI::ExistingFile);
  c->add_option("--db", cf->db, "the ledger (SQLite file; created if missing)")->required();
  c->add_option("--data", cf->data, "data directory for the rounds' datasets")->required();
  c->add_option("--admin-token-file", cf->token_file,
                "file holding the shared admin token (else admin_token_file: or "
                "HILUMI_ADMIN_TOKEN)");
  auto* http = c->add_option("--http-port", cf->http_port,
                             "serve /metrics and /healthz on 127.0.0.1:PORT; 0 = any free port "
                             "(printed at start), -1 = none (overrides coordinator.http_port)")
                   ->capture_default_str();
  AddDdsFlags(c, cf->dds);
  out.push_back({c, [cf, http] {
                   cf->http_port_given = http->count() > 0;
                   return RunCoordinator(*cf);
                 }});

  auto af = std::make_shared<AdminFlags>();
  CLI::App* admin = root.add_subcommand(
      "admin",
      "The lab admin's commands to the coordinator over DDS (token: --token or\n"
      "HILUMI_ADMIN_TOKEN). --json prints the coordinator's JSON answer.");
  admin->require_subcommand(1);
  // The admin's own flags (--json, --token, --domain, ...) also after the subcommand words:
  // subcommands made from here on inherit this.
  admin->fallthrough();
  admin->add_option("--token", af->token, "the shared admin token");
  admin->add_option("--coordinator", af->coordinator, "the coordinator's id")
      ->capture_default_str();
  admin->add_option("--as", af->client, "who you are, for the ledger's record")
      ->capture_default_str();
  admin->add_option("--timeout-ms", af->timeout_ms, "how long to wait for the coordinator")
      ->check(CLI::Range(100, 600000))
      ->capture_default_str();
  admin->add_flag("--json", af->json, "print JSON");
  AddDdsFlags(admin, af->dds);

  CLI::App* round = admin->add_subcommand("round", "plan, start and watch rounds");
  round->require_subcommand(1);
  for (const bool schedule : {false, true}) {
    auto pf = std::make_shared<PlanFlags>();
    CLI::App* plan = round->add_subcommand(
        schedule ? "schedule" : "plan",
        schedule ? "plan a round that starts by itself at a set time (UTC)"
                 : "plan a round (it starts with `round start`, or --after-previous)");
    AddPlanFlags(plan, *pf, schedule);
    out.push_back({plan, [af, pf] {
                     auto args = PlanArgs(*pf);
                     if (!args.ok()) return Fail("admin round plan", args.status());
                     return Print(*af, "round plan", Send(*af, "round.plan", *args),
                                  [](const nlohmann::json& j) {
                                    return "planned round " + j["round"].dump();
                                  });
                   }});
  }
  for (const char* verb : {"start", "pause", "resume", "abort"}) {
    auto n = std::make_shared<uint32_t>(0);
    auto cause = std::make_shared<std::string>();
    CLI::App* sub = round->add_subcommand(verb, std::string(verb) + " a round");
    sub->add_option("round", *n, "round number")->required();
    sub->add_option("--cause", *cause,
                    std::string(verb) == "abort" ? "why (required)" : "why (for the ledger)");
    const std::string v = verb;
    out.push_back({sub, [af, n, cause, v] {
                     nlohmann::json args = {{"round", *n}};
                     if (!cause->empty()) args["cause"] = *cause;
                     return Print(*af, "round " + v, Send(*af, "round." + v, args),
                                  [](const nlohmann::json& j) {
                                    return "round " + j["round"].dump() + " is " +
                                           j.value("phase", "");
                                  });
                   }});
  }
  {
    auto n = std::make_shared<uint32_t>(0);
    auto watch = std::make_shared<bool>(false);
    auto interval = std::make_shared<int>(2000);
    auto give_up = std::make_shared<int>(60000);
    CLI::App* sub = round->add_subcommand(
        "status",
        "one round: shares, progress, phase changes; with --watch a live table per site and\n"
        "stream (share, leased, recorded by the stations, uploaded, collection ms per recorded\n"
        "frame, triggers per minute, stations online) until the round is ready or aborted");
    sub->add_option("round", *n, "round number")->required();
    sub->add_flag("--watch", *watch, "refresh until the round ends (Ctrl-C stops)");
    sub->add_option("--interval-ms", *interval, "refresh period of --watch")
        ->check(CLI::Range(100, 3600000))
        ->capture_default_str();
    sub->add_option("--give-up-ms", *give_up,
                    "--watch exits 1 once the coordinator has not answered for this long")
        ->check(CLI::Range(1000, 86400000))
        ->capture_default_str();
    out.push_back({sub, [af, n, watch, interval, give_up] {
                     if (*watch) return WatchRound(*af, *n, *interval, *give_up);
                     return Print(*af, "round status", Send(*af, "round.status", {{"round", *n}}),
                                  StatusText);
                   }});
  }
  {
    CLI::App* sub = round->add_subcommand("list", "every round with its phase and progress");
    out.push_back({sub, [af] {
                     return Print(*af, "round list",
                                  Send(*af, "round.list", nlohmann::json::object()),
                                  [](const nlohmann::json& j) { return Table(j["rounds"]); });
                   }});
  }
  CLI::App* site = admin->add_subcommand("site", "sites");
  site->require_subcommand(1);
  out.push_back({site->add_subcommand("list", "sites with their collection windows"), [af] {
                   return Print(*af, "site list", Send(*af, "site.list", nlohmann::json::object()),
                                [](const nlohmann::json& j) {
                                  std::string t = "site                 utc offset  window\n";
                                  for (const auto& s : j["sites"]) {
                                    char line[160];
                                    std::string w = "always";
                                    if (s.contains("window_start_min")) {
                                      const int a = s["window_start_min"], b = s["window_end_min"];
                                      char buf[32];
                                      std::snprintf(buf, sizeof(buf), "%02d:%02d-%02d:%02d", a / 60,
                                                    a % 60, b / 60, b % 60);
                                      w = buf;
                                    }
                                    std::snprintf(line, sizeof(line), "%-20s %-11d %s\n",
                                                  s.value("site", "").c_str(),
                                                  s.value("utc_offset_min", 0), w.c_str());
                                    t += line;
                                  }
                                  return t;
                                });
                 }});
  CLI::App* station = admin->add_subcommand("station", "stations");
  station->require_subcommand(1);
  out.push_back(
      {station->add_subcommand("list",
                               "enrolled stations, and stations heard but not enrolled, with "
                               "what each last announced (hilumi/station_status)"),
       [af] {
         return Print(
             *af, "station list", Send(*af, "station.list", nlohmann::json::object()),
             [](const nlohmann::json& j) {
               std::string t =
                   "station                        site         enrolled online state       "
                   "round stream     recorded spooled acked\n";
               for (const auto& s : j["stations"]) {
                 char line[256];
                 const bool heard = !s["state"].is_null();
                 std::snprintf(line, sizeof(line),
                               "%-30s %-12s %-8s %-6s %-11s %-5s %-10s %-8s %-7s %s\n",
                               Plain(s.value("station", ""), 30).c_str(),
                               Plain(s.value("site", ""), 12).c_str(),
                               s.value("enrolled", false) ? "yes" : "NO",
                               s.value("online", false) ? "yes" : "no",
                               heard ? s.value("state", "").c_str() : "never heard",
                               heard ? std::to_string(s.value("round", 0u)).c_str() : "-",
                               heard ? s.value("stream", "").c_str() : "-",
                               Num(s.value("frames_recorded", nlohmann::json()), "%.0f").c_str(),
                               Num(s.value("frames_spooled", nlohmann::json()), "%.0f").c_str(),
                               Num(s.value("frames_acked", nlohmann::json()), "%.0f").c_str());
                 t += line;
               }
               return t;
             });
       }});
  CLI::App* server = admin->add_subcommand("server", "inference servers");
  server->require_subcommand(1);
  out.push_back(
      {server->add_subcommand("list",
                              "inference servers the coordinator hears (hilumi/server_status): "
                              "state, models, queue, latency; lost after 3 silent heartbeats"),
       [af] {
         return Print(*af, "server list", Send(*af, "server.list", nlohmann::json::object()),
                      [](const nlohmann::json& j) {
                        if (j["servers"].empty()) return std::string("no inference server heard\n");
                        std::string t =
                            "server               alive state     queue     latency ms  policy / "
                            "advantage versions\n";
                        for (const auto& s : j["servers"]) {
                          std::string versions;
                          for (const auto& v : s["policy_versions"])
                            versions += v.get<std::string>() + " ";
                          versions += "/";
                          for (const auto& v : s["advantage_versions"])
                            versions += " " + v.get<std::string>();
                          char line[512];
                          std::snprintf(line, sizeof(line), "%-20s %-5s %-9s %-9s %-11s %s\n",
                                        Plain(s.value("server", ""), 20).c_str(),
                                        s.value("alive", false) ? "yes" : "LOST",
                                        s.value("state", "").c_str(),
                                        (std::to_string(s.value("queue_depth", 0u)) + "/" +
                                         std::to_string(s.value("capacity", 0u)))
                                            .c_str(),
                                        Num(s["mean_latency_ms"], "%.1f").c_str(),
                                        Plain(versions, 200).c_str());
                          t += line;
                        }
                        return t;
                      });
       }});
  CLI::App* trigger = admin->add_subcommand("trigger", "operator cues");
  trigger->require_subcommand(1);
  out.push_back(
      {trigger->add_subcommand("list", "the latest triggers the stations announced, newest first"),
       [af] {
         return Print(
             *af, "trigger list", Send(*af, "trigger.list", nlohmann::json::object()),
             [](const nlohmann::json& j) {
               if (j["triggers"].empty()) return std::string("no trigger heard\n");
               std::string t =
                   "heard (UTC)  site/station                   frame    kind       score     "
                   "threshold  message\n";
               for (const auto& e : j["triggers"]) {
                 const std::time_t heard =
                     static_cast<std::time_t>(e.value("heard_ns", int64_t{0}) / 1000000000);
                 char when[16];
                 std::strftime(when, sizeof(when), "%H:%M:%S", std::gmtime(&heard));
                 char line[256];
                 std::snprintf(
                     line, sizeof(line), "%-12s %-30s %-8s %-10s %-9s %-10s ", when,
                     Plain(e.value("site", "") + "/" + e.value("station", ""), 30).c_str(),
                     std::to_string(e.value("frame", 0ull)).c_str(), e.value("kind", "").c_str(),
                     Num(e["score"], "%.4f").c_str(), Num(e["threshold"], "%.4f").c_str());
                 t += line;
                 t += Plain(e.value("message", ""), 80) + "\n";
               }
               return t;
             });
       }});
}

}  // namespace hilumi::cli
