// The coordinator service (coordinator.h).
#include "hilumi/coordinator/coordinator.h"

#include <httplib.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <type_traits>
#include <vector>

#include "dashboard.h"
#include "fleet.h"
#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/inference/pool_client.h"
#include "hilumi/metrics/http_endpoint.h"
#include "hilumi/metrics/registry.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/segment_transfer.h"
#include "hilumi/transport/topics.h"

namespace hilumi::coordinator {
namespace {

namespace topics = transport::topics;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

const Actor kSelf{"coordinator"};

Result<EpisodeStream> StreamOf(msg::Stream s) {
  if (s == msg::STREAM_ADVANTAGE) return EpisodeStream::kAdvantage;
  if (s == msg::STREAM_POLICY) return EpisodeStream::kPolicy;
  return InvalidArgumentError("stream must be advantage or policy, not base");
}

msg::RoundPhase ToMsg(Phase p) { return static_cast<msg::RoundPhase>(static_cast<int>(p)); }

msg::ReplyCode CodeFor(const Status& s) {
  switch (s.code()) {
    case StatusCode::kInvalidArgument:
    case StatusCode::kNotFound:
      return msg::REPLY_INVALID_ARGUMENT;
    case StatusCode::kFailedPrecondition:  // "round 2 is planned; it cannot become paused"
      return msg::REPLY_INVALID_ARGUMENT;
    case StatusCode::kUnavailable:
      return msg::REPLY_UNAVAILABLE;
    case StatusCode::kResourceExhausted:
      return msg::REPLY_RESOURCE_EXHAUSTED;
    default:
      return msg::REPLY_INTERNAL;
  }
}

// Whether `s` says a file is gone or is not what it should be (for good), rather than that
// the coordinator's own disk failed now.
bool Gone(const Status& s) {
  return s.code() == StatusCode::kNotFound || s.code() == StatusCode::kInvalidArgument ||
         s.code() == StatusCode::kAlreadyExists;
}

// Links `from` to `to` (same file system), or copies it; a `to` that exists
// must have `sha256`. Returns whether this call created `to`.
Result<bool> Place(const std::string& from, const std::string& to, const std::string& sha256) {
  std::error_code ec;
  fs::create_directories(fs::path(to).parent_path(), ec);
  if (ec)
    return UnavailableError("cannot create " + fs::path(to).parent_path().string() + ": " +
                            ec.message());
  if (fs::exists(to)) {
    if (fs::equivalent(from, to, ec) && !ec) return false;  // a link to it already: the same bytes
    HILUMI_ASSIGN_OR_RETURN(const std::string have, Sha256File(to));
    if (have != sha256) {
      return AlreadyExistsError(to + " already holds another file (SHA-256 " + have + ")");
    }
    return false;
  }
  if (::link(from.c_str(), to.c_str()) != 0) {
    const int err = errno;
    if (err != EXDEV) return ErrnoStatus(err, "linking " + from + " to " + to);
    // Another file system: a copy under a temporary name, renamed when complete, so a crash
    // mid-copy never leaves a torn file under the final name.
    const std::string temp = to + ".partial";
    fs::copy_file(from, temp, fs::copy_options::overwrite_existing, ec);
    if (ec) {
      fs::remove(temp, ec);
      return UnavailableError("copying " + from + " to " + temp + ": " + ec.message());
    }
    HILUMI_RETURN_IF_ERROR(CommitFile(temp, to));
  }
  return true;
}

}  // namespace

class Coordinator::Impl : public std::enable_shared_from_this<Coordinator::Impl> {
 public:
  Impl(transport::Participant& participant, CoordinatorOptions options)
      : participant_(participant), options_(std::move(options)) {}

  Status Start() {
    if (options_.ledger_path.empty()) return InvalidArgumentError("coordinator: no ledger path");
    if (options_.data_dir.empty()) return InvalidArgumentError("coordinator: no data directory");
    std::error_code ec;
    fs::create_directories(options_.data_dir + "/incoming", ec);
    if (ec) {
      return UnavailableError("coordinator: cannot create " + options_.data_dir +
                              "/incoming: " + ec.message());
    }
    // One coordinator per ledger: a second one would grant the same frames twice.
    auto lock = FileLock::Acquire(options_.ledger_path + ".lock");
    if (!lock.ok()) {
      return Status(lock.status().code(), "coordinator: the ledger " + options_.ledger_path +
                                              " is in use: " + lock.status().message());
    }
    ledger_lock_.emplace(std::move(*lock));
    HILUMI_ASSIGN_OR_RETURN(ledger_, Ledger::Open(options_.ledger_path));
    {
      std::lock_guard<std::mutex> guard(mutex_);
      HILUMI_ASSIGN_OR_RETURN(auto rounds, ledger_->Rounds());
      for (const RoundInfo& r : rounds) {
        if (r.phase == Phase::kCollecting || r.phase == Phase::kPaused ||
            r.phase == Phase::kSealing) {  // unfinished; a trainer may own the others' files
          HILUMI_RETURN_IF_ERROR(MoveOrphans(r.round));
        }
      }
    }
    std::weak_ptr<Impl> weak = weak_from_this();
    HILUMI_ASSIGN_OR_RETURN(state_pub_,
                            participant_.CreatePublisher<msg::RoundState>(topics::kRoundState));
    typename transport::Replier<msg::LeaseRequest, msg::LeaseGrant>::Options ro;
    ro.server_id = options_.coordinator_id;
    ro.request_topic = topics::kLeaseRequest;
    ro.reply_topic = topics::kLeaseGrant;
    HILUMI_ASSIGN_OR_RETURN(
        leases_, (transport::Replier<msg::LeaseRequest, msg::LeaseGrant>::Create(
                     participant_, ro,
                     [weak](const msg::LeaseRequest& r, transport::ReplyHandle<msg::LeaseGrant> h) {
                       if (auto self = weak.lock()) self->OnLease(r, std::move(h));
                     })));
    transport::SubscriberCallbacks<msg::LeaseReturn> rc;
    rc.on_sample = [weak](const msg::LeaseReturn& r, const transport::SampleInfo&) {
      if (auto self = weak.lock()) self->OnReturn(r);
    };
    HILUMI_ASSIGN_OR_RETURN(
        returns_, participant_.CreateSubscriber<msg::LeaseReturn>(topics::kLeaseReturn, rc));
    transport::SegmentReceiver::Options so;
    so.receiver_id = options_.coordinator_id;
    so.dir = options_.data_dir + "/incoming";
    so.epoch = ledger_->epoch();
    so.max_segment_bytes = options_.max_segment_bytes;
    so.handler_threads = options_.check_threads;
    HILUMI_ASSIGN_OR_RETURN(receiver_, transport::SegmentReceiver::Create(
                                           participant_, so,
                                           [weak](const msg::SegmentManifest& m,
                                                  const std::string& path) -> Result<uint32_t> {
                                             auto self = weak.lock();
                                             if (!self)
                                               return UnavailableError("coordinator stopping");
                                             return self->Ingest(m, path);
                                           }));
    typename transport::Replier<msg::AdminCommand, msg::AdminReply>::Options ao;
    ao.server_id = options_.coordinator_id;
    ao.request_topic = topics::kAdminCommand;
    ao.reply_topic = topics::kAdminReply;
    HILUMI_ASSIGN_OR_RETURN(
        admin_, (transport::Replier<msg::AdminCommand, msg::AdminReply>::Create(
                    participant_, ao,
                    [weak](const msg::AdminCommand& c, transport::ReplyHandle<msg::AdminReply> h) {
                      auto self = weak.lock();
                      if (!self) return;
                      Result<std::string> out =
                          self->Admin(c.verb(), c.args_json(), c.header().client_id());
                      if (!out.ok()) {
                        (void)h.Fail(CodeFor(out.status()), out.status().message());
                        return;
                      }
                      msg::AdminReply reply;
                      reply.header().code(msg::REPLY_OK);
                      reply.result_json(*out);
                      (void)h.Send(std::move(reply));
                    })));
    // The fleet: servers (a directory like the stations' pool clients keep), stations'
    // statuses and operator cues, for the admin verbs and the dashboard.
    HILUMI_ASSIGN_OR_RETURN(servers_, inference::ServerDirectory::Create(participant_));
    transport::SubscriberCallbacks<msg::StationStatus> sc;
    sc.on_sample = [weak](const msg::StationStatus& st, const transport::SampleInfo&) {
      if (auto self = weak.lock()) self->fleet_.OnStatus(st, Clock::now());
    };
    sc.on_instance_gone = [weak](const msg::StationStatus& last, transport::InstanceState) {
      if (auto self = weak.lock()) self->fleet_.OnGone(last.station_key());
    };
    HILUMI_ASSIGN_OR_RETURN(station_status_, participant_.CreateSubscriber<msg::StationStatus>(
                                                 topics::kStationStatus, sc));
    transport::SubscriberCallbacks<msg::OperatorEvent> oc;
    oc.on_sample = [weak](const msg::OperatorEvent& e, const transport::SampleInfo&) {
      if (auto self = weak.lock()) self->fleet_.OnEvent(e, Clock::now(), transport::UnixNanos());
    };
    HILUMI_ASSIGN_OR_RETURN(operator_events_, participant_.CreateSubscriber<msg::OperatorEvent>(
                                                  topics::kOperatorEvent, oc));
    HILUMI_RETURN_IF_ERROR(SetUpMetrics());
    if (options_.http_port >= 0) {
      std::weak_ptr<Impl> self = weak_from_this();
      metrics::HttpOptions http;
      http.address = options_.http_address;
      http.port = options_.http_port;
      http.add_routes = [self](httplib::Server& server) { AddDashboardRoutes(server, self); };
      HILUMI_ASSIGN_OR_RETURN(http_,
                              metrics::HttpEndpoint::Create(http, metrics_, [self]() -> Status {
                                auto impl = self.lock();
                                if (!impl) return UnavailableError("stopping");
                                return impl->Health();
                              }));
    }
    last_tick_at_ = Clock::now();
    ScheduleTick();
    return Status::Ok();
  }

