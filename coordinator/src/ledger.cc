// The coordinator's ledger (ledger.h): schema, migrations and budget rules.
#include "hilumi/coordinator/ledger.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <map>
#include <set>
#include <utility>

#include "sqlite.h"

namespace hilumi::coordinator {
namespace {

constexpr std::array<std::string_view, 8> kPhaseNames = {
    "planned", "collecting", "paused", "sealing", "ready", "training", "done", "aborted"};

// Schema version 1. Each later version adds one entry to kMigrations (the
// statements that turn version v into v + 1); Open() runs the missing ones
// in one transaction.
constexpr std::string_view kSchemaV1 = R"sql(
CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE sites(
  name TEXT PRIMARY KEY,
  utc_offset_min INTEGER NOT NULL,
  window_start_min INTEGER,
  window_end_min INTEGER,
  created_ns INTEGER NOT NULL);
CREATE TABLE stations(
  station TEXT PRIMARY KEY,
  site TEXT NOT NULL REFERENCES sites(name),
  enrolled_ns INTEGER NOT NULL);
CREATE TABLE rounds(
  round INTEGER PRIMARY KEY,
  task TEXT NOT NULL,
  budget INTEGER NOT NULL,
  phase TEXT NOT NULL,
  stream_order TEXT NOT NULL,
  tau_p REAL NOT NULL,
  tau_a REAL NOT NULL,
  policy_version TEXT NOT NULL,
  advantage_version TEXT NOT NULL,
  lease_frames INTEGER NOT NULL,
  lease_ttl_ms INTEGER NOT NULL,
  start_at_ns INTEGER NOT NULL,
  start_when_previous_ready INTEGER NOT NULL,
  rebalance_after_ms INTEGER NOT NULL,
  created_ns INTEGER NOT NULL,
  started_ns INTEGER NOT NULL DEFAULT 0);
CREATE TABLE round_sites(
  round INTEGER NOT NULL REFERENCES rounds(round),
  site TEXT NOT NULL REFERENCES sites(name),
  position INTEGER NOT NULL,
  PRIMARY KEY(round, site));
CREATE TABLE shares(
  round INTEGER NOT NULL REFERENCES rounds(round),
  site TEXT NOT NULL REFERENCES sites(name),
  stream TEXT NOT NULL,
  share INTEGER NOT NULL,
  stored INTEGER NOT NULL DEFAULT 0,    -- frames of stored segments
  reserved INTEGER NOT NULL DEFAULT 0,  -- frames held by open and returned leases
  PRIMARY KEY(round, site, stream));
CREATE TABLE transitions(
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  round INTEGER NOT NULL REFERENCES rounds(round),
  from_phase TEXT NOT NULL,
  to_phase TEXT NOT NULL,
  cause TEXT NOT NULL,
  actor TEXT NOT NULL,
  stamp_ns INTEGER NOT NULL,
  epoch INTEGER NOT NULL);
CREATE TABLE leases(
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  lease_id TEXT NOT NULL UNIQUE,
  round INTEGER NOT NULL REFERENCES rounds(round),
  site TEXT NOT NULL,
  station TEXT NOT NULL,
  stream TEXT NOT NULL,
  frames INTEGER NOT NULL,
  stored INTEGER NOT NULL DEFAULT 0,
  declared INTEGER,
  state TEXT NOT NULL,
  granted_ns INTEGER NOT NULL,
  expires_ns INTEGER NOT NULL,
  epoch INTEGER NOT NULL);
CREATE INDEX leases_by_budget ON leases(round, site, stream, state);
CREATE TABLE segments(
  segment_id TEXT PRIMARY KEY,
  round INTEGER NOT NULL REFERENCES rounds(round),
  stream TEXT NOT NULL,
  site TEXT NOT NULL,
  station TEXT NOT NULL,
  lease_id TEXT NOT NULL,
  frames INTEGER NOT NULL,
  sha256 TEXT NOT NULL,
  file TEXT NOT NULL,
  stored_ns INTEGER NOT NULL,
  epoch INTEGER NOT NULL);
CREATE INDEX segments_by_budget ON segments(round, site, stream);
CREATE TABLE rebalances(
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  round INTEGER NOT NULL REFERENCES rounds(round),
  stream TEXT NOT NULL,
  from_site TEXT NOT NULL,
  to_site TEXT NOT NULL,
  frames INTEGER NOT NULL,
  cause TEXT NOT NULL,
  stamp_ns INTEGER NOT NULL,
  epoch INTEGER NOT NULL);
INSERT INTO meta(key, value) VALUES ('epoch', '0');
)sql";

// kMigrations[v - 1] turns schema version v into v + 1 (none yet).
constexpr std::array<std::string_view, 0> kMigrations = {};
static_assert(kMigrations.size() + 1 == kLedgerSchemaVersion);

std::string StreamKey(EpisodeStream s) { return std::string(dataset::EpisodeStreamName(s)); }

Status ValidateName(std::string_view name, std::string_view what) {
  if (name.empty() || name.size() > 64) {
    return InvalidArgumentError(std::string(what) + " must have 1..64 characters, got '" +
                                std::string(name) + "'");
  }
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-' || c == '/';
    if (!ok) {
      return InvalidArgumentError(std::string(what) + " '" + std::string(name) +
                                  "' may only contain letters, digits and . _ - /");
    }
  }
  return Status::Ok();
}

// A site name is a directory name under rounds/<r>/<stream>/: no '/', and
// not "." or ".." (nor any name starting with '.').
Status ValidateSiteName(std::string_view name) {
  HILUMI_RETURN_IF_ERROR(ValidateName(name, "site name"));
  if (name.find('/') != std::string_view::npos || name.front() == '.') {
    return InvalidArgumentError("site name '" + std::string(name) +
                                "' may not contain '/' or start with '.'");
  }
  return Status::Ok();
}

bool CollectStream(EpisodeStream s) {
  return s == EpisodeStream::kAdvantage || s == EpisodeStream::kPolicy;
}

}  // namespace

std::string_view PhaseName(Phase phase) { return kPhaseNames[static_cast<size_t>(phase)]; }

Result<Phase> ParsePhase(std::string_view name) {
  for (size_t i = 0; i < kPhaseNames.size(); ++i) {
    if (kPhaseNames[i] == name) return static_cast<Phase>(i);
  }
  return InvalidArgumentError("unknown round phase '" + std::string(name) + "'");
}

bool TransitionAllowed(Phase from, Phase to) {
  using P = Phase;
  if (to == P::kAborted) return from != P::kDone && from != P::kAborted;
  switch (from) {
    case P::kPlanned:
      return to == P::kCollecting;
    case P::kCollecting:
      return to == P::kPaused || to == P::kSealing;
    case P::kPaused:
      return to == P::kCollecting;
    case P::kSealing:
      // Back to collecting when frames a returned lease declared never came.
      return to == P::kReady || to == P::kCollecting;
    case P::kReady:
      return to == P::kTraining;
    case P::kTraining:
      return to == P::kDone || to == P::kReady;  // READY again: training failed, may retry
    case P::kDone:
    case P::kAborted:
      return false;
  }
  return false;
}

