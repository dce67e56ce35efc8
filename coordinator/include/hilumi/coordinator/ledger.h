// The coordinator's ledger: every fact the coordinator must not lose, in one
// SQLite database (WAL), and the rules that keep per-round frame budgets
// exact.
//
// What it holds: sites and enrolled stations; rounds with their plan, phase
// and every phase change (time, cause, who asked); each round's share of the
// budget per site and stream; frame leases; stored segments; rebalancing
// moves. Everything a call changes is one transaction, so a process killed at
// any moment leaves the ledger as it was before or after that call, and a
// restarted coordinator continues from it.
//
// Budget rules (docs/coordinator.md):
//  - A round collects exactly B frames per stream (advantage, policy). At
//    start each stream's B is split over the round's sites: B / n each, and
//    the first B mod n sites in name order get one more.
//  - A site's share is spent by stored segments and reserved by leases: an
//    open lease reserves what it has not stored yet; a returned lease keeps
//    reserving the frames its station declared recorded until they are
//    stored or the lease's time runs out; an expired lease reserves nothing.
//    A grant never exceeds share - stored - reserved, nor the round's
//    lease size.
//  - A segment counts against its lease (never beyond what the lease still
//    covers). A late segment of an expired lease counts only while its site
//    has room; otherwise it is refused, so no stream ever passes B.
//  - Segments are idempotent by id: the same id and SHA-256 again is
//    answered as stored (nothing counted twice); the same id with another
//    SHA-256 is refused.
//
// Epoch: Open() raises the ledger's epoch by one and every grant, ack and
// phase change carries it (idl/hilumi/coordination.idl).
//
// Threading: not thread-safe; the coordinator calls it from one executor.
#ifndef HILUMI_COORDINATOR_LEDGER_H_
#define HILUMI_COORDINATOR_LEDGER_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::coordinator {

using dataset::EpisodeStream;  // kAdvantage and kPolicy here

// Ledger schema version this build writes; older ledgers are migrated on
// Open(), newer ones refused.
inline constexpr int kLedgerSchemaVersion = 1;

enum class Phase { kPlanned, kCollecting, kPaused, kSealing, kReady, kTraining, kDone, kAborted };
std::string_view PhaseName(Phase phase);  // "planned", "collecting", ...
Result<Phase> ParsePhase(std::string_view name);
// Whether the state machine allows from -> to (docs/coordinator.md).
bool TransitionAllowed(Phase from, Phase to);

// How a round's two streams are collected.
enum class StreamOrder {
  kSequential,  // D^A_r first; policy leases only once D^A_r is stored in full (the paper)
  kParallel,    // both streams at once
};
std::string_view StreamOrderName(StreamOrder order);  // "sequential" | "parallel"
Result<StreamOrder> ParseStreamOrder(std::string_view name);

// Who asked for a change, for the ledger's record ("admin:alice",
// "scheduler", "coordinator").
struct Actor {
  std::string name;
};

struct SiteSpec {
  std::string name;        // [A-Za-z0-9._-], 1..64
  int utc_offset_min = 0;  // the site's local time = UTC + this
  // Collection window in local minutes of the day [start, end); none = always.
  // end < start wraps past midnight.
  std::optional<int> window_start_min;
  std::optional<int> window_end_min;
};

struct RoundPlan {
  std::string task;
  uint32_t budget = 0;             // B: frames per stream, >= 2 per site
  std::vector<std::string> sites;  // known sites, no repeats
  StreamOrder order = StreamOrder::kSequential;
  double tau_p = 0.0;
  double tau_a = 0.0;
  std::string policy_version;              // theta_{r-1} collected with
  std::string advantage_version;           // psi_{r-1}
  uint32_t lease_frames = 300;             // frames per lease at most
  int64_t lease_ttl_ms = 120000;           // an unrenewed lease expires after this
  int64_t start_at_ns = 0;                 // Unix ns to start at; 0 = not scheduled
  bool start_when_previous_ready = false;  // queued: starts once the round before is ready
  int64_t rebalance_after_ms = 0;          // move an idle site's unused share after this; 0 = never
};

struct RoundInfo {
  uint32_t round = 0;
  RoundPlan plan;
  Phase phase = Phase::kPlanned;
  int64_t created_ns = 0;
  int64_t started_ns = 0;  // 0 until it first collects
};

struct TransitionRecord {
  uint32_t round = 0;
  Phase from = Phase::kPlanned;
  Phase to = Phase::kPlanned;
  std::string cause;
  std::string actor;
  int64_t stamp_ns = 0;
  uint64_t epoch = 0;
};

struct StreamProgress {
  uint32_t share = 0;     // frames allotted
  uint32_t stored = 0;    // frames in stored segments
  uint32_t reserved = 0;  // frames held by leases, not stored yet
  uint32_t open_leases = 0;
};

struct SiteProgressInfo {
  std::string site;
  StreamProgress advantage;
  StreamProgress policy;
};

struct RoundProgress {
  uint32_t round = 0;
  Phase phase = Phase::kPlanned;
  uint32_t budget = 0;
  uint32_t stored_advantage = 0;
  uint32_t stored_policy = 0;
  std::vector<SiteProgressInfo> sites;  // by name
};