  // The counters of stats_ and the active round's progress, read at each scrape.
  Status SetUpMetrics() {
    std::weak_ptr<Impl> weak = weak_from_this();
    auto stat = [weak](uint64_t CoordinatorStats::*field) {
      return [weak, field]() -> double {
        auto self = weak.lock();
        if (!self) return 0;
        std::lock_guard<std::mutex> lock(self->mutex_);
        if (self->stopped_) return 0;
        return static_cast<double>(self->stats_.*field);
      };
    };
    struct CounterDef {
      const char* name;
      const char* help;
      metrics::Labels labels;
      uint64_t CoordinatorStats::*field;
    };
    const CounterDef counters[] = {
        {"hilumi_coordinator_grants_total",
         "Lease requests answered, by frames granted or not",
         {{"frames", "some"}},
         &CoordinatorStats::grants},
        {"hilumi_coordinator_grants_total",
         "",
         {{"frames", "none"}},
         &CoordinatorStats::grants_empty},
        {"hilumi_coordinator_leases_refused_total",
         "Lease requests refused (unknown round, unenrolled station, ...)",
         {},
         &CoordinatorStats::leases_refused},
        {"hilumi_coordinator_lease_returns_total",
         "Lease returns, by outcome",
         {{"outcome", "accepted"}},
         &CoordinatorStats::returns},
        {"hilumi_coordinator_lease_returns_total",
         "",
         {{"outcome", "refused"}},
         &CoordinatorStats::returns_refused},
        {"hilumi_coordinator_leases_expired_total",
         "Leases that expired unreturned",
         {},
         &CoordinatorStats::leases_expired},
        {"hilumi_coordinator_segments_total",
         "Segments answered: stored, stored before (acknowledged again), rejected, deferred "
         "(not now: kept by the receiver and tried again)",
         {{"outcome", "stored"}},
         &CoordinatorStats::segments_stored},
        {"hilumi_coordinator_segments_total",
         "",
         {{"outcome", "again"}},
         &CoordinatorStats::segments_again},
        {"hilumi_coordinator_segments_total",
         "",
         {{"outcome", "rejected"}},
         &CoordinatorStats::segments_rejected},
        {"hilumi_coordinator_segments_total",
         "",
         {{"outcome", "deferred"}},
         &CoordinatorStats::segments_deferred},
        {"hilumi_coordinator_frames_rebalanced_total",
         "Frames moved from idle sites' shares to live sites",
         {},
         &CoordinatorStats::frames_rebalanced},
        {"hilumi_coordinator_orphans_moved_total",
         "Files in round directories that the ledger did not list, moved to orphans/",
         {},
         &CoordinatorStats::orphans_moved},
        {"hilumi_coordinator_phase_changes_total",
         "Round phase changes made by the coordinator",
         {},
         &CoordinatorStats::phase_changes},
        {"hilumi_coordinator_admin_commands_total",
         "Admin commands, by token check",
         {{"token", "accepted"}},
         &CoordinatorStats::admin_commands},
        {"hilumi_coordinator_admin_commands_total",
         "",
         {{"token", "refused"}},
         &CoordinatorStats::admin_refused},
    };
    std::string help;
    for (const CounterDef& c : counters) {
      if (*c.help != '\0') help = c.help;
      HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackCounter(c.name, help, c.labels, stat(c.field)));
    }
    HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackGauge(
        "hilumi_coordinator_epoch", "The ledger epoch this coordinator runs under", {},
        [weak]() -> double {
          auto self = weak.lock();
          if (!self) return 0;
          std::lock_guard<std::mutex> lock(self->mutex_);
          if (self->stopped_) return 0;
          return static_cast<double>(self->ledger_->epoch());
        }));
    // The round being collected (or paused, or sealing): its number, B and frames stored.
    auto active = [weak](int what) {
      return [weak, what]() -> double {
        auto self = weak.lock();
        if (!self) return 0;
        std::lock_guard<std::mutex> lock(self->mutex_);
        if (self->stopped_) return 0;
        auto rounds = self->ledger_->Rounds();
        if (!rounds.ok()) return 0;
        for (const RoundInfo& r : *rounds) {
          if (r.phase != Phase::kCollecting && r.phase != Phase::kPaused &&
              r.phase != Phase::kSealing) {
            continue;
          }
          if (what == 0) return r.round;
          if (what == 1) return r.plan.budget;
          auto p = self->ledger_->Progress(r.round);
          if (!p.ok()) return 0;
          return what == 2 ? p->stored_advantage : p->stored_policy;
        }
        return 0;
      };
    };
    HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackGauge(
        "hilumi_coordinator_active_round", "The round collecting, paused or sealing; 0 if none", {},
        active(0)));
    HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackGauge("hilumi_coordinator_round_budget_frames",
                                                     "B of the active round, per stream", {},
                                                     active(1)));
    HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackGauge(
        "hilumi_coordinator_round_stored_frames", "Frames stored in the active round, per stream",
        {{"stream", "advantage"}}, active(2)));
    HILUMI_RETURN_IF_ERROR(metrics_.AddCallbackGauge("hilumi_coordinator_round_stored_frames", "",
                                                     {{"stream", "policy"}}, active(3)));
    return Status::Ok();
  }

  // /healthz: 503 while the tick is stalled or its last run failed.
  Status Health() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return UnavailableError("stopping");
    const auto stalled = Clock::now() - last_tick_at_;
    const auto limit = std::chrono::milliseconds(std::max<uint32_t>(2000, 20 * options_.tick_ms));
    if (stalled > limit) {
      return UnavailableError(
          "the coordinator has not ticked for " +
          std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(stalled).count()) +
          " ms (expiry, schedules and sealing wait)");
    }
    if (!tick_error_.empty()) return UnavailableError("the last tick failed: " + tick_error_);
    return Status::Ok();
  }

  Result<std::string> Admin(const std::string& verb, const std::string& args_json,
                            const std::string& client_id);

  // GET / (the dashboard page) and POST /api/admin: {"verb": "round.status",
  // "args": {...}} with "Authorization: Bearer <admin token>", answered with
  // Admin()'s JSON (200), or {"error": ...} with 403 for a wrong or missing
  // token, 400 for a bad command, 503 while stopping.
  static void AddDashboardRoutes(httplib::Server& server, std::weak_ptr<Impl> self) {
    server.set_payload_max_length(64 * 1024);
    server.Get("/", [](const httplib::Request&, httplib::Response& res) {
      res.set_header("Cache-Control", "no-store");
      res.set_content(std::string(DashboardHtml()), "text/html; charset=utf-8");
    });
    server.Post("/api/admin", [self](const httplib::Request& req, httplib::Response& res) {
      auto answer = [&res](int code, const std::string& error) {
        res.status = code;
        res.set_content(nlohmann::json{{"error", error}}.dump(), "application/json");
      };
      auto impl = self.lock();
      if (!impl) return answer(503, "coordinator stopping");
      auto body = ParseJson(req.body, "request body");
      if (!body.ok()) return answer(400, body.status().message());
      if (!body->is_object() || !body->contains("verb") || !(*body)["verb"].is_string()) {
        return answer(400, "expected {\"verb\": \"...\", \"args\": {...}}");
      }
      nlohmann::json args = body->value("args", nlohmann::json::object());
      if (!args.is_object()) return answer(400, "\"args\" must be a JSON object");
      const std::string auth = req.get_header_value("Authorization");
      args["token"] = auth.rfind("Bearer ", 0) == 0 ? auth.substr(7) : std::string();
      const std::string verb = (*body)["verb"].get<std::string>();
      Result<std::string> out = impl->Admin(verb, args.dump(), "http:" + req.remote_addr);
      if (out.ok()) {
        res.set_header("Cache-Control", "no-store");
        res.set_content(*out, "application/json");
        return;
      }
      const std::string& why = out.status().message();
      if (why.rfind("admin command refused", 0) == 0) return answer(403, why);
      answer(out.status().code() == StatusCode::kUnavailable ? 503 : 400, why);
    });
  }

  void Shutdown() {
    // The endpoints first, while everything still works: an upload being checked now finishes
    // and is recorded (stopping first would reject a good segment, for good; with check
    // threads its ack is not sent, and the station's next announcement after the restart is
    // answered from the ledger), and no callback runs once they are destroyed.
    http_.reset();
    receiver_.reset();
    admin_.reset();
    leases_.reset();
    returns_.reset();
    station_status_.reset();
    operator_events_.reset();
    servers_.reset();
    // Then the ledger is closed here, not when the last reference goes (a tick running now
    // holds one): once the Coordinator is destroyed, its ledger is closed and its lock
    // released, so a new one can open it at once. Every later tick sees stopped_.
    std::lock_guard<std::mutex> lock(mutex_);
    stopped_ = true;
    participant_.executor().Cancel(tick_timer_);
    ledger_.reset();
    ledger_lock_.reset();
  }

  // ----------------------------------------------------------- leases

  void OnLease(const msg::LeaseRequest& r, transport::ReplyHandle<msg::LeaseGrant> h) {
    msg::LeaseGrant g;
    g.site(r.site());
    g.station(r.station());
    g.stream(r.stream());
    g.round(r.round());
    Status failed;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopped_) return;  // no answer: the station asks again
      g.epoch(ledger_->epoch());
      auto stream = StreamOf(r.stream());
      Result<LeaseInfo> lease =
          stream.ok() ? ledger_->Grant({r.round(), r.site(), r.station(), *stream, r.frames()},
                                       transport::UnixNanos())
                      : Result<LeaseInfo>(stream.status());
      if (!lease.ok()) {
        failed = lease.status();
        ++stats_.leases_refused;
      } else {
        last_seen_[r.site()] = Clock::now();  // the site is alive, granted or not
        g.lease_id(lease->lease_id);
        g.frames_granted(lease->frames);
        g.expires_ns(lease->expires_ns);
        if (lease->frames == 0) {
          ++stats_.grants_empty;
          g.header().error(lease->why_none);
        } else {
          ++stats_.grants;
          dirty_ = true;
        }
      }
    }
    if (!failed.ok()) {
      (void)h.Fail(CodeFor(failed), failed.message());
      return;
    }
    g.header().code(msg::REPLY_OK);
    (void)h.Send(std::move(g));
  }

  void OnReturn(const msg::LeaseReturn& r) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return;
    const Status s =
        ledger_->Return(r.lease_id(), r.station(), r.frames_used(), transport::UnixNanos());
    if (s.ok()) {
      ++stats_.returns;
      dirty_ = true;
    } else {
      ++stats_.returns_refused;
      std::fprintf(stderr, "[%s] lease return from %s refused: %s\n",
                   options_.coordinator_id.c_str(), r.station().c_str(), s.message().c_str());
    }
  }

  // ----------------------------------------------------------- ingest

  // A failure that is not the segment's (the episode reader would not run,
  // a disk or SQLite error, shutting down) answers UNAVAILABLE: the receiver
  // keeps the file and the sender's next announcement tries again. Only what
  // the segment itself gets wrong rejects it.
  Result<uint32_t> Ingest(const msg::SegmentManifest& m, const std::string& path) {
    Result<uint32_t> out = IngestChecked(m, path);
    const StatusCode code = out.ok() ? StatusCode::kOk : out.status().code();
    const bool later = code == StatusCode::kUnavailable || code == StatusCode::kInternal ||
                       code == StatusCode::kDeadlineExceeded;
    if (later && code != StatusCode::kUnavailable) out = UnavailableError(out.status().message());
    std::lock_guard<std::mutex> lock(mutex_);
    if (!out.ok()) {
      ++(later ? stats_.segments_deferred : stats_.segments_rejected);
      std::fprintf(stderr, "[%s] segment %s %s: %s\n", options_.coordinator_id.c_str(),
                   m.segment_id().c_str(), later ? "deferred (tried again)" : "rejected",
                   out.status().message().c_str());
    }
    return out;
  }

  Result<uint32_t> IngestChecked(const msg::SegmentManifest& m, const std::string& path) {
    HILUMI_ASSIGN_OR_RETURN(const EpisodeStream stream, StreamOf(m.stream()));
    const std::string what = "segment " + m.segment_id();
    dataset::EpisodeHeader header;
    if (options_.check_episodes) {
      dataset::EpisodeInspection inspection = dataset::InspectEpisodeFile(path);
      if (inspection.reader_failed) {
        return UnavailableError(what + ": " + inspection.defects.front());
      }
      if (!inspection.defects.empty()) {
        return InvalidArgumentError(
            what + ": " + inspection.defects.front() +
            (inspection.defects.size() > 1
                 ? " (and " + std::to_string(inspection.defects.size() - 1) + " more defects)"
                 : ""));
      }
      header = *inspection.header;
    } else {
      HILUMI_ASSIGN_OR_RETURN(header, dataset::ReadEpisodeHeader(path));
    }
    const dataset::EpisodeMeta& e = header.meta;
    auto mismatch = [&](const std::string& field, const std::string& file,
                        const std::string& manifest) {
      return InvalidArgumentError(what + ": the file's " + field + " is " + file +
                                  ", its manifest says " + manifest);
    };
    if (e.round != static_cast<int64_t>(m.round())) {
      return mismatch("round", std::to_string(e.round), std::to_string(m.round()));
    }
    if (e.stream != stream) {
      return mismatch("stream", std::string(dataset::EpisodeStreamName(e.stream)),
                      std::string(dataset::EpisodeStreamName(stream)));
    }
    if (e.site != m.site()) return mismatch("site", e.site, m.site());
    if (!m.episode().empty() && e.episode_id != m.episode()) {
      return mismatch("episode id", e.episode_id, m.episode());
    }
    if (e.station != m.station()) return mismatch("station", e.station, m.station());
    if (e.task != m.task()) return mismatch("task", e.task, m.task());
    {
      std::lock_guard<std::mutex> lock(mutex_);
      // An unknown round is the ledger's to refuse, below.
      auto info = ledger_->Round(m.round());
      if (info.ok() && info->plan.task != m.task()) {
        return InvalidArgumentError(what + ": its task is " + m.task() + "; round " +
                                    std::to_string(m.round()) + " collects task " +
                                    info->plan.task);
      }
    }
    if (header.frames != m.frame_count()) {
      return mismatch("frame count", std::to_string(header.frames),
                      std::to_string(m.frame_count()));
    }
    const std::string dir = SiteDir(m.round(), stream, m.site());
    const std::string file = dir + "/" + dataset::EpisodeFileName(e.episode_id);
    // Placing and recording one segment at a time (the checks above run on several
    // threads): otherwise a segment could find the file another one just linked, and keep
    // a record of it after the other one's failed record unlinked it.
    std::lock_guard<std::mutex> placing(place_mutex_);
    // The coordinator's own disk (full, read-only, EIO) is never the segment's fault; only
    // another file already in its place is.
    Result<bool> placed = Place(path, file, m.sha256());
    if (!placed.ok() && placed.status().code() != StatusCode::kAlreadyExists) {
      return UnavailableError(placed.status().message());
    }
    HILUMI_ASSIGN_OR_RETURN(const bool created, std::move(placed));
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return UnavailableError("coordinator stopping");
    SegmentRecord rec;
    rec.segment_id = m.segment_id();
    rec.lease_id = m.lease_id();
    rec.round = m.round();
    rec.site = m.site();
    rec.station = m.station();
    rec.stream = stream;
    rec.frames = m.frame_count();
    rec.sha256 = m.sha256();
    rec.file = fs::relative(file, options_.data_dir).string();
    Result<SegmentOutcome> stored = ledger_->RecordSegment(rec, transport::UnixNanos());
    if (!stored.ok()) {
      if (created) ::unlink(file.c_str());
      // A damaged ledger (DATA_LOSS) is not the segment's fault either; its refusals (round
      // over, lease mismatch, too many frames, reused id) are.
      if (stored.status().code() == StatusCode::kDataLoss) {
        return UnavailableError(stored.status().message());
      }
      return stored.status();
    }
    last_seen_[m.site()] = Clock::now();
    if (stored->already_stored) {
      ++stats_.segments_again;
    } else {
      ++stats_.segments_stored;
      dirty_ = true;
    }
    return stored->frames_counted;
  }

  // ----------------------------------------------------------- rounds

  Status SetPhase(uint32_t round, Phase to, const std::string& cause, const Actor& who) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return UnavailableError("coordinator stopping");
    HILUMI_RETURN_IF_ERROR(ledger_->SetPhase(round, to, cause, who, transport::UnixNanos()));
    dirty_ = true;
    return Status::Ok();
  }

  // Runs on the executor every tick_ms (mutex_ taken inside).
  void Tick() {
    bool publish = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopped_) return;
      const int64_t now = transport::UnixNanos();
      auto expired = ledger_->ExpireLeases(now);
      if (expired.ok() && *expired > 0) {
        stats_.leases_expired += static_cast<uint64_t>(*expired);
        dirty_ = true;
      }
      Status s = AdvanceRounds(now);
      if (!s.ok() && s.message() != last_tick_error_) {
        std::fprintf(stderr, "[%s] %s\n", options_.coordinator_id.c_str(), s.message().c_str());
        last_tick_error_ = s.message();
      }
      tick_error_ = s.ok() ? "" : s.message();
      last_tick_at_ = Clock::now();
      publish = dirty_ ||
                Clock::now() - last_state_ >= std::chrono::milliseconds(options_.state_every_ms);
    }
    if (publish) PublishState();
    ScheduleTick();
  }

  // Scheduled and queued starts, and the automatic phase changes (mutex_ held).
  Status AdvanceRounds(int64_t now) {
    HILUMI_ASSIGN_OR_RETURN(std::vector<RoundInfo> rounds, ledger_->Rounds());
    const RoundInfo* active = nullptr;
    for (const RoundInfo& r : rounds) {
      if (r.phase == Phase::kCollecting || r.phase == Phase::kPaused ||
          r.phase == Phase::kSealing) {
        active = &r;
      }
    }
    // Idle clocks belong to one round: a new active round (or none) starts them afresh.
    const uint32_t active_round = active == nullptr ? 0 : active->round;
    if (active_round != clock_round_) {
      last_seen_.clear();
      clock_round_ = active_round;
    }
    if (active == nullptr) {
      for (size_t i = 0; i < rounds.size(); ++i) {
        const RoundInfo& r = rounds[i];
        if (r.phase != Phase::kPlanned) continue;
        const bool due = r.plan.start_at_ns > 0 && r.plan.start_at_ns <= now;
        // Queued: the latest earlier round that was not aborted is ready
        // (or beyond); aborted rounds are skipped over.
        bool queued = false;
        if (r.plan.start_when_previous_ready) {
          for (size_t j = i; j-- > 0;) {
            if (rounds[j].phase == Phase::kAborted) continue;
            queued = rounds[j].phase == Phase::kReady || rounds[j].phase == Phase::kTraining ||
                     rounds[j].phase == Phase::kDone;
            break;
          }
        }
        if (!due && !queued) continue;
        HILUMI_RETURN_IF_ERROR(
            ledger_->SetPhase(r.round, Phase::kCollecting,
                              due ? "scheduled start" : "the previous round is ready", kSelf, now));
        ++stats_.phase_changes;
        dirty_ = true;
        return Status::Ok();  // the rest on the next tick
      }
      return Status::Ok();
    }
    HILUMI_ASSIGN_OR_RETURN(RoundProgress p, ledger_->Progress(active->round));
    bool spoken_for = true;  // every frame stored or reserved
    for (const auto& s : p.sites) {
      for (const StreamProgress* sp : {&s.advantage, &s.policy}) {
        spoken_for = spoken_for && sp->stored + sp->reserved >= sp->share;
      }
    }
    const bool complete = p.stored_advantage == p.budget && p.stored_policy == p.budget;
    // A site's idle clock runs only while the round collects.
    for (const auto& site : p.sites) {
      auto [it, fresh] = last_seen_.try_emplace(site.site, Clock::now());
      if (active->phase != Phase::kCollecting) it->second = Clock::now();
    }
    if (active->phase == Phase::kCollecting && active->plan.rebalance_after_ms > 0 && !spoken_for) {
      HILUMI_ASSIGN_OR_RETURN(const bool moved, RebalanceIdleSites(*active, p, now));
      if (moved) return Status::Ok();  // phases on the next tick, from the new shares
    }
    if (active->phase == Phase::kCollecting && spoken_for) {
      HILUMI_RETURN_IF_ERROR(ledger_->SetPhase(active->round, Phase::kSealing,
                                               "every frame stored or being uploaded", kSelf, now));
      ++stats_.phase_changes;
      dirty_ = true;
    } else if (active->phase == Phase::kSealing && !spoken_for) {
      HILUMI_RETURN_IF_ERROR(ledger_->SetPhase(active->round, Phase::kCollecting,
                                               "frames were freed (a lease expired or was returned "
                                               "unused)",
                                               kSelf, now));
      ++stats_.phase_changes;
      dirty_ = true;
    } else if (active->phase == Phase::kSealing && complete) {
      HILUMI_RETURN_IF_ERROR(WriteManifests(*active, p));
      HILUMI_RETURN_IF_ERROR(ledger_->SetPhase(active->round, Phase::kReady,
                                               "both streams hold B frames", kSelf, now));
      ++stats_.phase_changes;
      dirty_ = true;
    }
    return Status::Ok();
  }

  // Moves the unused share (not stored, not reserved) of every site that has sent no lease
  // request and no upload for the plan's rebalance_after_ms to the sites that have, split
  // like a budget (equal parts, the remainder to the first by name); each move is recorded in
  // the ledger with its cause. Nothing moves while no site is live. Returns whether anything
  // moved (mutex_ held).
  Result<bool> RebalanceIdleSites(const RoundInfo& r, const RoundProgress& p, int64_t now_ns) {
    const auto now = Clock::now();
    const auto after = std::chrono::milliseconds(r.plan.rebalance_after_ms);
    std::vector<const SiteProgressInfo*> idle;
    std::vector<std::string> live;
    for (const auto& site : p.sites) {
      if (now - last_seen_[site.site] >= after) {
        idle.push_back(&site);
      } else {
        live.push_back(site.site);
      }
    }
    if (idle.empty() || live.empty()) return false;
    bool moved = false;
    for (const SiteProgressInfo* site : idle) {
      const auto quiet_s =
          std::chrono::duration_cast<std::chrono::seconds>(now - last_seen_[site->site]).count();
      for (EpisodeStream stream : {EpisodeStream::kAdvantage, EpisodeStream::kPolicy}) {
        const StreamProgress& sp =
            stream == EpisodeStream::kAdvantage ? site->advantage : site->policy;
        const uint32_t unused = sp.share - std::min(sp.share, sp.stored + sp.reserved);
        if (unused == 0) continue;
        // Equal parts, then no receiving site may be left a single frame to lease (a
        // segment needs 2, so it could never be recorded): such a part goes to another
        // live site that will have frames to lease anyway.
        const auto n = static_cast<uint32_t>(live.size());
        std::vector<uint32_t> parts(live.size());
        std::vector<uint32_t> left(live.size());
        for (size_t i = 0; i < live.size(); ++i) {
          parts[i] = unused / n + (i < unused % n ? 1 : 0);
          for (const auto& other : p.sites) {
            if (other.site != live[i]) continue;
            const StreamProgress& o =
                stream == EpisodeStream::kAdvantage ? other.advantage : other.policy;
            left[i] = o.share - std::min(o.share, o.stored + o.reserved);
          }
        }
        for (size_t i = 0; i < live.size(); ++i) {
          if (parts[i] == 0 || left[i] + parts[i] != 1) continue;
          for (size_t j = 0; j < live.size(); ++j) {
            if (j != i && left[j] + parts[j] >= 1) {
              parts[j] += parts[i];
              parts[i] = 0;
              break;
            }
          }
        }
        for (size_t i = 0; i < live.size(); ++i) {
          const uint32_t frames = parts[i];
          if (frames == 0) continue;
          RebalanceRecord move{r.round,
                               stream,
                               site->site,
                               live[i],
                               frames,
                               "site " + site->site + " sent no lease request or upload for " +
                                   std::to_string(quiet_s) + " s",
                               now_ns};
          HILUMI_RETURN_IF_ERROR(ledger_->Rebalance(move));
          stats_.frames_rebalanced += frames;
          moved = true;
          std::fprintf(stderr, "[%s] round %u %s: %u frames of site %s's share moved to %s (%s)\n",
                       options_.coordinator_id.c_str(), r.round,
                       std::string(dataset::EpisodeStreamName(stream)).c_str(), frames,
                       site->site.c_str(), live[i].c_str(), move.cause.c_str());
        }
      }
    }
    if (moved) dirty_ = true;
    return moved;
  }

  // Moves every file under rounds/<round>/ that the ledger does not list to
  // orphans/rounds/<round>/... (mutex_ held). Such a file is left by a crash after an upload
  // was placed and before the ledger recorded it (its station uploads it again: it is not
  // lost), or by a copy cut short; kept where it is, it would be indexed into the round's
  // dataset. Run at start-up, before any upload, and at sealing, when no upload can count.
  Status MoveOrphans(uint32_t round) {
    for (EpisodeStream s : {EpisodeStream::kAdvantage, EpisodeStream::kPolicy}) {
      HILUMI_ASSIGN_OR_RETURN(const std::vector<SegmentRecord> segments,
                              ledger_->Segments(round, s));
      std::set<std::string> known;
      for (const SegmentRecord& seg : segments) known.insert(seg.file);
      const fs::path root = fs::path(options_.data_dir) / "rounds" / std::to_string(round) /
                            std::string(dataset::EpisodeStreamName(s));
      std::error_code ec;
      if (!fs::is_directory(root, ec)) continue;
      std::vector<fs::path> orphans;
      for (const auto& site : fs::directory_iterator(root, ec)) {
        if (!site.is_directory()) continue;
        for (const auto& f : fs::directory_iterator(site.path(), ec)) {
          if (f.path().filename() == dataset::kManifestFileName) continue;
          if (!known.count(fs::relative(f.path(), options_.data_dir).string())) {
            orphans.push_back(f.path());
          }
        }
      }
      if (ec)
        return UnavailableError("coordinator: cannot list " + root.string() + ": " + ec.message());
      for (const fs::path& f : orphans) {
        const std::string rel = fs::relative(f, options_.data_dir).string();
        fs::path to = fs::path(options_.data_dir) / "orphans" / rel;
        fs::create_directories(to.parent_path(), ec);
        if (fs::exists(to)) to += "." + std::to_string(transport::UnixNanos());
        fs::rename(f, to, ec);
        if (ec) {
          return UnavailableError("coordinator: cannot move " + f.string() + " to " + to.string() +
                                  ": " + ec.message());
        }
        ++stats_.orphans_moved;
        std::fprintf(stderr,
                     "[%s] round %u: %s is not in the ledger (left by a crash before it was "
                     "recorded?); moved to %s\n",
                     options_.coordinator_id.c_str(), round, rel.c_str(),
                     fs::relative(to, options_.data_dir).c_str());
      }
    }
    return Status::Ok();
  }

  // Each site directory's manifest.json and rounds/<r>/round.json (mutex_ held).
  Status WriteManifests(const RoundInfo& r, const RoundProgress& p) {
    HILUMI_RETURN_IF_ERROR(MoveOrphans(r.round));
    nlohmann::json round = {{"schema", "hilumi.round"},
                            {"schema_version", 1},
                            {"round", r.round},
                            {"task", r.plan.task},
                            {"budget_frames", r.plan.budget},
                            {"policy_version", r.plan.policy_version},
                            {"advantage_version", r.plan.advantage_version}};
    for (EpisodeStream s : {EpisodeStream::kAdvantage, EpisodeStream::kPolicy}) {
      nlohmann::json sites = nlohmann::json::object();
      size_t frames = 0;
      for (const auto& site : p.sites) {
        const std::string dir = SiteDir(r.round, s, site.site);
        std::error_code ec;
        fs::create_directories(dir, ec);
        const std::string name = "r" + std::to_string(r.round) + "-" +
                                 std::string(dataset::EpisodeStreamName(s)) + "-" + site.site;
        HILUMI_ASSIGN_OR_RETURN(dataset::Manifest m, dataset::IndexDataset(dir, name));
        frames += m.total_frames;
        sites[site.site] = {{"dir", fs::relative(dir, options_.data_dir).string()},
                            {"frames", m.total_frames},
                            {"episodes", m.episodes.size()}};
      }
      if (frames != r.plan.budget) {
        return InternalError("round " + std::to_string(r.round) + ": the " +
                             std::string(dataset::EpisodeStreamName(s)) + " directories hold " +
                             std::to_string(frames) + " frames, the ledger " +
                             std::to_string(r.plan.budget));
      }
      round[std::string(dataset::EpisodeStreamName(s))] = {{"frames", frames}, {"sites", sites}};
    }
    nlohmann::json unions = nlohmann::json::object();
    for (EpisodeStream s : {EpisodeStream::kAdvantage, EpisodeStream::kPolicy}) {
      HILUMI_ASSIGN_OR_RETURN(nlohmann::json u, WriteUnion(r, s));
      unions[std::string(dataset::EpisodeStreamName(s))] = std::move(u);
    }
    round["union"] = std::move(unions);
    return WriteFileAtomically(
        options_.data_dir + "/rounds/" + std::to_string(r.round) + "/round.json",
        round.dump(2) + "\n");
  }

  // rounds/<r>/union/<stream>/: the cumulative union of that stream over every round of r's
  // task that reached READY (or went on to TRAINING or DONE) up to and including r, as one
  // flat dataset of hard links (copies across file systems) with its own manifest.json,
  // built from the rounds' site manifests (nothing is hashed again). The ledger keeps
  // episode file names unique per task and stream, so the names cannot clash. An earlier
  // round whose files cannot be read or linked (moved away, pruned) is left out and named
  // in "left_out" with the reason, so one lost directory never stops later rounds from
  // sealing; round r's own files must all be there. Only a file or manifest that is gone,
  // damaged or in another's place leaves a round out; any other error (a full disk, EIO,
  // too many open files) fails the seal, which the next tick tries again. Safe to run again
  // after a crash: files
  // already in place are kept, stray ones removed. Returns its entry for round.json
  // (mutex_ held; r's site manifests are written).
  Result<nlohmann::json> WriteUnion(const RoundInfo& r, EpisodeStream s) {
    const std::string stream(dataset::EpisodeStreamName(s));
    HILUMI_ASSIGN_OR_RETURN(const std::vector<RoundInfo> rounds, ledger_->Rounds());
    const fs::path dir =
        fs::path(options_.data_dir) / "rounds" / std::to_string(r.round) / "union" / stream;
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) return UnavailableError("cannot create " + dir.string() + ": " + ec.message());
    dataset::Manifest u;
    u.name = "r" + std::to_string(r.round) + "-" + stream + "-union";
    std::vector<uint32_t> members;
    nlohmann::json left_out = nlohmann::json::array();
    std::set<std::string> names;
    // Round r last, so an earlier round's clash (files from before names were kept unique)
    // leaves out the earlier round, never r.
    std::vector<const RoundInfo*> order;
    for (const RoundInfo& j : rounds) {
      const bool finished =
          j.phase == Phase::kReady || j.phase == Phase::kTraining || j.phase == Phase::kDone;
      if (j.round < r.round && j.plan.task == r.plan.task && finished) order.push_back(&j);
    }
    order.push_back(&r);
    std::vector<std::vector<dataset::ManifestEntry>> taken(order.size());
    std::vector<std::string> why(order.size());
    std::set<std::string> r_names;
    // Round r's names first, for the clash check of the earlier rounds.
    for (const std::string& site : r.plan.sites) {
      auto m = dataset::ReadManifest(SiteDir(r.round, s, site));
      if (!m.ok())
        return InternalError("round " + std::to_string(r.round) + ": " + m.status().message());
      for (const auto& e : m->episodes) r_names.insert(e.file);
    }
    for (size_t k = 0; k < order.size(); ++k) {
      const RoundInfo& j = *order[k];
      for (const std::string& site : j.plan.sites) {
        const std::string from = SiteDir(j.round, s, site);
        auto m = dataset::ReadManifest(from);
        if (!m.ok()) {
          if (!Gone(m.status())) return m.status();  // the coordinator's disk: seal again later
          why[k] = m.status().message();
          break;
        }
        for (dataset::ManifestEntry& e : m->episodes) {
          const bool clash = names.count(e.file) || (j.round != r.round && r_names.count(e.file));
          if (clash) {
            why[k] = e.file + " is also in another round of the union";
            break;
          }
          Result<bool> placed = Place(from + "/" + e.file, (dir / e.file).string(), e.sha256);
          if (!placed.ok()) {
            if (!Gone(placed.status())) return placed.status();
            why[k] = placed.status().message();
            break;
          }
          names.insert(e.file);
          taken[k].push_back(std::move(e));
        }
        if (!why[k].empty()) break;
      }
      if (!why[k].empty() && j.round == r.round) {
        return InternalError("round " + std::to_string(r.round) + ": its " + stream +
                             " union cannot take its own files: " + why[k]);
      }
      if (!why[k].empty()) {
        for (const auto& e : taken[k]) {  // its links go now, before later rounds are placed
          names.erase(e.file);
          fs::remove(dir / e.file, ec);
        }
        taken[k].clear();
        left_out.push_back({{"round", j.round}, {"reason", why[k]}});
        std::fprintf(stderr, "[%s] round %u: round %u is left out of the %s union: %s\n",
                     options_.coordinator_id.c_str(), r.round, j.round, stream.c_str(),
                     why[k].c_str());
        continue;
      }
      members.push_back(j.round);
      for (auto& e : taken[k]) {
        u.total_frames += e.frames;
        u.episodes.push_back(std::move(e));
      }
    }
    std::vector<fs::path> stray;
    for (const auto& f : fs::directory_iterator(dir, ec)) {
      const std::string name = f.path().filename().string();
      if (name != dataset::kManifestFileName && !names.count(name)) stray.push_back(f.path());
    }
    if (ec) return UnavailableError("cannot list " + dir.string() + ": " + ec.message());
    for (const fs::path& f : stray) fs::remove_all(f, ec);
    std::sort(u.episodes.begin(), u.episodes.end(),
              [](const auto& a, const auto& b) { return a.file < b.file; });
    HILUMI_RETURN_IF_ERROR(dataset::WriteManifest(dir.string(), u));
    return nlohmann::json{{"dir", fs::relative(dir, options_.data_dir).string()},
                          {"rounds", members},
                          {"frames", u.total_frames},
                          {"episodes", u.episodes.size()},
                          {"left_out", left_out}};
  }

  void PublishState() {
    msg::RoundState st;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopped_) return;
      dirty_ = false;
      last_state_ = Clock::now();
      auto rounds = ledger_->Rounds();
      if (!rounds.ok() || rounds->empty()) return;
      const RoundInfo* pick = &rounds->back();
      for (const RoundInfo& r : *rounds) {
        if (r.phase == Phase::kCollecting || r.phase == Phase::kPaused ||
            r.phase == Phase::kSealing) {
          pick = &r;
        }
      }
      auto p = ledger_->Progress(pick->round);
      if (!p.ok()) return;
      st.round(pick->round);
      st.phase(ToMsg(pick->phase));
      st.task(pick->plan.task);
      st.budget_frames(pick->plan.budget);
      st.done_advantage(p->stored_advantage);
      st.done_policy(p->stored_policy);
      for (const auto& s : p->sites) {
        msg::SiteProgress sp;
        sp.site(s.site);
        sp.budget_advantage(s.advantage.share);
        sp.budget_policy(s.policy.share);
        sp.leased_advantage(s.advantage.reserved);
        sp.leased_policy(s.policy.reserved);
        sp.done_advantage(s.advantage.stored);
        sp.done_policy(s.policy.stored);
        st.sites().push_back(sp);
      }
      st.policy_version(pick->plan.policy_version);
      st.advantage_version(pick->plan.advantage_version);
      st.tau_p(pick->plan.tau_p);
      st.tau_a(pick->plan.tau_a);
      st.coordinator_id(options_.coordinator_id);
      st.epoch(ledger_->epoch());
      st.stamp_ns(transport::UnixNanos());
    }
    const Status s = state_pub_->Publish(st);
    if (!s.ok()) {
      std::fprintf(stderr, "[%s] round state: %s\n", options_.coordinator_id.c_str(),
                   s.ToString().c_str());
    }
  }

  void ScheduleTick() {
    std::weak_ptr<Impl> weak = weak_from_this();
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return;
    tick_timer_ = participant_.executor().ScheduleAt(
        Clock::now() + std::chrono::milliseconds(options_.tick_ms), [weak] {
          if (auto self = weak.lock()) self->Tick();
        });
  }

  std::string SiteDir(uint32_t round, EpisodeStream s, const std::string& site) const {
    return options_.data_dir + "/rounds/" + std::to_string(round) + "/" +
           std::string(dataset::EpisodeStreamName(s)) + "/" + site;
  }

  transport::Participant& participant_;
  CoordinatorOptions options_;
  std::mutex place_mutex_;               // ingest: place + record, one segment at a time
  mutable std::mutex mutex_;             // guards ledger_, stats_ and the tick state
  std::optional<FileLock> ledger_lock_;  // held from Start() until destruction
  // When each site last sent a valid lease request or an upload (steady clock).
  std::map<std::string, Clock::time_point> last_seen_;
  uint32_t clock_round_ = 0;  // the round last_seen_ is about
  std::unique_ptr<Ledger> ledger_;
  CoordinatorStats stats_;
  bool dirty_ = true;  // the round state changed since it was last published
  bool stopped_ = false;
  Clock::time_point last_state_{};
  std::string last_tick_error_;  // the last one printed (each is printed once)
  std::string tick_error_;       // the last tick's, "" if it went well
  Clock::time_point last_tick_at_{};
  metrics::MetricsRegistry metrics_;
  std::unique_ptr<metrics::HttpEndpoint> http_;
  transport::Executor::TimerId tick_timer_ = 0;
  std::unique_ptr<transport::Publisher<msg::RoundState>> state_pub_;
  std::unique_ptr<transport::Replier<msg::LeaseRequest, msg::LeaseGrant>> leases_;
  std::unique_ptr<transport::Subscriber<msg::LeaseReturn>> returns_;
  std::unique_ptr<transport::SegmentReceiver> receiver_;
  std::unique_ptr<transport::Replier<msg::AdminCommand, msg::AdminReply>> admin_;
  FleetView fleet_;  // thread-safe on its own; not guarded by mutex_
  std::shared_ptr<inference::ServerDirectory> servers_;
  std::unique_ptr<transport::Subscriber<msg::StationStatus>> station_status_;
  std::unique_ptr<transport::Subscriber<msg::OperatorEvent>> operator_events_;

  friend class Coordinator;
};