std::string_view StreamOrderName(StreamOrder order) {
  return order == StreamOrder::kSequential ? "sequential" : "parallel";
}

Result<StreamOrder> ParseStreamOrder(std::string_view name) {
  if (name == "sequential") return StreamOrder::kSequential;
  if (name == "parallel") return StreamOrder::kParallel;
  return InvalidArgumentError("stream order must be sequential or parallel, got '" +
                              std::string(name) + "'");
}

std::vector<std::pair<std::string, uint32_t>> SplitBudget(uint32_t budget,
                                                          std::vector<std::string> sites) {
  std::sort(sites.begin(), sites.end());
  std::vector<std::pair<std::string, uint32_t>> out;
  if (sites.empty()) return out;
  const auto n = static_cast<uint32_t>(sites.size());
  for (uint32_t i = 0; i < n; ++i) {
    out.emplace_back(sites[i], budget / n + (i < budget % n ? 1u : 0u));
  }
  return out;
}

class Ledger::Impl {
 public:
  mutable sql::Database db;
  mutable sql::StatementCache cache{&db};
  uint64_t epoch = 0;
  int schema = 0;

  Result<sql::Borrowed> Stmt(std::string_view text) const { return cache.Get(text); }

  // Adds to a site's stored and reserved frames of one stream.
  Status Adjust(uint32_t round, const std::string& site, EpisodeStream s, int64_t stored,
                int64_t reserved) {
    HILUMI_ASSIGN_OR_RETURN(auto st, Stmt("UPDATE shares SET stored = stored + ?, reserved = "
                                          "reserved + ? WHERE round=? AND site=? AND stream=?"));
    st.Bind(1, stored)
        .Bind(2, reserved)
        .Bind(3, static_cast<int64_t>(round))
        .Bind(4, site)
        .Bind(5, StreamKey(s));
    HILUMI_RETURN_IF_ERROR(st.Run());
    if (db.Changes() != 1) {
      return InternalError("ledger: no share row for round " + std::to_string(round) + ", site " +
                           site);
    }
    return Status::Ok();
  }

  // What a lease holds back from its site now.
  static int64_t Reservation(const LeaseInfo& l) {
    if (l.state == "open") return static_cast<int64_t>(l.frames) - l.stored;
    if (l.state == "returned") return std::max<int64_t>(0, int64_t{l.declared} - l.stored);
    return 0;
  }

  Status CreateOrMigrate() {
    HILUMI_ASSIGN_OR_RETURN(auto version_stmt, db.Prepare("PRAGMA user_version"));
    HILUMI_ASSIGN_OR_RETURN(const bool has_row, version_stmt.Step());
    int version = has_row ? static_cast<int>(version_stmt.Int(0)) : 0;
    if (version > kLedgerSchemaVersion) {
      return FailedPreconditionError(
          "the ledger " + db.path() + " has schema version " + std::to_string(version) +
          ", newer than this hilumi understands (" + std::to_string(kLedgerSchemaVersion) +
          "): run a newer hilumi, or restore a backup made by this one");
    }
    if (version == kLedgerSchemaVersion) return Status::Ok();
    HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(db));
    if (version == 0) {
      HILUMI_ASSIGN_OR_RETURN(auto tables,
                              db.Prepare("SELECT count(*) FROM sqlite_master WHERE type='table'"));
      HILUMI_RETURN_IF_ERROR(tables.Step().status());
      if (tables.Int(0) != 0) {
        return FailedPreconditionError("the ledger " + db.path() +
                                       " has tables but no schema version: it is not a hilumi "
                                       "ledger (or was damaged); refusing to touch it");
      }
      HILUMI_RETURN_IF_ERROR(db.Exec(kSchemaV1));
      version = 1;
    }
    for (; version < kLedgerSchemaVersion; ++version) {
      HILUMI_RETURN_IF_ERROR(db.Exec(kMigrations[static_cast<size_t>(version - 1)]));
    }
    HILUMI_RETURN_IF_ERROR(db.Exec("PRAGMA user_version = " + std::to_string(version)));
    return tx.Commit();
  }

  Status RaiseEpoch() {
    HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(db));
    HILUMI_ASSIGN_OR_RETURN(auto read, db.Prepare("SELECT value FROM meta WHERE key='epoch'"));
    HILUMI_ASSIGN_OR_RETURN(const bool row, read.Step());
    if (!row) return DataLossError("the ledger " + db.path() + " has no epoch record");
    epoch = std::stoull(read.Text(0)) + 1;
    HILUMI_ASSIGN_OR_RETURN(auto write, db.Prepare("UPDATE meta SET value=? WHERE key='epoch'"));
    HILUMI_RETURN_IF_ERROR(write.Bind(1, std::to_string(epoch)).Run());
    return tx.Commit();
  }

  Result<RoundInfo> ReadRound(uint32_t round) const {
    HILUMI_ASSIGN_OR_RETURN(
        auto st, Stmt("SELECT task, budget, phase, stream_order, tau_p, tau_a, policy_version, "
                      "advantage_version, lease_frames, lease_ttl_ms, start_at_ns, "
                      "start_when_previous_ready, rebalance_after_ms, created_ns, started_ns "
                      "FROM rounds WHERE round=?"));
    st.Bind(1, static_cast<int64_t>(round));
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) return NotFoundError("there is no round " + std::to_string(round));
    RoundInfo info;
    info.round = round;
    RoundPlan& p = info.plan;
    p.task = st.Text(0);
    p.budget = static_cast<uint32_t>(st.Int(1));
    HILUMI_ASSIGN_OR_RETURN(info.phase, ParsePhase(st.Text(2)));
    HILUMI_ASSIGN_OR_RETURN(p.order, ParseStreamOrder(st.Text(3)));
    p.tau_p = st.Real(4);
    p.tau_a = st.Real(5);
    p.policy_version = st.Text(6);
    p.advantage_version = st.Text(7);
    p.lease_frames = static_cast<uint32_t>(st.Int(8));
    p.lease_ttl_ms = st.Int(9);
    p.start_at_ns = st.Int(10);
    p.start_when_previous_ready = st.Int(11) != 0;
    p.rebalance_after_ms = st.Int(12);
    info.created_ns = st.Int(13);
    info.started_ns = st.Int(14);
    HILUMI_ASSIGN_OR_RETURN(auto sites,
                            Stmt("SELECT site FROM round_sites WHERE round=? ORDER BY position"));
    sites.Bind(1, static_cast<int64_t>(round));
    while (true) {
      HILUMI_ASSIGN_OR_RETURN(const bool more, sites.Step());
      if (!more) break;
      p.sites.push_back(sites.Text(0));
    }
    return info;
  }

  // share, stored and reserved frames of one site's stream (0s before the start).
  Result<StreamProgress> Budget(uint32_t round, const std::string& site, EpisodeStream s) const {
    HILUMI_ASSIGN_OR_RETURN(auto st, Stmt("SELECT share, stored, reserved FROM shares WHERE "
                                          "round=? AND site=? AND stream=?"));
    st.Bind(1, static_cast<int64_t>(round)).Bind(2, site).Bind(3, StreamKey(s));
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    StreamProgress p;
    if (row) {
      p.share = static_cast<uint32_t>(st.Int(0));
      p.stored = static_cast<uint32_t>(st.Int(1));
      p.reserved = static_cast<uint32_t>(st.Int(2));
    }
    return p;
  }

  Result<uint32_t> StoredTotal(uint32_t round, EpisodeStream s) const {
    HILUMI_ASSIGN_OR_RETURN(
        auto st, Stmt("SELECT coalesce(sum(stored), 0) FROM shares WHERE round=? AND stream=?"));
    st.Bind(1, static_cast<int64_t>(round)).Bind(2, StreamKey(s));
    HILUMI_RETURN_IF_ERROR(st.Step().status());
    return static_cast<uint32_t>(st.Int(0));
  }

  Status InsertTransition(uint32_t round, Phase from, Phase to, const std::string& cause,
                          const Actor& who, int64_t now_ns) {
    HILUMI_ASSIGN_OR_RETURN(
        auto st, Stmt("INSERT INTO transitions(round, from_phase, to_phase, cause, actor, "
                      "stamp_ns, epoch) VALUES (?, ?, ?, ?, ?, ?, ?)"));
    st.Bind(1, static_cast<int64_t>(round))
        .Bind(2, PhaseName(from))
        .Bind(3, PhaseName(to))
        .Bind(4, cause)
        .Bind(5, who.name)
        .Bind(6, now_ns)
        .Bind(7, static_cast<int64_t>(epoch));
    return st.Run();
  }

  Result<LeaseInfo> ReadLease(const std::string& lease_id) const {
    HILUMI_ASSIGN_OR_RETURN(
        auto st, Stmt("SELECT round, site, station, stream, frames, stored, state, expires_ns, "
                      "epoch, declared FROM leases WHERE lease_id=?"));
    st.Bind(1, lease_id);
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) return NotFoundError("there is no lease '" + lease_id + "'");
    LeaseInfo l;
    l.lease_id = lease_id;
    l.round = static_cast<uint32_t>(st.Int(0));
    l.site = st.Text(1);
    l.station = st.Text(2);
    HILUMI_ASSIGN_OR_RETURN(l.stream, dataset::ParseEpisodeStream(st.Text(3)));
    l.frames = static_cast<uint32_t>(st.Int(4));
    l.stored = static_cast<uint32_t>(st.Int(5));
    l.state = st.Text(6);
    l.expires_ns = st.Int(7);
    l.epoch = static_cast<uint64_t>(st.Int(8));
    l.declared = st.IsNull(9) ? 0 : static_cast<uint32_t>(st.Int(9));
    return l;
  }

  Result<bool> StreamOpen(const RoundInfo& r, EpisodeStream s) const {
    if (r.phase != Phase::kCollecting || !CollectStream(s)) return false;
    if (r.plan.order == StreamOrder::kParallel || s == EpisodeStream::kAdvantage) return true;
    HILUMI_ASSIGN_OR_RETURN(const uint32_t done, StoredTotal(r.round, EpisodeStream::kAdvantage));
    return done >= r.plan.budget;
  }
};

