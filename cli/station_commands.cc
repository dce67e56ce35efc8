// `hilumi station`: one or many operator stations (stations/station.h) in this process.
#include <poll.h>
#include <signal.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

#include "command.h"
#include "dds_flags.h"
#include "hilumi/config/yaml.h"
#include "hilumi/stations/config.h"
#include "hilumi/stations/station.h"

namespace hilumi::cli {
namespace {

using namespace std::chrono_literals;
using stations::StationView;

struct StationFlags {
  std::string config;
  DdsFlags dds;
  bool sim = false;
  size_t count = 1;
  std::string sites = "sim";
  std::string spool = "spool";
  std::string stream = "auto";
  std::string host_id;
  double fps = 0;  // 0 = the config's (30)
  double ood_share = 0.5;
  uint64_t seed = 1;
  double duration_s = 0;
  uint32_t log_every_s = 10;
  bool no_observations = false;
  std::string cue_command;
};

std::vector<std::string> SplitComma(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

std::string Score(const StationView& v) {
  char buf[96];
  if (v.stream == "advantage" && std::isfinite(v.last_advantage)) {
    std::snprintf(buf, sizeof buf, "A_t %.3f %s tau_A %.3f", v.last_advantage,
                  v.last_advantage < v.tau_a ? "<" : ">=", v.tau_a);
  } else if (v.stream == "policy" && std::isfinite(v.last_es)) {
    std::snprintf(buf, sizeof buf, "ES %.3f %s tau_P %.3f", v.last_es,
                  v.last_es > v.tau_p ? ">" : "<=", v.tau_p);
  } else {
    std::snprintf(buf, sizeof buf, "no score yet");
  }
  return buf;
}

std::string Line(const StationView& v, double fps) {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "%-18s %-9s %-9s %5.1f fps  %-28s lease %4u  backlog %llu seg/%llu fr  acked "
                "%llu  triggers %llu  %s",
                v.key.c_str(), v.state.c_str(), v.stream.empty() ? "-" : v.stream.c_str(), fps,
                Score(v).c_str(), v.lease_left, static_cast<unsigned long long>(v.uploads_pending),
                static_cast<unsigned long long>(v.frames_spooled),
                static_cast<unsigned long long>(v.frames_acked),
                static_cast<unsigned long long>(v.triggers), v.detail.c_str());
  return buf;
}

std::string Totals(const std::vector<StationView>& views, const stations::HostStats& st) {
  std::map<std::string, int> states;
  uint64_t backlog = 0, spooled = 0, acked = 0, triggers = 0, bad = 0;
  for (const StationView& v : views) {
    ++states[v.state];
    backlog += v.uploads_pending;
    spooled += v.frames_spooled;
    acked += v.frames_acked;
    triggers += v.triggers;
    bad += v.frames_bad;
  }
  std::string s = std::to_string(views.size()) + " stations (";
  bool first = true;
  for (const auto& [name, n] : states) {
    s += (first ? "" : ", ") + std::to_string(n) + " " + name;
    first = false;
  }
  char buf[256];
  std::snprintf(buf, sizeof buf,
                ")  %.1f fps  tick %.2f ms  dropped %llu  bad frames %llu  backlog %llu seg/%llu "
                "fr  acked %llu  triggers %llu",
                st.measured_fps, st.mean_tick_ms,
                static_cast<unsigned long long>(st.frames_dropped),
                static_cast<unsigned long long>(bad), static_cast<unsigned long long>(backlog),
                static_cast<unsigned long long>(spooled), static_cast<unsigned long long>(acked),
                static_cast<unsigned long long>(triggers));
  return s + buf;
}

int RunStation(const StationFlags& f) {
  stations::HostConfig hc;
  if (!f.config.empty()) {
    auto root = config::LoadFile(f.config);
    if (!root.ok()) return Fail("station", root.status());
    auto read = stations::ReadHostConfig(*root, f.spool);
    if (!read.ok()) return Fail("station", read.status().WithContext(f.config));
    hc = std::move(*read);
  }
  if (f.sim) {
    const std::vector<std::string> sites = SplitComma(f.sites);
    if (sites.empty()) return Fail("station", InvalidArgumentError("--sites names no site"));
    if (f.count == 0 || f.count > 4096) {
      return Fail("station", InvalidArgumentError("--count must be 1..4096"));
    }
    stations::StationConfig defaults;
    defaults.stream = f.stream;
    defaults.sim.seed = f.seed;
    defaults.sim.ood_share = f.ood_share;
    defaults.publish_observations = !f.no_observations;
    defaults.cue_command = f.cue_command;
    for (auto& c : stations::SimulatedStations(f.count, sites, defaults, f.spool)) {
      const Status valid = stations::ValidateStationConfig(c);
      if (!valid.ok()) return Fail("station", valid);
      hc.stations.push_back(std::move(c));
    }
    if (f.config.empty()) hc.host.host_id = "sim-stations-" + sites[0];
  }
  if (hc.stations.empty()) {
    return Fail("station", InvalidArgumentError("give --config station.yaml or --sim --count N"));
  }
  if (!f.host_id.empty()) hc.host.host_id = f.host_id;
  if (f.fps > 0) hc.host.fps = f.fps;
  const bool tty = ::isatty(STDOUT_FILENO) == 1;
  // Events reach the display through a bounded queue (the tick thread must not block).
  auto mu = std::make_shared<std::mutex>();
  auto queue = std::make_shared<std::deque<std::string>>();
  auto dropped = std::make_shared<uint64_t>(0);
  hc.host.on_event = [mu, queue, dropped, tty](const std::string& key, msg::OperatorEventKind kind,
                                               const std::string& message) {
    std::lock_guard<std::mutex> lock(*mu);
    if (queue->size() >= 1000) {
      ++*dropped;
      return;
    }
    const bool cue = kind == msg::EVENT_TRIGGER;
    queue->push_back(std::string(cue && tty ? "\a" : "") + key + ": " + message);
  };

  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  auto participant = JoinDomain(f.dds, "hilumi-station-" + hc.host.host_id);
  if (!participant.ok()) return Fail("station", participant.status());
  auto host = stations::StationHost::Create(**participant, hc.host, hc.stations);
  if (!host.ok()) return Fail("station", host.status());
  std::printf("stations %zu host=%s dds=%s domain=%u coordinator=%s fps=%.1f spool=%s\n",
              hc.stations.size(), hc.host.host_id.c_str(), f.dds.dds.c_str(), f.dds.domain,
              hc.host.coordinator_id.c_str(), hc.host.fps,
              hc.stations.size() == 1 ? hc.stations[0].spool.dir.c_str() : f.spool.c_str());
  for (const StationView& v : (*host)->Views()) {
    if (hc.stations.size() <= 8) std::printf("station %s: %s\n", v.key.c_str(), v.source.c_str());
  }
  std::fflush(stdout);
  (*host)->Start();

  // On a terminal, Enter marks the subtask done at the (first) station: the operator's key.
  const bool keys = tty && ::isatty(STDIN_FILENO) == 1;
  const std::string key_station = (*host)->Views().front().key;
  termios saved{};
  if (keys) {
    std::printf("press Enter to mark the subtask done at %s\n", key_station.c_str());
    // No echo and no line editing: a typed Enter must not move the cursor under the table.
    ::tcgetattr(STDIN_FILENO, &saved);
    termios raw = saved;
    raw.c_lflag &= ~static_cast<tcflag_t>(ECHO | ICANON);
    ::tcsetattr(STDIN_FILENO, TCSANOW, &raw);
  }
  const auto started = std::chrono::steady_clock::now();
  auto last_log = started;
  size_t drawn = 0;  // lines of the live table now on screen
  const timespec every{0, 250'000'000};
  while (true) {
    const int sig = sigtimedwait(&stop, nullptr, &every);
    if (sig == SIGINT || sig == SIGTERM) break;
    if (keys) {
      pollfd in{STDIN_FILENO, POLLIN, 0};
      while (::poll(&in, 1, 0) == 1 && (in.revents & POLLIN) != 0) {
        char buf[64];
        const ssize_t n = ::read(STDIN_FILENO, buf, sizeof buf);
        if (n <= 0) break;
        for (ssize_t i = 0; i < n; ++i) {
          if (buf[i] == '\n') {
            (void)(*host)->MarkDone(key_station);
            std::lock_guard<std::mutex> lock(*mu);
            queue->push_back(key_station + ": the operator marked the subtask done");
          }
        }
      }
    }
    const auto now = std::chrono::steady_clock::now();
    const bool done =
        f.duration_s > 0 && now - started >= std::chrono::duration<double>(f.duration_s);
    std::deque<std::string> lines;
    {
      std::lock_guard<std::mutex> lock(*mu);
      lines.swap(*queue);
    }
    const auto views = (*host)->Views();
    const auto st = (*host)->stats();
    if (tty) {
      // Clear the table, print new events above it, draw it again.
      for (size_t i = 0; i < drawn; ++i) std::printf("\033[1A\033[2K");
      for (const std::string& l : lines) std::printf("%s\n", l.c_str());
      drawn = 0;
      if (views.size() <= 8) {
        for (const StationView& v : views) {
          std::printf("%s\n", Line(v, st.measured_fps).c_str());
          ++drawn;
        }
      }
      std::printf("%s\n", Totals(views, st).c_str());
      ++drawn;
    } else {
      for (const std::string& l : lines) std::printf("event %s\n", l.c_str());
      if (now - last_log >= std::chrono::seconds(f.log_every_s)) {
        last_log = now;
        if (views.size() <= 8) {
          for (const StationView& v : views) {
            std::printf("station %s\n", Line(v, st.measured_fps).c_str());
          }
        }
        std::printf("totals %s\n", Totals(views, st).c_str());
      }
    }
    std::fflush(stdout);
    if (done) break;
  }
  if (keys) ::tcsetattr(STDIN_FILENO, TCSANOW, &saved);
  std::printf("stopping: sealing open segments, returning leases, uploading for up to %u ms\n",
              hc.host.drain_ms);
  std::fflush(stdout);
  (*host)->Stop();
  {
    // Events of the stop itself (segments sealed, leases given back).
    std::lock_guard<std::mutex> lock(*mu);
    for (const std::string& l : *queue) std::printf("%s%s\n", tty ? "" : "event ", l.c_str());
    queue->clear();
  }
  uint64_t sealed = 0, acked = 0, rejected = 0, left = 0, left_frames = 0;
  for (const StationView& v : (*host)->Views()) {
    sealed += v.segments_sealed;
    acked += v.segments_acked;
    rejected += v.segments_rejected;
    left += v.uploads_pending + v.segments_unsealed;
    left_frames += v.frames_spooled;
  }
  std::printf(
      "stopped: %zu stations, segments sealed %llu, acknowledged %llu, rejected %llu (kept in "
      "<spool>/rejected), left in the spool %llu (%llu frames; sealed and uploaded at the next "
      "start)\n",
      hc.stations.size(), static_cast<unsigned long long>(sealed),
      static_cast<unsigned long long>(acked), static_cast<unsigned long long>(rejected),
      static_cast<unsigned long long>(left), static_cast<unsigned long long>(left_frames));
  if (*dropped > 0) {
    std::printf("note: %llu events were not shown (display queue full)\n",
                static_cast<unsigned long long>(*dropped));
  }
  return kExitOk;
}

}  // namespace

void AddStationCommands(CLI::App& root, Commands& out) {
  auto f = std::make_shared<StationFlags>();
  auto* app = root.add_subcommand(
      "station",
      "Run operator stations: camera + pose at 30 Hz, the round's detector (advantage or\n"
      "policy stream) over the server pool, operator cues, spool-first recording of\n"
      "corrective segments within leased frames, and upload to the coordinator. Either\n"
      "--config station.yaml (real or replayed sources) or --sim --count N (simulated\n"
      "stations for demos and load tests), all on one DDS participant. A live table on a\n"
      "terminal, plain lines otherwise. SIGINT/SIGTERM: seal, return leases, upload, exit.\n"
      "See docs/station.md.");
  app->add_option("--config", f->config, "station.yaml (docs/station.md)");
  AddDdsFlags(app, f->dds);
  app->add_flag("--sim", f->sim, "add simulated stations (with --count, --sites)");
  app->add_option("--count,-n", f->count, "simulated stations")->capture_default_str();
  app->add_option("--sites", f->sites, "comma list of sites the simulated stations spread over")
      ->capture_default_str();
  app->add_option("--spool", f->spool, "spool root: <root>/<site>-<station> per station")
      ->capture_default_str();
  app->add_option("--stream", f->stream, "simulated stations' stream: auto, advantage, policy")
      ->capture_default_str();
  app->add_option("--ood-share", f->ood_share, "share of simulated scenes off the base data")
      ->capture_default_str();
  app->add_option("--seed", f->seed, "first simulated station's scene seed")->capture_default_str();
  app->add_option("--host-id", f->host_id, "this process's client id (default from config/sites)");
  app->add_option("--fps", f->fps, "frame rate (default 30)");
  app->add_option("--duration-s", f->duration_s, "stop after this many seconds (0 = on a signal)")
      ->capture_default_str();
  app->add_option("--log-every-s", f->log_every_s, "status lines period when not on a terminal")
      ->check(CLI::Range(1, 3600))
      ->capture_default_str();
  app->add_flag("--no-observations", f->no_observations,
                "simulated stations publish neither hilumi/observation nor hilumi/action "
                "(load tests)");
  app->add_option("--cue-command", f->cue_command,
                  "simulated stations run this (sh -c) on every trigger");
  out.push_back({app, [f] { return RunStation(*f); }});
}

}  // namespace hilumi::cli