struct LeaseAsk {
  uint32_t round = 0;
  std::string site;
  std::string station;
  EpisodeStream stream = EpisodeStream::kAdvantage;
  uint32_t frames = 0;
};

struct LeaseInfo {
  std::string lease_id;  // "" when nothing was granted
  uint32_t round = 0;
  std::string site;
  std::string station;
  EpisodeStream stream = EpisodeStream::kAdvantage;
  uint32_t frames = 0;    // granted
  uint32_t stored = 0;    // frames of its segments stored so far
  uint32_t declared = 0;  // frames the station said it recorded, when it returned the lease
  std::string state;      // "open" | "returned" | "expired"
  int64_t expires_ns = 0;
  uint64_t epoch = 0;
  std::string why_none;  // when nothing was granted: the reason
};

struct SegmentRecord {
  std::string segment_id;
  std::string lease_id;
  uint32_t round = 0;
  std::string site;
  std::string station;
  EpisodeStream stream = EpisodeStream::kAdvantage;
  uint32_t frames = 0;
  std::string sha256;
  std::string file;  // where the coordinator keeps it, relative to its data directory
};

struct SegmentOutcome {
  bool already_stored = false;  // the same id and checksum were stored before
  uint32_t frames_counted = 0;
  uint64_t epoch = 0;  // the epoch that stored it (the first time)
};

struct RebalanceRecord {
  uint32_t round = 0;
  EpisodeStream stream = EpisodeStream::kAdvantage;
  std::string from_site;
  std::string to_site;
  uint32_t frames = 0;
  std::string cause;
  int64_t stamp_ns = 0;
};

class Ledger {
 public:
  // Opens or creates the ledger at `path`, migrates an older schema, refuses
  // a newer one or a damaged file (DATA_LOSS), and raises the epoch.
  static Result<std::unique_ptr<Ledger>> Open(const std::string& path);
  ~Ledger();
  Ledger(const Ledger&) = delete;
  Ledger& operator=(const Ledger&) = delete;

  uint64_t epoch() const { return epoch_; }
  int schema_version() const;

  // Sites and stations. Adding a known site or station again updates it.
  Status AddSite(const SiteSpec& site, int64_t now_ns);
  Result<std::vector<SiteSpec>> Sites() const;
  Status EnrollStation(const std::string& station, const std::string& site, int64_t now_ns);
  // The site a station is enrolled at; NOT_FOUND if it is not enrolled.
  Result<std::string> StationSite(const std::string& station) const;
  Result<std::vector<std::pair<std::string, std::string>>> Stations() const;  // (station, site)

  // Rounds. Plan() numbers rounds 1, 2, ... and records the plan as PLANNED.
  Result<uint32_t> Plan(const RoundPlan& plan, const Actor& who, int64_t now_ns);
  Result<RoundInfo> Round(uint32_t round) const;
  Result<std::vector<RoundInfo>> Rounds() const;
  // Changes a round's phase if the state machine allows it; the first move
  // to COLLECTING splits the budget over the sites.
  Status SetPhase(uint32_t round, Phase to, const std::string& cause, const Actor& who,
                  int64_t now_ns);
  Result<std::vector<TransitionRecord>> Transitions(uint32_t round) const;
  Result<RoundProgress> Progress(uint32_t round) const;
  // Whether leases of `stream` can be granted in `round` now (phase, order).
  Result<bool> StreamOpen(uint32_t round, EpisodeStream stream) const;

  // Leases.
  Result<LeaseInfo> Grant(const LeaseAsk& ask, int64_t now_ns);
  // The station says it recorded `frames_used` frames under the lease and
  // gives back the rest. Returning twice is refused.
  Status Return(const std::string& lease_id, const std::string& station, uint32_t frames_used,
                int64_t now_ns);
  // Expires open and returned leases whose time has run out; returns how many.
  Result<int> ExpireLeases(int64_t now_ns);
  Result<LeaseInfo> Lease(const std::string& lease_id) const;

  // Segments: counts a stored segment (see the rules above).
  Result<SegmentOutcome> RecordSegment(const SegmentRecord& segment, int64_t now_ns);
  Result<std::vector<SegmentRecord>> Segments(uint32_t round, EpisodeStream stream) const;

  // Moves `frames` of unused share from one site to another within a round
  // and stream, and records why.
  Status Rebalance(const RebalanceRecord& move);
  Result<std::vector<RebalanceRecord>> Rebalances(uint32_t round) const;

  // Recomputes every share's stored and reserved frames from the segments
  // and leases and lists each disagreement with the running counts, and
  // each share whose stored + reserved exceeds it. Empty when consistent.
  Result<std::vector<std::string>> Audit() const;

  class Impl;

 private:
  explicit Ledger(std::unique_ptr<Impl> impl, uint64_t epoch);
  std::unique_ptr<Impl> impl_;
  uint64_t epoch_ = 0;
};

// Splits `budget` over `sites` (sorted by name first): budget / n each, the
// first budget % n in name order one more. Returns (site, share) by name.
std::vector<std::pair<std::string, uint32_t>> SplitBudget(uint32_t budget,
                                                          std::vector<std::string> sites);

}  // namespace hilumi::coordinator

#endif  // HILUMI_COORDINATOR_LEDGER_H_