Ledger::Ledger(std::unique_ptr<Impl> impl, uint64_t epoch)
    : impl_(std::move(impl)), epoch_(epoch) {}
Ledger::~Ledger() = default;

Result<std::unique_ptr<Ledger>> Ledger::Open(const std::string& path) {
  auto impl = std::make_unique<Impl>();
  HILUMI_ASSIGN_OR_RETURN(impl->db, sql::Database::Open(path, true, 5000));
  {
    // A damaged or foreign file shows on the first read.
    HILUMI_ASSIGN_OR_RETURN(auto check, impl->db.Prepare("PRAGMA quick_check"));
    HILUMI_ASSIGN_OR_RETURN(const bool row, check.Step());
    if (!row || check.Text(0) != "ok") {
      return DataLossError("the ledger " + path + " fails SQLite's integrity check (" +
                           (row ? check.Text(0) : std::string("no answer")) +
                           "): restore it from a backup");
    }
  }
  {
    HILUMI_ASSIGN_OR_RETURN(auto wal, impl->db.Prepare("PRAGMA journal_mode=WAL"));
    HILUMI_ASSIGN_OR_RETURN(const bool wal_row, wal.Step());
    if (!wal_row || wal.Text(0) != "wal") {
      return UnavailableError("the ledger " + path +
                              " cannot use write-ahead logging (journal "
                              "mode is '" +
                              (wal_row ? wal.Text(0) : std::string()) + "')");
    }
  }
  // WAL with synchronous=NORMAL: a commit survives the process being killed
  // at any moment; a power cut may lose the last commits (docs/coordinator.md).
  HILUMI_RETURN_IF_ERROR(impl->db.Exec("PRAGMA synchronous=NORMAL; PRAGMA foreign_keys=ON;"));
  HILUMI_RETURN_IF_ERROR(impl->CreateOrMigrate());
  HILUMI_RETURN_IF_ERROR(impl->RaiseEpoch());
  impl->schema = kLedgerSchemaVersion;
  const uint64_t epoch = impl->epoch;
  return std::unique_ptr<Ledger>(new Ledger(std::move(impl), epoch));
}

int Ledger::schema_version() const { return impl_->schema; }

Status Ledger::AddSite(const SiteSpec& site, int64_t now_ns) {
  HILUMI_RETURN_IF_ERROR(ValidateSiteName(site.name));
  if (site.utc_offset_min < -14 * 60 || site.utc_offset_min > 14 * 60) {
    return InvalidArgumentError("site " + site.name + ": utc_offset_min must be -840..840");
  }
  if (site.window_start_min.has_value() != site.window_end_min.has_value()) {
    return InvalidArgumentError("site " + site.name +
                                ": a collection window needs a start and an end");
  }
  if (site.window_start_min && *site.window_start_min == *site.window_end_min) {
    return InvalidArgumentError("site " + site.name +
                                ": a collection window that starts when it ends is empty");
  }
  for (const auto& m : {site.window_start_min, site.window_end_min}) {
    if (m && (*m < 0 || *m >= 24 * 60)) {
      return InvalidArgumentError("site " + site.name + ": window minutes must be 0..1439");
    }
  }
  HILUMI_ASSIGN_OR_RETURN(
      auto st,
      impl_->Stmt("INSERT INTO sites(name, utc_offset_min, window_start_min, window_end_min, "
                  "created_ns) VALUES (?, ?, ?, ?, ?) ON CONFLICT(name) DO UPDATE SET "
                  "utc_offset_min=excluded.utc_offset_min, "
                  "window_start_min=excluded.window_start_min, "
                  "window_end_min=excluded.window_end_min"));
  st.Bind(1, site.name)
      .Bind(2, static_cast<int64_t>(site.utc_offset_min))
      .Bind(3,
            site.window_start_min ? std::optional<int64_t>(*site.window_start_min) : std::nullopt)
      .Bind(4, site.window_end_min ? std::optional<int64_t>(*site.window_end_min) : std::nullopt)
      .Bind(5, now_ns);
  return st.Run();
}

