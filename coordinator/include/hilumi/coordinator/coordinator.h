// The coordinator service: the ledger (ledger.h) behind DDS.
//
// Endpoints (topics in idl/hilumi/coordination.idl and docs/topics.md):
//  - hilumi/lease_request -> hilumi/lease_grant: a Replier with server id
//    `coordinator_id`; a grant carries the lease, its expiry (Unix ns) and
//    the epoch; a refusal carries the reason (REPLY_INVALID_ARGUMENT for an
//    unknown round, an unenrolled station, a station asking for another
//    site; REPLY_UNAVAILABLE for a round that is not collecting). A grant of
//    0 frames with an empty lease id means the site's share is used up.
//  - hilumi/lease_return: stations give back what they did not record.
//  - segment upload (transport/segment_transfer.h) addressed to
//    `coordinator_id`: each complete file is checked (its episode's own
//    checks, and its attributes against the manifest: round, stream, site,
//    station, frame count), hard-linked to
//    <data_dir>/rounds/<r>/<stream>/<site>/episode_<id>.hdf5 and counted in
//    the ledger; the ack says stored (or stored before) or why not.
//  - hilumi/round_state: the current round (collecting, paused or sealing,
//    else the latest), on every change and at least every state_every_ms.
//  - hilumi/admin_command -> hilumi/admin_reply: the admin verbs (round.plan,
//    round.start, round.pause, round.resume, round.abort, round.status,
//    round.list, site.list, station.list, server.list, trigger.list) with JSON
//    arguments and results (docs/coordinator.md).
//  - hilumi/server_status, hilumi/station_status, hilumi/operator_event:
//    heard and kept (bounded, in memory) for station.list, server.list,
//    trigger.list, round.status's live columns and the dashboard. Every command must carry the
//    admin token in its arguments ("token"); a wrong or missing one is refused and counted.
//
// A tick every tick_ms expires leases, starts scheduled and queued rounds,
// and moves a round on: COLLECTING -> SEALING once every frame of both
// streams is stored or reserved, SEALING -> COLLECTING if an expiry frees
// frames again, SEALING -> READY once both streams hold exactly B, after
// writing each site directory's manifest.json and rounds/<r>/round.json.
//
// Crash safety: the ledger commits each change; a segment file is linked
// into place before it is recorded, and the receiver hands a segment again
// after a restart until its record is durable (segment_transfer.h), which
// the ledger answers idempotently. Threading: every method is thread-safe.
#ifndef HILUMI_COORDINATOR_COORDINATOR_H_
#define HILUMI_COORDINATOR_COORDINATOR_H_

#include <cstdint>
#include <memory>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/coordinator/ledger.h"
#include "hilumi/transport/participant.h"

namespace hilumi::coordinator {

struct CoordinatorOptions {
  std::string coordinator_id = "coordinator";  // stations address leases and segments to it
  std::string ledger_path;                     // SQLite file (created if missing)
  std::string data_dir;                        // rounds/ and the receiver's incoming/
  uint32_t tick_ms = 200;                      // expiry, schedules and phase changes
  uint32_t state_every_ms = 1000;              // RoundState at least this often
  uint64_t max_segment_bytes = uint64_t{1} << 30;
  bool check_episodes = true;  // run each segment's episode checks (decodes every image)
  // Threads that check and store complete segments while the receiver goes on receiving
  // (0: on the receiver's own thread, which then receives nothing meanwhile).
  uint32_t check_threads = 2;
  std::string admin_token;  // required by every admin command; "" = admin commands refused
  // GET /metrics (Prometheus text) and /healthz on this address and port; port 0 picks a
  // free one (http_url() says which), -1 serves no HTTP.
  std::string http_address = "127.0.0.1";
  int http_port = -1;
};

struct CoordinatorStats {
  uint64_t grants = 0;          // leases with frames
  uint64_t grants_empty = 0;    // answered 0 frames (share used up, stream not open)
  uint64_t leases_refused = 0;  // bad lease requests
  uint64_t returns = 0;
  uint64_t returns_refused = 0;
  uint64_t leases_expired = 0;
  uint64_t segments_stored = 0;
  uint64_t segments_again = 0;  // stored before: acknowledged again, not counted
  uint64_t segments_rejected = 0;
  uint64_t segments_deferred = 0;  // not now (checker or disk or ledger failed): tried again
  uint64_t frames_rebalanced = 0;  // moved from idle sites' shares to live ones
  uint64_t orphans_moved = 0;      // files in a round directory the ledger did not list
  uint64_t phase_changes = 0;      // made by the coordinator itself
  uint64_t admin_commands = 0;     // accepted (whatever their outcome)
  uint64_t admin_refused = 0;      // wrong or missing token
};

class Coordinator {
 public:
  static Result<std::unique_ptr<Coordinator>> Create(transport::Participant& participant,
                                                     CoordinatorOptions options);
  ~Coordinator();
  Coordinator(const Coordinator&) = delete;
  Coordinator& operator=(const Coordinator&) = delete;

  // What the admin tools do (ledger.h has the rules).
  Status AddSite(const SiteSpec& site);
  Status EnrollStation(const std::string& station, const std::string& site);
  Result<uint32_t> Plan(const RoundPlan& plan, const Actor& who);
  Status Start(uint32_t round, const Actor& who);
  Status Pause(uint32_t round, const Actor& who, const std::string& cause);
  Status Resume(uint32_t round, const Actor& who);
  Status Abort(uint32_t round, const Actor& who, const std::string& cause);
  Result<RoundProgress> Progress(uint32_t round) const;
  Result<RoundInfo> Round(uint32_t round) const;
  // Runs one admin verb as the DDS endpoint does, token check included:
  // the JSON result, or the error.
  Result<std::string> Admin(const std::string& verb, const std::string& args_json,
                            const std::string& client_id);

  uint64_t epoch() const;
  // "http://127.0.0.1:PORT", or "" without HTTP.
  std::string http_url() const;
  CoordinatorStats stats() const;
  // <data_dir>/rounds/<round>/<stream>/<site>
  std::string SiteDir(uint32_t round, EpisodeStream stream, const std::string& site) const;

  class Impl;

 private:
  explicit Coordinator(std::shared_ptr<Impl> impl);
  std::shared_ptr<Impl> impl_;
};

}  // namespace hilumi::coordinator

#endif  // HILUMI_COORDINATOR_COORDINATOR_H_