namespace {

nlohmann::json StreamJson(const StreamProgress& s) {
  return {{"share", s.share},
          {"stored", s.stored},
          {"reserved", s.reserved},
          {"open_leases", s.open_leases}};
}

nlohmann::json RoundJson(const RoundInfo& r, const RoundProgress* p) {
  nlohmann::json j = {{"round", r.round},
                      {"task", r.plan.task},
                      {"phase", PhaseName(r.phase)},
                      {"budget_frames", r.plan.budget},
                      {"sites", r.plan.sites},
                      {"order", StreamOrderName(r.plan.order)},
                      {"tau_p", r.plan.tau_p},
                      {"tau_a", r.plan.tau_a},
                      {"policy_version", r.plan.policy_version},
                      {"advantage_version", r.plan.advantage_version},
                      {"lease_frames", r.plan.lease_frames},
                      {"lease_ttl_ms", r.plan.lease_ttl_ms},
                      {"rebalance_after_ms", r.plan.rebalance_after_ms},
                      {"start_at_ns", r.plan.start_at_ns},
                      {"after_previous", r.plan.start_when_previous_ready}};
  if (p != nullptr) {
    j["stored_advantage"] = p->stored_advantage;
    j["stored_policy"] = p->stored_policy;
    nlohmann::json sites = nlohmann::json::array();
    for (const auto& s : p->sites) {
      sites.push_back({{"site", s.site},
                       {"advantage", StreamJson(s.advantage)},
                       {"policy", StreamJson(s.policy)}});
    }
    j["progress"] = sites;
  }
  return j;
}

const char* StationStateName(msg::StationState s) {
  switch (s) {
    case msg::STATION_IDLE:
      return "idle";
    case msg::STATION_OBSERVING:
      return "observing";
    case msg::STATION_RECORDING:
      return "recording";
    case msg::STATION_UPLOADING:
      return "uploading";
    case msg::STATION_FAULT:
      return "fault";
  }
  return "unknown";
}

const char* ServerStateName(msg::ServerState s) {
  switch (s) {
    case msg::SERVER_LOADING:
      return "loading";
    case msg::SERVER_SERVING:
      return "serving";
    case msg::SERVER_DRAINING:
      return "draining";
  }
  return "unknown";
}

const char* StreamMsgName(msg::Stream s) {
  switch (s) {
    case msg::STREAM_BASE:
      return "base";
    case msg::STREAM_ADVANTAGE:
      return "advantage";
    case msg::STREAM_POLICY:
      return "policy";
  }
  return "unknown";
}

const char* TriggerKindName(msg::TriggerKind k) {
  switch (k) {
    case msg::TRIGGER_NONE:
      return "none";
    case msg::TRIGGER_POLICY:
      return "policy";
    case msg::TRIGGER_ADVANTAGE:
      return "advantage";
    case msg::TRIGGER_MANUAL:
      return "manual";
  }
  return "unknown";
}

// JSON has no NaN: null stands for "none yet".
nlohmann::json Number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

// `text` fit for one log line: at most 64 characters, control characters as '?' (a verb from
// HTTP must not write lines of its own into the log).
std::string Printable(const std::string& text) {
  std::string out = text.substr(0, 64);
  for (char& c : out) {
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = '?';
  }
  return text.size() > 64 ? out + "..." : out;
}

// A typed read of one optional argument; a wrong type is INVALID_ARGUMENT naming it.
template <typename T>
Status Arg(const nlohmann::json& args, const char* key, T* out) {
  if (!args.contains(key)) return Status::Ok();
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    // nlohmann converts -5 or 1.7 to an unsigned without a word: check first.
    const nlohmann::json& v = args.at(key);
    bool fits = v.is_number_integer();
    if (fits && v.is_number_unsigned()) {
      fits = v.get<uint64_t>() <= uint64_t(std::numeric_limits<T>::max());
    } else if (fits) {
      fits = v.get<int64_t>() >= int64_t(std::numeric_limits<T>::min()) &&
             v.get<int64_t>() <= int64_t(std::numeric_limits<T>::max());
    }
    if (!fits) {
      return InvalidArgumentError(std::string("argument '") + key + "' must be a whole number in " +
                                  std::to_string(std::numeric_limits<T>::min()) + ".." +
                                  std::to_string(std::numeric_limits<T>::max()) + ", got " +
                                  v.dump());
    }
  }
  try {
    *out = args.at(key).get<T>();
  } catch (const nlohmann::json::exception&) {
    return InvalidArgumentError(std::string("argument '") + key + "' has the wrong type (" +
                                args.at(key).type_name() + ")");
  }
  return Status::Ok();
}