Result<std::vector<SiteSpec>> Ledger::Sites() const {
  HILUMI_ASSIGN_OR_RETURN(auto st, impl_->Stmt("SELECT name, utc_offset_min, "
                                               "window_start_min, window_end_min FROM "
                                               "sites ORDER BY name"));
  std::vector<SiteSpec> out;
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) break;
    SiteSpec s;
    s.name = st.Text(0);
    s.utc_offset_min = static_cast<int>(st.Int(1));
    if (!st.IsNull(2)) s.window_start_min = static_cast<int>(st.Int(2));
    if (!st.IsNull(3)) s.window_end_min = static_cast<int>(st.Int(3));
    out.push_back(std::move(s));
  }
  return out;
}

Status Ledger::EnrollStation(const std::string& station, const std::string& site, int64_t now_ns) {
  HILUMI_RETURN_IF_ERROR(ValidateName(station, "station id"));
  HILUMI_ASSIGN_OR_RETURN(auto known, impl_->Stmt("SELECT 1 FROM sites WHERE name=?"));
  known.Bind(1, site);
  HILUMI_ASSIGN_OR_RETURN(const bool has_site, known.Step());
  if (!has_site) {
    return NotFoundError("cannot enroll station " + station + " at unknown site '" + site + "'");
  }
  HILUMI_ASSIGN_OR_RETURN(auto st, impl_->Stmt("INSERT INTO stations(station, site, enrolled_ns) "
                                               "VALUES (?, ?, ?) ON CONFLICT(station) DO UPDATE "
                                               "SET site=excluded.site"));
  st.Bind(1, station).Bind(2, site).Bind(3, now_ns);
  return st.Run();
}

Result<std::string> Ledger::StationSite(const std::string& station) const {
  HILUMI_ASSIGN_OR_RETURN(auto st, impl_->Stmt("SELECT site FROM stations WHERE station=?"));
  st.Bind(1, station);
  HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
  if (!row) return NotFoundError("station '" + station + "' is not enrolled");
  return st.Text(0);
}

Result<std::vector<std::pair<std::string, std::string>>> Ledger::Stations() const {
  HILUMI_ASSIGN_OR_RETURN(auto st,
                          impl_->Stmt("SELECT station, site FROM stations ORDER BY site, station"));
  std::vector<std::pair<std::string, std::string>> out;
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) break;
    out.emplace_back(st.Text(0), st.Text(1));
  }
  return out;
}

Result<uint32_t> Ledger::Plan(const RoundPlan& plan, const Actor& who, int64_t now_ns) {
  if (plan.task.empty()) return InvalidArgumentError("round plan: task is empty");
  if (plan.sites.empty()) return InvalidArgumentError("round plan: no sites");
  if (plan.budget < 2 * plan.sites.size()) {
    return InvalidArgumentError("round plan: budget " + std::to_string(plan.budget) +
                                " gives a site fewer than 2 frames per stream (" +
                                std::to_string(plan.sites.size()) +
                                " sites; a segment needs 2 frames)");
  }
  if (plan.lease_frames < 2) {
    return InvalidArgumentError("round plan: lease_frames must be >= 2 (a segment needs 2 frames)");
  }
  if (plan.lease_ttl_ms < 1000 || plan.lease_ttl_ms > int64_t{7} * 24 * 3600 * 1000) {
    return InvalidArgumentError(
        "round plan: lease_ttl_ms must be 1000 (1 s) .. 604800000 (7 days)");
  }
  if (plan.rebalance_after_ms < 0) {
    return InvalidArgumentError("round plan: rebalance_after_ms is negative");
  }
  std::set<std::string> seen;
  HILUMI_ASSIGN_OR_RETURN(auto known, impl_->Stmt("SELECT 1 FROM sites WHERE name=?"));
  for (const std::string& site : plan.sites) {
    if (!seen.insert(site).second) {
      return InvalidArgumentError("round plan: site '" + site + "' is listed twice");
    }
    known.Reset();
    known.Bind(1, site);
    HILUMI_ASSIGN_OR_RETURN(const bool has, known.Step());
    if (!has) return NotFoundError("round plan: unknown site '" + site + "'");
  }
  HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(impl_->db));
  HILUMI_ASSIGN_OR_RETURN(
      auto st,
      impl_->Stmt(
          "INSERT INTO rounds(task, budget, phase, stream_order, tau_p, tau_a, policy_version, "
          "advantage_version, lease_frames, lease_ttl_ms, start_at_ns, "
          "start_when_previous_ready, rebalance_after_ms, created_ns) "
          "VALUES (?, ?, 'planned', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  st.Bind(1, plan.task)
      .Bind(2, static_cast<int64_t>(plan.budget))
      .Bind(3, StreamOrderName(plan.order))
      .Bind(4, plan.tau_p)
      .Bind(5, plan.tau_a)
      .Bind(6, plan.policy_version)
      .Bind(7, plan.advantage_version)
      .Bind(8, static_cast<int64_t>(plan.lease_frames))
      .Bind(9, plan.lease_ttl_ms)
      .Bind(10, plan.start_at_ns)
      .Bind(11, static_cast<int64_t>(plan.start_when_previous_ready ? 1 : 0))
      .Bind(12, plan.rebalance_after_ms)
      .Bind(13, now_ns);
  HILUMI_RETURN_IF_ERROR(st.Run());
  const auto round = static_cast<uint32_t>(impl_->db.LastInsertId());
  HILUMI_ASSIGN_OR_RETURN(
      auto rs, impl_->Stmt("INSERT INTO round_sites(round, site, position) VALUES (?, ?, ?)"));
  for (size_t i = 0; i < plan.sites.size(); ++i) {
    rs.Reset();
    rs.Bind(1, static_cast<int64_t>(round)).Bind(2, plan.sites[i]).Bind(3, static_cast<int64_t>(i));
    HILUMI_RETURN_IF_ERROR(rs.Run());
  }
  HILUMI_RETURN_IF_ERROR(
      impl_->InsertTransition(round, Phase::kPlanned, Phase::kPlanned, "planned", who, now_ns));
  HILUMI_RETURN_IF_ERROR(tx.Commit());
  return round;
}

Result<RoundInfo> Ledger::Round(uint32_t round) const { return impl_->ReadRound(round); }

Result<std::vector<RoundInfo>> Ledger::Rounds() const {
  HILUMI_ASSIGN_OR_RETURN(auto st, impl_->Stmt("SELECT round FROM rounds ORDER BY round"));
  std::vector<uint32_t> ids;
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) break;
    ids.push_back(static_cast<uint32_t>(st.Int(0)));
  }
  std::vector<RoundInfo> out;
  for (uint32_t id : ids) {
    HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(id));
    out.push_back(std::move(info));
  }
  return out;
}

