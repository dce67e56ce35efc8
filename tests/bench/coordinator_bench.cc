// Ledger throughput (docs/performance.md, "Coordinator"): lease grants per
// second, each a whole transaction on a WAL ledger in a temporary file, with
// a segment record per grant as the other half of a station's traffic.
// Goal (issue 10): >= 10,000 grants per second. The baseline, in the same
// process on the same disk: one bare SQLite transaction (BEGIN IMMEDIATE, one
// INSERT, COMMIT) with the ledger's settings (WAL, synchronous=NORMAL), i.e.
// the least a durable grant can cost.
#include <benchmark/benchmark.h>
#include <sqlite3.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "hilumi/coordinator/ledger.h"

namespace {

namespace co = hilumi::coordinator;
using hilumi::dataset::EpisodeStream;

struct Fixture {
  std::string dir;
  std::unique_ptr<co::Ledger> ledger;
  uint32_t round = 0;
  int sites = 0;

  explicit Fixture(int n_sites) : sites(n_sites) {
    dir = "/tmp/hilumi-ledger-bench-" + std::to_string(::getpid());
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    auto opened = co::Ledger::Open(dir + "/ledger.db");
    if (!opened.ok()) {
      std::fprintf(stderr, "%s\n", opened.status().ToString().c_str());
      std::exit(2);
    }
    ledger = std::move(*opened);
    co::RoundPlan p;
    p.task = "stack";
    p.budget = 2000000000;
    p.lease_frames = 10;
    for (int s = 0; s < sites; ++s) {
      co::SiteSpec site;
      site.name = "site" + std::to_string(s);
      (void)ledger->AddSite(site, 0);
      for (int st = 0; st < 8; ++st) {
        (void)ledger->EnrollStation(site.name + "/st" + std::to_string(st), site.name, 0);
      }
      p.sites.push_back(site.name);
    }
    p.order = co::StreamOrder::kParallel;
    round = *ledger->Plan(p, {"bench"}, 1);
    (void)ledger->SetPhase(round, co::Phase::kCollecting, "bench", {"bench"}, 2);
  }
  ~Fixture() {
    ledger.reset();
    std::filesystem::remove_all(dir);
  }
};

void BM_LeaseGrant(benchmark::State& state) {
  Fixture f(static_cast<int>(state.range(0)));
  int64_t i = 0;
  for (auto _ : state) {
    const std::string site = "site" + std::to_string(i % f.sites);
    auto g = f.ledger->Grant(
        {f.round, site, site + "/st" + std::to_string(i % 8), EpisodeStream::kAdvantage, 10}, i);
    if (!g.ok() || g->frames == 0) state.SkipWithError("grant failed");
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_LeaseGrant)->Arg(1)->Arg(4)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_LeaseGrantAndSegment(benchmark::State& state) {
  Fixture f(4);
  int64_t i = 0;
  for (auto _ : state) {
    const std::string site = "site" + std::to_string(i % f.sites);
    const std::string station = site + "/st" + std::to_string(i % 8);
    auto g = f.ledger->Grant({f.round, site, station, EpisodeStream::kAdvantage, 10}, i);
    co::SegmentRecord s{"seg" + std::to_string(i),
                        g->lease_id,
                        f.round,
                        site,
                        station,
                        EpisodeStream::kAdvantage,
                        10,
                        std::string(64, 'a'),
                        "f" + std::to_string(i)};
    if (!f.ledger->RecordSegment(s, i).ok()) state.SkipWithError("segment failed");
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_LeaseGrantAndSegment)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_BareSqliteTransaction(benchmark::State& state) {
  const std::string dir = "/tmp/hilumi-sqlite-bench-" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  sqlite3* db = nullptr;
  sqlite3_open((dir + "/bare.db").c_str(), &db);
  sqlite3_exec(db,
               "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL; CREATE TABLE t(id INTEGER "
               "PRIMARY KEY, a TEXT, b INTEGER)",
               nullptr, nullptr, nullptr);
  sqlite3_stmt* insert = nullptr;
  sqlite3_prepare_v2(db, "INSERT INTO t(a, b) VALUES ('lease', ?)", -1, &insert, nullptr);
  int64_t i = 0;
  for (auto _ : state) {
    sqlite3_exec(db, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr);
    sqlite3_bind_int64(insert, 1, i++);
    if (sqlite3_step(insert) != SQLITE_DONE) state.SkipWithError("insert failed");
    sqlite3_reset(insert);
    sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr);
  }
  state.SetItemsProcessed(state.iterations());
  sqlite3_finalize(insert);
  sqlite3_close(db);
  std::filesystem::remove_all(dir);
}
BENCHMARK(BM_BareSqliteTransaction)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