Result<uint32_t> RoundArg(const nlohmann::json& args) {
  if (!args.contains("round")) return InvalidArgumentError("argument 'round' is required");
  uint32_t round = 0;
  HILUMI_RETURN_IF_ERROR(Arg(args, "round", &round));
  return round;
}

}  // namespace

Result<std::string> Coordinator::Impl::Admin(const std::string& verb, const std::string& args_json,
                                             const std::string& client_id) {
  HILUMI_ASSIGN_OR_RETURN(nlohmann::json args, ParseJson(args_json, "admin arguments"));
  if (!args.is_object()) return InvalidArgumentError("admin arguments must be a JSON object");
  std::string token;
  HILUMI_RETURN_IF_ERROR(Arg(args, "token", &token));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (options_.admin_token.empty() || token != options_.admin_token) {
      ++stats_.admin_refused;
      std::fprintf(stderr, "[%s] admin command '%s' from '%s' refused: wrong or missing token\n",
                   options_.coordinator_id.c_str(), Printable(verb).c_str(),
                   Printable(client_id).c_str());
      return InvalidArgumentError(
          "admin command refused: wrong or missing admin token (not an enrolled admin)");
    }
    ++stats_.admin_commands;
  }
  const Actor who{"admin:" + client_id};
  std::string cause;
  HILUMI_RETURN_IF_ERROR(Arg(args, "cause", &cause));
  if (verb == "round.plan") {
    RoundPlan p;
    std::string order = "sequential";
    HILUMI_RETURN_IF_ERROR(Arg(args, "task", &p.task));
    HILUMI_RETURN_IF_ERROR(Arg(args, "budget", &p.budget));
    HILUMI_RETURN_IF_ERROR(Arg(args, "sites", &p.sites));
    HILUMI_RETURN_IF_ERROR(Arg(args, "order", &order));
    HILUMI_RETURN_IF_ERROR(Arg(args, "tau_p", &p.tau_p));
    HILUMI_RETURN_IF_ERROR(Arg(args, "tau_a", &p.tau_a));
    HILUMI_RETURN_IF_ERROR(Arg(args, "policy_version", &p.policy_version));
    HILUMI_RETURN_IF_ERROR(Arg(args, "advantage_version", &p.advantage_version));
    HILUMI_RETURN_IF_ERROR(Arg(args, "lease_frames", &p.lease_frames));
    HILUMI_RETURN_IF_ERROR(Arg(args, "lease_ttl_ms", &p.lease_ttl_ms));
    HILUMI_RETURN_IF_ERROR(Arg(args, "start_at_ns", &p.start_at_ns));
    HILUMI_RETURN_IF_ERROR(Arg(args, "after_previous", &p.start_when_previous_ready));
    HILUMI_RETURN_IF_ERROR(Arg(args, "rebalance_after_ms", &p.rebalance_after_ms));
    HILUMI_ASSIGN_OR_RETURN(p.order, ParseStreamOrder(order));
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return UnavailableError("coordinator stopping");
    HILUMI_ASSIGN_OR_RETURN(const uint32_t round, ledger_->Plan(p, who, transport::UnixNanos()));
    dirty_ = true;
    return nlohmann::json{{"round", round}, {"phase", "planned"}}.dump();
  }
  // round.training / round.done / round.ready are the trainer bridge's: it takes a ready
  // round for training, reports it done once the new models are registered, or hands it back
  // to ready when training failed (with the cause).
  if (verb == "round.start" || verb == "round.pause" || verb == "round.resume" ||
      verb == "round.abort" || verb == "round.training" || verb == "round.done" ||
      verb == "round.ready") {
    HILUMI_ASSIGN_OR_RETURN(const uint32_t round, RoundArg(args));
    const Phase to = verb == "round.pause"      ? Phase::kPaused
                     : verb == "round.abort"    ? Phase::kAborted
                     : verb == "round.training" ? Phase::kTraining
                     : verb == "round.done"     ? Phase::kDone
                     : verb == "round.ready"    ? Phase::kReady
                                                : Phase::kCollecting;
    if ((verb == "round.abort" || verb == "round.ready") && cause.empty()) {
      return InvalidArgumentError(verb + " needs a cause");
    }
    if (verb == "round.ready") {
      // Only a failed training goes back to ready this way: the coordinator itself makes a
      // sealing round ready, after writing its manifests and unions.
      std::lock_guard<std::mutex> lock(mutex_);
      HILUMI_ASSIGN_OR_RETURN(RoundInfo info, ledger_->Round(round));
      if (info.phase != Phase::kTraining && info.phase != Phase::kReady) {
        return FailedPreconditionError("round " + std::to_string(round) + " is " +
                                       std::string(PhaseName(info.phase)) +
                                       "; round.ready only hands a training round back");
      }
    }
    const std::string why = !cause.empty() ? cause : verb.substr(6) + " by " + who.name;
    HILUMI_RETURN_IF_ERROR(SetPhase(round, to, why, who));
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopped_) return UnavailableError("coordinator stopping");
    HILUMI_ASSIGN_OR_RETURN(RoundInfo info, ledger_->Round(round));
    return nlohmann::json{{"round", round}, {"phase", PhaseName(info.phase)}}.dump();
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (stopped_) return UnavailableError("coordinator stopping");
  if (verb == "round.status") {
    HILUMI_ASSIGN_OR_RETURN(const uint32_t round, RoundArg(args));
    HILUMI_ASSIGN_OR_RETURN(RoundInfo info, ledger_->Round(round));
    HILUMI_ASSIGN_OR_RETURN(RoundProgress p, ledger_->Progress(round));
    nlohmann::json j = RoundJson(info, &p);
    HILUMI_ASSIGN_OR_RETURN(auto transitions, ledger_->Transitions(round));
    nlohmann::json t = nlohmann::json::array();
    for (const auto& x : transitions) {
      t.push_back({{"from", PhaseName(x.from)},
                   {"to", PhaseName(x.to)},
                   {"cause", x.cause},
                   {"actor", x.actor},
                   {"stamp_ns", x.stamp_ns},
                   {"epoch", x.epoch}});
    }
    j["transitions"] = t;
    HILUMI_ASSIGN_OR_RETURN(auto moves, ledger_->Rebalances(round));
    nlohmann::json mv = nlohmann::json::array();
    for (const auto& m : moves) {
      mv.push_back({{"stream", dataset::EpisodeStreamName(m.stream)},
                    {"from", m.from_site},
                    {"to", m.to_site},
                    {"frames", m.frames},
                    {"cause", m.cause},
                    {"stamp_ns", m.stamp_ns}});
    }
    j["rebalances"] = mv;
    j["epoch"] = ledger_->epoch();
    // What the stations say, next to what the ledger counts.
    const auto now = Clock::now();
    for (auto& site : j["progress"]) {
      nlohmann::json live = nlohmann::json::object();
      for (msg::Stream stream : {msg::STREAM_ADVANTAGE, msg::STREAM_POLICY}) {
        const FleetView::SiteLive l = fleet_.Site(site["site"], round, stream, now);
        live[StreamMsgName(stream)] = {{"recorded", l.recorded},
                                       {"collecting_ms", l.collecting_ms},
                                       {"ms_per_frame", Number(l.ms_per_frame)},
                                       {"triggers_per_min", l.triggers_per_min},
                                       {"stations_online", l.online}};
      }
      site["live"] = std::move(live);
    }
    return j.dump();
  }
  if (verb == "server.list") {
    nlohmann::json list = nlohmann::json::array();
    for (const inference::ServerView& v : servers_->Servers()) {
      const msg::ServerStatus& st = v.status;
      list.push_back({{"server", st.server_id()},
                      {"host", st.host()},
                      {"backend", st.backend()},
                      {"state", ServerStateName(st.state())},
                      {"alive", v.alive},
                      {"silent_ms", v.silent_ms},
                      {"policy_versions", st.policy_versions()},
                      {"advantage_versions", st.advantage_versions()},
                      {"queue_depth", st.queue_depth()},
                      {"capacity", st.capacity()},
                      {"max_batch", st.max_batch()},
                      {"mean_latency_ms", Number(st.mean_latency_ms())},
                      {"metrics_url", st.metrics_url()}});
    }
    return nlohmann::json{{"servers", list}}.dump();
  }
  if (verb == "trigger.list") {
    nlohmann::json list = nlohmann::json::array();
    for (const FleetView::Trigger& t : fleet_.RecentTriggers()) {
      const msg::OperatorEvent& e = t.event;
      list.push_back({{"site", e.id().site()},
                      {"station", e.id().station()},
                      {"episode", e.id().episode()},
                      {"frame", e.id().frame()},
                      {"kind", TriggerKindName(e.trigger().kind())},
                      {"score", Number(e.trigger().score())},
                      {"threshold", Number(e.trigger().threshold())},
                      {"message", e.message()},
                      {"heard_ns", t.heard_ns}});
    }
    return nlohmann::json{{"triggers", list}}.dump();
  }
  if (verb == "round.list") {
    HILUMI_ASSIGN_OR_RETURN(auto rounds, ledger_->Rounds());
    nlohmann::json list = nlohmann::json::array();
    for (const auto& r : rounds) {
      HILUMI_ASSIGN_OR_RETURN(RoundProgress p, ledger_->Progress(r.round));
      list.push_back(RoundJson(r, &p));
    }
    return nlohmann::json{{"rounds", list}}.dump();
  }
  if (verb == "site.list") {
    HILUMI_ASSIGN_OR_RETURN(auto sites, ledger_->Sites());
    nlohmann::json list = nlohmann::json::array();
    for (const auto& s : sites) {
      nlohmann::json j = {{"site", s.name}, {"utc_offset_min", s.utc_offset_min}};
      if (s.window_start_min) {
        j["window_start_min"] = *s.window_start_min;
        j["window_end_min"] = *s.window_end_min;
      }
      list.push_back(j);
    }
    return nlohmann::json{{"sites", list}}.dump();
  }
  if (verb == "station.list") {
    HILUMI_ASSIGN_OR_RETURN(auto stations, ledger_->Stations());
    nlohmann::json list = nlohmann::json::array();
    // Enrolled stations with what they last said (a station's status key is
    // "<site>/<station>"; enrolled ids are that key), then stations heard but not enrolled.
    std::map<std::string, FleetView::StationSeen> heard = fleet_.Stations();
    const auto now = Clock::now();
    auto entry = [&](const std::string& station, const std::string& site, bool enrolled) {
      nlohmann::json j = {{"station", station}, {"site", site}, {"enrolled", enrolled}};
      auto it = heard.find(station);
      if (it == heard.end()) {
        j["online"] = false;
        j["state"] = nullptr;
        return j;
      }
      const msg::StationStatus& st = it->second.status;
      j["online"] = fleet_.Online(it->second, now);
      j["state"] = StationStateName(st.state());
      j["detail"] = st.detail();
      j["operator"] = st.operator_id();
      j["round"] = st.round();
      j["stream"] = StreamMsgName(st.stream());
      j["frames_recorded"] = st.frames_recorded();
      j["frames_spooled"] = st.frames_spooled();
      j["frames_acked"] = st.frames_acked();
      j["last_energy_score"] = Number(st.last_energy_score());
      j["last_advantage"] = Number(st.last_advantage());
      j["silent_ms"] = std::chrono::duration<double, std::milli>(now - it->second.heard).count();
      heard.erase(it);
      return j;
    };
    for (const auto& [station, site] : stations) list.push_back(entry(station, site, true));
    std::vector<std::pair<std::string, std::string>> strangers;
    for (const auto& [key, seen] : heard) strangers.emplace_back(key, seen.status.site());
    for (const auto& [key, site] : strangers) list.push_back(entry(key, site, false));
    return nlohmann::json{{"stations", list}}.dump();
  }
  return InvalidArgumentError("unknown admin verb '" + verb +
                              "' (round.plan, round.start, round.pause, round.resume, "
                              "round.abort, round.status, round.list, site.list, station.list, "
                              "server.list, trigger.list)");
}