Status Ledger::SetPhase(uint32_t round, Phase to, const std::string& cause, const Actor& who,
                        int64_t now_ns) {
  HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(impl_->db));
  HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(round));
  if (info.phase == to) return Status::Ok();  // asked twice: nothing to record
  if (!TransitionAllowed(info.phase, to)) {
    return FailedPreconditionError("round " + std::to_string(round) + " is " +
                                   std::string(PhaseName(info.phase)) + "; it cannot become " +
                                   std::string(PhaseName(to)));
  }
  if (to == Phase::kCollecting && info.phase == Phase::kPlanned) {
    HILUMI_ASSIGN_OR_RETURN(auto busy,
                            impl_->Stmt("SELECT round FROM rounds WHERE phase IN ('collecting', "
                                        "'paused', 'sealing') AND round != ? LIMIT 1"));
    busy.Bind(1, static_cast<int64_t>(round));
    HILUMI_ASSIGN_OR_RETURN(const bool other, busy.Step());
    if (other) {
      return FailedPreconditionError("round " + std::to_string(busy.Int(0)) +
                                     " is still collecting; one round collects at a time");
    }
    HILUMI_ASSIGN_OR_RETURN(
        auto share,
        impl_->Stmt("INSERT INTO shares(round, site, stream, share) VALUES (?, ?, ?, ?)"));
    for (EpisodeStream s : {EpisodeStream::kAdvantage, EpisodeStream::kPolicy}) {
      for (const auto& [site, frames] : SplitBudget(info.plan.budget, info.plan.sites)) {
        share.Reset();
        share.Bind(1, static_cast<int64_t>(round))
            .Bind(2, site)
            .Bind(3, StreamKey(s))
            .Bind(4, static_cast<int64_t>(frames));
        HILUMI_RETURN_IF_ERROR(share.Run());
      }
    }
    HILUMI_ASSIGN_OR_RETURN(auto started,
                            impl_->Stmt("UPDATE rounds SET started_ns=? WHERE round=?"));
    HILUMI_RETURN_IF_ERROR(started.Bind(1, now_ns).Bind(2, static_cast<int64_t>(round)).Run());
  }
  if (to == Phase::kReady) {
    for (EpisodeStream s : {EpisodeStream::kAdvantage, EpisodeStream::kPolicy}) {
      HILUMI_ASSIGN_OR_RETURN(const uint32_t stored, impl_->StoredTotal(round, s));
      if (stored != info.plan.budget) {
        return FailedPreconditionError(
            "round " + std::to_string(round) +
            " cannot be ready: " + std::string(dataset::EpisodeStreamName(s)) + " has " +
            std::to_string(stored) + " of " + std::to_string(info.plan.budget) + " frames stored");
      }
    }
  }
  HILUMI_ASSIGN_OR_RETURN(auto update, impl_->Stmt("UPDATE rounds SET phase=? WHERE round=?"));
  HILUMI_RETURN_IF_ERROR(update.Bind(1, PhaseName(to)).Bind(2, static_cast<int64_t>(round)).Run());
  HILUMI_RETURN_IF_ERROR(impl_->InsertTransition(round, info.phase, to, cause, who, now_ns));
  return tx.Commit();
}

Result<std::vector<TransitionRecord>> Ledger::Transitions(uint32_t round) const {
  HILUMI_ASSIGN_OR_RETURN(
      auto st, impl_->Stmt("SELECT from_phase, to_phase, cause, actor, stamp_ns, epoch FROM "
                           "transitions WHERE round=? ORDER BY id"));
  st.Bind(1, static_cast<int64_t>(round));
  std::vector<TransitionRecord> out;
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) break;
    TransitionRecord t;
    t.round = round;
    HILUMI_ASSIGN_OR_RETURN(t.from, ParsePhase(st.Text(0)));
    HILUMI_ASSIGN_OR_RETURN(t.to, ParsePhase(st.Text(1)));
    t.cause = st.Text(2);
    t.actor = st.Text(3);
    t.stamp_ns = st.Int(4);
    t.epoch = static_cast<uint64_t>(st.Int(5));
    out.push_back(std::move(t));
  }
  return out;
}

Result<RoundProgress> Ledger::Progress(uint32_t round) const {
  HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(round));
  RoundProgress p;
  p.round = round;
  p.phase = info.phase;
  p.budget = info.plan.budget;
  std::vector<std::string> sites = info.plan.sites;
  std::sort(sites.begin(), sites.end());
  for (const std::string& site : sites) {
    SiteProgressInfo s;
    s.site = site;
    HILUMI_ASSIGN_OR_RETURN(s.advantage, impl_->Budget(round, site, EpisodeStream::kAdvantage));
    HILUMI_ASSIGN_OR_RETURN(s.policy, impl_->Budget(round, site, EpisodeStream::kPolicy));
    for (auto [stream, into] : {std::pair{EpisodeStream::kAdvantage, &s.advantage},
                                std::pair{EpisodeStream::kPolicy, &s.policy}}) {
      HILUMI_ASSIGN_OR_RETURN(auto open, impl_->Stmt("SELECT count(*) FROM leases WHERE round=? "
                                                     "AND site=? AND stream=? AND state='open'"));
      open.Bind(1, static_cast<int64_t>(round)).Bind(2, site).Bind(3, StreamKey(stream));
      HILUMI_RETURN_IF_ERROR(open.Step().status());
      into->open_leases = static_cast<uint32_t>(open.Int(0));
    }
    p.stored_advantage += s.advantage.stored;
    p.stored_policy += s.policy.stored;
    p.sites.push_back(std::move(s));
  }
  return p;
}

Result<bool> Ledger::StreamOpen(uint32_t round, EpisodeStream stream) const {
  HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(round));
  return impl_->StreamOpen(info, stream);
}

Result<LeaseInfo> Ledger::Grant(const LeaseAsk& ask, int64_t now_ns) {
  if (!CollectStream(ask.stream)) {
    return InvalidArgumentError("leases are for the advantage or policy stream, not base");
  }
  if (ask.frames == 0) return InvalidArgumentError("a lease request must ask for >= 1 frame");
  HILUMI_ASSIGN_OR_RETURN(const std::string site, StationSite(ask.station));
  if (site != ask.site) {
    return InvalidArgumentError("station " + ask.station + " is enrolled at site " + site +
                                ", not " + ask.site);
  }
  HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(impl_->db));
  HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(ask.round));
  if (std::find(info.plan.sites.begin(), info.plan.sites.end(), ask.site) ==
      info.plan.sites.end()) {
    return InvalidArgumentError("site " + ask.site + " does not take part in round " +
                                std::to_string(ask.round));
  }
  LeaseInfo lease;
  lease.round = ask.round;
  lease.site = ask.site;
  lease.station = ask.station;
  lease.stream = ask.stream;
  lease.epoch = impl_->epoch;
  HILUMI_ASSIGN_OR_RETURN(const bool open, impl_->StreamOpen(info, ask.stream));
  if (!open) {
    lease.why_none =
        info.phase != Phase::kCollecting
            ? "round " + std::to_string(ask.round) + " is " + std::string(PhaseName(info.phase))
            : "the policy stream opens once D^A is complete";
    return lease;
  }
  {
    // The site's collection window, in its local time.
    HILUMI_ASSIGN_OR_RETURN(auto w, impl_->Stmt("SELECT utc_offset_min, window_start_min, "
                                                "window_end_min FROM sites WHERE name=?"));
    w.Bind(1, ask.site);
    HILUMI_ASSIGN_OR_RETURN(const bool row, w.Step());
    if (row && !w.IsNull(1) && !w.IsNull(2)) {
      const int64_t minute = ((now_ns / 60000000000LL + w.Int(0)) % 1440 + 1440) % 1440;
      const int64_t start = w.Int(1), end = w.Int(2);
      const bool inside =
          start <= end ? (minute >= start && minute < end) : (minute >= start || minute < end);
      if (!inside) {
        auto hhmm = [](int64_t m) {
          char text[8];
          std::snprintf(text, sizeof(text), "%02d:%02d", static_cast<int>(m / 60),
                        static_cast<int>(m % 60));
          return std::string(text);
        };
        lease.why_none = "site " + ask.site + " collects " + hhmm(start) + "-" + hhmm(end) +
                         " local time; it is " + hhmm(minute) + " there";
        return lease;
      }
    }
  }
  HILUMI_ASSIGN_OR_RETURN(StreamProgress b, impl_->Budget(ask.round, ask.site, ask.stream));
  const uint32_t available = b.share - std::min(b.share, b.stored + b.reserved);
  uint32_t frames = std::min({ask.frames, info.plan.lease_frames, available});
  // A segment has at least 2 frames (progress targets need two), so no grant may leave a
  // single frame of the share behind, and a single frame is not granted: nobody could
  // record it and the share would never fill.
  if (frames == 1 && available >= 2) frames = 2;  // a lease is at least 2 frames
  if (available - frames == 1) frames = frames > 2 ? frames - 1 : available;
  if (frames == 1) {
    lease.why_none = "site " + ask.site + " has a single " +
                     std::string(dataset::EpisodeStreamName(ask.stream)) +
                     " frame left: a segment needs 2";
    return lease;
  }
  if (frames == 0) {
    lease.why_none = "site " + ask.site + " has no " +
                     std::string(dataset::EpisodeStreamName(ask.stream)) +
                     " frames left to lease (" + std::to_string(b.stored) + " stored, " +
                     std::to_string(b.reserved) + " leased of " + std::to_string(b.share) + ")";
    return lease;
  }
  HILUMI_ASSIGN_OR_RETURN(auto next, impl_->Stmt("SELECT coalesce(max(id), 0) + 1 FROM leases"));
  HILUMI_RETURN_IF_ERROR(next.Step().status());
  lease.lease_id = "L" + std::to_string(next.Int(0));
  lease.frames = frames;
  lease.state = "open";
  lease.expires_ns = now_ns + info.plan.lease_ttl_ms * 1000000;
  HILUMI_ASSIGN_OR_RETURN(auto st,
                          impl_->Stmt("INSERT INTO leases(lease_id, round, site, station, stream, "
                                      "frames, state, granted_ns, expires_ns, epoch) "
                                      "VALUES (?, ?, ?, ?, ?, ?, 'open', ?, ?, ?)"));
  st.Bind(1, lease.lease_id)
      .Bind(2, static_cast<int64_t>(ask.round))
      .Bind(3, ask.site)
      .Bind(4, ask.station)
      .Bind(5, StreamKey(ask.stream))
      .Bind(6, static_cast<int64_t>(frames))
      .Bind(7, now_ns)
      .Bind(8, lease.expires_ns)
      .Bind(9, static_cast<int64_t>(impl_->epoch));
  HILUMI_RETURN_IF_ERROR(st.Run());
  HILUMI_RETURN_IF_ERROR(impl_->Adjust(ask.round, ask.site, ask.stream, 0, frames));
  HILUMI_RETURN_IF_ERROR(tx.Commit());
  return lease;
}

Status Ledger::Return(const std::string& lease_id, const std::string& station, uint32_t frames_used,
                      int64_t now_ns) {
  HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(impl_->db));
  HILUMI_ASSIGN_OR_RETURN(LeaseInfo l, impl_->ReadLease(lease_id));
  if (l.station != station) {
    return InvalidArgumentError("lease " + lease_id + " belongs to station " + l.station +
                                ", not " + station);
  }
  if (l.state != "open") {
    return FailedPreconditionError("lease " + lease_id + " is already " + l.state);
  }
  if (frames_used > l.frames || frames_used < l.stored) {
    return InvalidArgumentError("lease " + lease_id + ": " + std::to_string(frames_used) +
                                " frames used is not within " + std::to_string(l.stored) +
                                " (stored) .. " + std::to_string(l.frames) + " (granted)");
  }
  HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(l.round));
  // The declared frames stay reserved for one more lease time while they upload.
  HILUMI_ASSIGN_OR_RETURN(auto st, impl_->Stmt("UPDATE leases SET state='returned', "
                                               "declared=?, expires_ns=? WHERE lease_id=?"));
  st.Bind(1, static_cast<int64_t>(frames_used))
      .Bind(2, now_ns + info.plan.lease_ttl_ms * 1000000)
      .Bind(3, lease_id);
  HILUMI_RETURN_IF_ERROR(st.Run());
  LeaseInfo returned = l;
  returned.state = "returned";
  returned.declared = frames_used;
  HILUMI_RETURN_IF_ERROR(impl_->Adjust(l.round, l.site, l.stream, 0,
                                       Impl::Reservation(returned) - Impl::Reservation(l)));
  return tx.Commit();
}

Result<int> Ledger::ExpireLeases(int64_t now_ns) {
  HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(impl_->db));
  std::vector<std::string> due;
  {
    HILUMI_ASSIGN_OR_RETURN(auto st, impl_->Stmt("SELECT lease_id FROM leases WHERE state IN "
                                                 "('open', 'returned') AND expires_ns <= ?"));
    st.Bind(1, now_ns);
    while (true) {
      HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
      if (!row) break;
      due.push_back(st.Text(0));
    }
  }
  for (const std::string& id : due) {
    HILUMI_ASSIGN_OR_RETURN(LeaseInfo l, impl_->ReadLease(id));
    HILUMI_ASSIGN_OR_RETURN(auto st,
                            impl_->Stmt("UPDATE leases SET state='expired' WHERE lease_id=?"));
    HILUMI_RETURN_IF_ERROR(st.Bind(1, id).Run());
    HILUMI_RETURN_IF_ERROR(impl_->Adjust(l.round, l.site, l.stream, 0, -Impl::Reservation(l)));
  }
  HILUMI_RETURN_IF_ERROR(tx.Commit());
  return static_cast<int>(due.size());
}

Result<LeaseInfo> Ledger::Lease(const std::string& lease_id) const {
  return impl_->ReadLease(lease_id);
}