Coordinator::Coordinator(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
Coordinator::~Coordinator() { impl_->Shutdown(); }

Result<std::unique_ptr<Coordinator>> Coordinator::Create(transport::Participant& participant,
                                                         CoordinatorOptions options) {
  auto impl = std::make_shared<Impl>(participant, std::move(options));
  HILUMI_RETURN_IF_ERROR(impl->Start());
  return std::unique_ptr<Coordinator>(new Coordinator(std::move(impl)));
}

Status Coordinator::AddSite(const SiteSpec& site) {
  std::lock_guard<std::mutex> lock(impl_->mutex_);
  return impl_->ledger_->AddSite(site, transport::UnixNanos());
}

Status Coordinator::EnrollStation(const std::string& station, const std::string& site) {
  std::lock_guard<std::mutex> lock(impl_->mutex_);
  return impl_->ledger_->EnrollStation(station, site, transport::UnixNanos());
}

Result<uint32_t> Coordinator::Plan(const RoundPlan& plan, const Actor& who) {
  std::lock_guard<std::mutex> lock(impl_->mutex_);
  impl_->dirty_ = true;
  return impl_->ledger_->Plan(plan, who, transport::UnixNanos());
}

Status Coordinator::Start(uint32_t round, const Actor& who) {
  return impl_->SetPhase(round, Phase::kCollecting, "started by " + who.name, who);
}

Status Coordinator::Pause(uint32_t round, const Actor& who, const std::string& cause) {
  return impl_->SetPhase(round, Phase::kPaused, cause, who);
}

Status Coordinator::Resume(uint32_t round, const Actor& who) {
  return impl_->SetPhase(round, Phase::kCollecting, "resumed by " + who.name, who);
}

Status Coordinator::Abort(uint32_t round, const Actor& who, const std::string& cause) {
  return impl_->SetPhase(round, Phase::kAborted, cause, who);
}

Result<RoundProgress> Coordinator::Progress(uint32_t round) const {
  std::lock_guard<std::mutex> lock(impl_->mutex_);
  return impl_->ledger_->Progress(round);
}

Result<RoundInfo> Coordinator::Round(uint32_t round) const {
  std::lock_guard<std::mutex> lock(impl_->mutex_);
  return impl_->ledger_->Round(round);
}

Result<std::string> Coordinator::Admin(const std::string& verb, const std::string& args_json,
                                       const std::string& client_id) {
  return impl_->Admin(verb, args_json, client_id);
}

std::string Coordinator::http_url() const { return impl_->http_ ? impl_->http_->url() : ""; }

uint64_t Coordinator::epoch() const {
  std::lock_guard<std::mutex> lock(impl_->mutex_);
  return impl_->ledger_->epoch();
}

CoordinatorStats Coordinator::stats() const {
  std::lock_guard<std::mutex> lock(impl_->mutex_);
  return impl_->stats_;
}

std::string Coordinator::SiteDir(uint32_t round, EpisodeStream stream,
                                 const std::string& site) const {
  return impl_->SiteDir(round, stream, site);
}

}  // namespace hilumi::coordinator