Result<SegmentOutcome> Ledger::RecordSegment(const SegmentRecord& seg, int64_t now_ns) {
  if (seg.frames == 0) return InvalidArgumentError("segment " + seg.segment_id + " has no frames");
  if (seg.sha256.size() != 64) {
    return InvalidArgumentError("segment " + seg.segment_id + ": sha256 must be 64 hex digits");
  }
  HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(impl_->db));
  HILUMI_ASSIGN_OR_RETURN(auto known,
                          impl_->Stmt("SELECT sha256, frames, epoch, round, site, station, stream, "
                                      "lease_id FROM segments WHERE segment_id=?"));
  known.Bind(1, seg.segment_id);
  HILUMI_ASSIGN_OR_RETURN(const bool seen, known.Step());
  if (seen) {
    if (known.Int(3) != seg.round || known.Text(4) != seg.site || known.Text(5) != seg.station ||
        known.Text(6) != StreamKey(seg.stream) || known.Text(7) != seg.lease_id) {
      return InvalidArgumentError("segment " + seg.segment_id +
                                  " was stored for another round, site, station, stream or "
                                  "lease than this upload names");
    }
    if (known.Text(0) != seg.sha256) {
      return AlreadyExistsError("segment " + seg.segment_id + " was stored with SHA-256 " +
                                known.Text(0) + "; this upload has " + seg.sha256 +
                                ": refused (two different files under one segment id)");
    }
    SegmentOutcome again;
    again.already_stored = true;
    again.frames_counted = static_cast<uint32_t>(known.Int(1));
    again.epoch = static_cast<uint64_t>(known.Int(2));
    return again;
  }
  {
    // One stored file per segment: the same file under another segment id
    // would be counted twice while the directory holds it once.
    HILUMI_ASSIGN_OR_RETURN(auto same_file,
                            impl_->Stmt("SELECT segment_id FROM segments WHERE file=?"));
    same_file.Bind(1, seg.file);
    HILUMI_ASSIGN_OR_RETURN(const bool taken, same_file.Step());
    if (taken) {
      return AlreadyExistsError("segment " + seg.segment_id + ": its file " + seg.file +
                                " is already stored as segment " + same_file.Text(0));
    }
  }
  {
    // One file name per task and stream: the cumulative union of a stream (one flat
    // directory) holds every round's files of the task side by side. Compared exactly
    // (case matters; LIKE would not), as the end of the stored path.
    const size_t slash = seg.file.rfind('/');
    const std::string name = slash == std::string::npos ? seg.file : seg.file.substr(slash + 1);
    const std::string tail = "/" + name;
    HILUMI_ASSIGN_OR_RETURN(
        auto same_name,
        impl_->Stmt(
            "SELECT s.segment_id, s.file FROM segments s JOIN rounds r ON r.round = s.round "
            "WHERE s.stream = ? AND r.task = (SELECT task FROM rounds WHERE round = ?) "
            "AND (s.file = ? OR substr(s.file, -length(?)) = ?)"));
    same_name.Bind(1, StreamKey(seg.stream));
    same_name.Bind(2, static_cast<int64_t>(seg.round));
    same_name.Bind(3, name);
    same_name.Bind(4, tail);
    same_name.Bind(5, tail);
    HILUMI_ASSIGN_OR_RETURN(const bool clash, same_name.Step());
    if (clash) {
      return AlreadyExistsError("segment " + seg.segment_id + ": an episode named " + name +
                                " of this task and stream is already stored (" + same_name.Text(1) +
                                ", segment " + same_name.Text(0) +
                                "); episode ids must be unique within a task");
    }
  }
  HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(seg.round));
  if (info.phase != Phase::kCollecting && info.phase != Phase::kPaused &&
      info.phase != Phase::kSealing) {
    return FailedPreconditionError("round " + std::to_string(seg.round) + " is " +
                                   std::string(PhaseName(info.phase)) +
                                   ": it takes no more segments");
  }
  HILUMI_ASSIGN_OR_RETURN(LeaseInfo l, impl_->ReadLease(seg.lease_id));
  const uint32_t declared = l.declared;
  if (l.round != seg.round || l.site != seg.site || l.station != seg.station ||
      l.stream != seg.stream) {
    return InvalidArgumentError("segment " + seg.segment_id + " does not match its lease " +
                                seg.lease_id + " (round " + std::to_string(l.round) + ", site " +
                                l.site + ", station " + l.station + ", stream " +
                                std::string(dataset::EpisodeStreamName(l.stream)) + ")");
  }
  uint32_t room = 0;
  std::string limit;
  if (l.state == "open") {
    room = l.frames - l.stored;
    limit = "its open lease covers " + std::to_string(room) + " more";
  } else if (l.state == "returned") {
    room = declared - std::min(declared, l.stored);
    limit = "its returned lease declared " + std::to_string(room) + " more";
  } else {
    // Still no more than the lease covers, and only what the site has free.
    HILUMI_ASSIGN_OR_RETURN(StreamProgress b, impl_->Budget(seg.round, seg.site, seg.stream));
    room = std::min(b.share - std::min(b.share, b.stored + b.reserved),
                    l.frames - std::min(l.frames, l.stored));
    limit = "its lease expired; it and site " + seg.site + " have room for " + std::to_string(room);
  }
  if (seg.frames > room) {
    return ResourceExhaustedError("segment " + seg.segment_id + " has " +
                                  std::to_string(seg.frames) + " frames; " + limit);
  }
  HILUMI_ASSIGN_OR_RETURN(
      auto st, impl_->Stmt("INSERT INTO segments(segment_id, round, stream, site, station, "
                           "lease_id, frames, sha256, file, stored_ns, epoch) "
                           "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  st.Bind(1, seg.segment_id)
      .Bind(2, static_cast<int64_t>(seg.round))
      .Bind(3, StreamKey(seg.stream))
      .Bind(4, seg.site)
      .Bind(5, seg.station)
      .Bind(6, seg.lease_id)
      .Bind(7, static_cast<int64_t>(seg.frames))
      .Bind(8, seg.sha256)
      .Bind(9, seg.file)
      .Bind(10, now_ns)
      .Bind(11, static_cast<int64_t>(impl_->epoch));
  HILUMI_RETURN_IF_ERROR(st.Run());
  HILUMI_ASSIGN_OR_RETURN(auto lease,
                          impl_->Stmt("UPDATE leases SET stored = stored + ? WHERE lease_id=?"));
  HILUMI_RETURN_IF_ERROR(
      lease.Bind(1, static_cast<int64_t>(seg.frames)).Bind(2, seg.lease_id).Run());
  // An open or returned lease's frames move from reserved to stored; an
  // expired lease reserved nothing, so they come out of the free room.
  const int64_t unreserve = l.state == "expired" ? 0 : int64_t{seg.frames};
  HILUMI_RETURN_IF_ERROR(impl_->Adjust(seg.round, seg.site, seg.stream, seg.frames, -unreserve));
  HILUMI_RETURN_IF_ERROR(tx.Commit());
  SegmentOutcome out;
  out.frames_counted = seg.frames;
  out.epoch = impl_->epoch;
  return out;
}

Result<std::vector<SegmentRecord>> Ledger::Segments(uint32_t round, EpisodeStream stream) const {
  HILUMI_ASSIGN_OR_RETURN(auto st,
                          impl_->Stmt("SELECT segment_id, lease_id, site, station, frames, sha256, "
                                      "file FROM segments WHERE round=? AND stream=? ORDER BY "
                                      "segment_id"));
  st.Bind(1, static_cast<int64_t>(round)).Bind(2, StreamKey(stream));
  std::vector<SegmentRecord> out;
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) break;
    SegmentRecord s;
    s.segment_id = st.Text(0);
    s.lease_id = st.Text(1);
    s.round = round;
    s.site = st.Text(2);
    s.station = st.Text(3);
    s.stream = stream;
    s.frames = static_cast<uint32_t>(st.Int(4));
    s.sha256 = st.Text(5);
    s.file = st.Text(6);
    out.push_back(std::move(s));
  }
  return out;
}

Status Ledger::Rebalance(const RebalanceRecord& move) {
  if (move.frames == 0) return InvalidArgumentError("rebalance: 0 frames");
  if (move.from_site == move.to_site) return InvalidArgumentError("rebalance: same site");
  HILUMI_ASSIGN_OR_RETURN(auto tx, sql::Transaction::Begin(impl_->db));
  HILUMI_ASSIGN_OR_RETURN(RoundInfo info, impl_->ReadRound(move.round));
  if (info.phase != Phase::kCollecting && info.phase != Phase::kPaused) {
    return FailedPreconditionError("rebalance: round " + std::to_string(move.round) + " is " +
                                   std::string(PhaseName(info.phase)) +
                                   "; shares move only while it collects or is paused");
  }
  for (const std::string& site : {move.from_site, move.to_site}) {
    if (std::find(info.plan.sites.begin(), info.plan.sites.end(), site) == info.plan.sites.end()) {
      return InvalidArgumentError("rebalance: site " + site + " is not in round " +
                                  std::to_string(move.round));
    }
  }
  HILUMI_ASSIGN_OR_RETURN(StreamProgress from,
                          impl_->Budget(move.round, move.from_site, move.stream));
  const uint32_t unused = from.share - std::min(from.share, from.stored + from.reserved);
  if (move.frames > unused) {
    return FailedPreconditionError("rebalance: site " + move.from_site + " has only " +
                                   std::to_string(unused) + " unused frames");
  }
  HILUMI_ASSIGN_OR_RETURN(auto st, impl_->Stmt("UPDATE shares SET share = share + ? WHERE "
                                               "round=? AND site=? AND stream=?"));
  for (const auto& [site, delta] : {std::pair{move.from_site, -static_cast<int64_t>(move.frames)},
                                    std::pair{move.to_site, static_cast<int64_t>(move.frames)}}) {
    st.Reset();
    st.Bind(1, delta)
        .Bind(2, static_cast<int64_t>(move.round))
        .Bind(3, site)
        .Bind(4, StreamKey(move.stream));
    HILUMI_RETURN_IF_ERROR(st.Run());
    if (impl_->db.Changes() != 1) {
      return FailedPreconditionError("rebalance: round " + std::to_string(move.round) +
                                     " has no shares yet (it has not started)");
    }
  }
  HILUMI_ASSIGN_OR_RETURN(
      auto rec, impl_->Stmt("INSERT INTO rebalances(round, stream, from_site, to_site, "
                            "frames, cause, stamp_ns, epoch) VALUES (?, ?, ?, ?, ?, ?, ?, ?)"));
  rec.Bind(1, static_cast<int64_t>(move.round))
      .Bind(2, StreamKey(move.stream))
      .Bind(3, move.from_site)
      .Bind(4, move.to_site)
      .Bind(5, static_cast<int64_t>(move.frames))
      .Bind(6, move.cause)
      .Bind(7, move.stamp_ns)
      .Bind(8, static_cast<int64_t>(impl_->epoch));
  HILUMI_RETURN_IF_ERROR(rec.Run());
  return tx.Commit();
}

Result<std::vector<RebalanceRecord>> Ledger::Rebalances(uint32_t round) const {
  HILUMI_ASSIGN_OR_RETURN(auto st,
                          impl_->Stmt("SELECT stream, from_site, to_site, frames, cause, stamp_ns "
                                      "FROM rebalances WHERE round=? ORDER BY id"));
  st.Bind(1, static_cast<int64_t>(round));
  std::vector<RebalanceRecord> out;
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) break;
    RebalanceRecord r;
    r.round = round;
    HILUMI_ASSIGN_OR_RETURN(r.stream, dataset::ParseEpisodeStream(st.Text(0)));
    r.from_site = st.Text(1);
    r.to_site = st.Text(2);
    r.frames = static_cast<uint32_t>(st.Int(3));
    r.cause = st.Text(4);
    r.stamp_ns = st.Int(5);
    out.push_back(std::move(r));
  }
  return out;
}

Result<std::vector<std::string>> Ledger::Audit() const {
  HILUMI_ASSIGN_OR_RETURN(
      auto st,
      impl_->Stmt(
          "SELECT s.round, s.site, s.stream, s.share, s.stored, s.reserved, "
          "(SELECT coalesce(sum(frames), 0) FROM segments g WHERE g.round=s.round AND "
          "g.site=s.site AND g.stream=s.stream), "
          "(SELECT coalesce(sum(CASE state WHEN 'open' THEN frames - stored WHEN 'returned' "
          "THEN max(0, declared - stored) ELSE 0 END), 0) FROM leases l WHERE l.round=s.round "
          "AND l.site=s.site AND l.stream=s.stream) "
          "FROM shares s ORDER BY s.round, s.site, s.stream"));
  std::vector<std::string> defects;
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, st.Step());
    if (!row) break;
    const std::string where =
        "round " + std::to_string(st.Int(0)) + " site " + st.Text(1) + " " + st.Text(2) + ": ";
    if (st.Int(4) != st.Int(6)) {
      defects.push_back(where + "stored " + std::to_string(st.Int(4)) + " but its segments hold " +
                        std::to_string(st.Int(6)));
    }
    if (st.Int(5) != st.Int(7)) {
      defects.push_back(where + "reserved " + std::to_string(st.Int(5)) + " but its leases hold " +
                        std::to_string(st.Int(7)));
    }
    if (st.Int(4) + st.Int(5) > st.Int(3)) {
      defects.push_back(where + "stored + reserved " + std::to_string(st.Int(4) + st.Int(5)) +
                        " exceeds the share " + std::to_string(st.Int(3)));
    }
  }
  HILUMI_ASSIGN_OR_RETURN(auto over, impl_->Stmt("SELECT lease_id, stored, frames FROM leases "
                                                 "WHERE stored > frames"));
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, over.Step());
    if (!row) break;
    defects.push_back("lease " + over.Text(0) + ": stored " + std::to_string(over.Int(1)) +
                      " frames, more than the " + std::to_string(over.Int(2)) + " it granted");
  }
  HILUMI_ASSIGN_OR_RETURN(auto leases, impl_->Stmt("SELECT l.lease_id, l.stored, (SELECT "
                                                   "coalesce(sum(frames), 0) FROM segments g "
                                                   "WHERE g.lease_id=l.lease_id) FROM leases l "
                                                   "WHERE l.stored != (SELECT coalesce(sum("
                                                   "frames), 0) FROM segments g WHERE "
                                                   "g.lease_id=l.lease_id)"));
  while (true) {
    HILUMI_ASSIGN_OR_RETURN(const bool row, leases.Step());
    if (!row) break;
    defects.push_back("lease " + leases.Text(0) + ": stored " + std::to_string(leases.Int(1)) +
                      " but its segments hold " + std::to_string(leases.Int(2)));
  }
  return defects;
}

}  // namespace hilumi::coordinator
