// The ledger's budget rules, state machine, idempotency and durability.
#include "hilumi/coordinator/ledger.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <numeric>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/testing/temp_dir.h"

namespace hilumi::coordinator {
namespace {

constexpr int64_t kSecond = 1000000000;
const Actor kAdmin{"admin:test"};

std::string Sha(int n) {
  std::string s = std::to_string(n);
  return std::string(64 - s.size(), 'a') + s;
}

SiteSpec Site(const std::string& name) {
  SiteSpec s;
  s.name = name;
  return s;
}

class LedgerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = hilumi::testing::FreshTempDir("ledger") + "/ledger.db";
    Reopen();
  }

  // Every scenario must leave the running counts equal to what the
  // segments and leases say.
  void TearDown() override {
    if (!ledger_) return;
    auto defects = ledger_->Audit();
    ASSERT_TRUE(defects.ok()) << defects.status().ToString();
    for (const auto& d : *defects) ADD_FAILURE() << d;
  }

  void Reopen() {
    ledger_.reset();
    auto l = Ledger::Open(path_);
    ASSERT_TRUE(l.ok()) << l.status().ToString();
    ledger_ = std::move(*l);
  }

  // Sites a, b (and c) with one station each: a/st1, b/st1, c/st1.
  void AddSites(std::vector<std::string> names) {
    for (const auto& n : names) {
      ASSERT_TRUE(ledger_->AddSite(Site(n), 0).ok());
      ASSERT_TRUE(ledger_->EnrollStation(n + "/st1", n, 0).ok());
      ASSERT_TRUE(ledger_->EnrollStation(n + "/st2", n, 0).ok());
    }
  }

  uint32_t PlanAndStart(uint32_t budget, std::vector<std::string> sites, uint32_t lease = 300,
                        StreamOrder order = StreamOrder::kParallel) {
    RoundPlan p;
    p.task = "stack";
    p.budget = budget;
    p.sites = std::move(sites);
    p.lease_frames = lease;
    p.lease_ttl_ms = 10000;
    p.order = order;
    auto r = ledger_->Plan(p, kAdmin, 1);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_TRUE(ledger_->SetPhase(*r, Phase::kCollecting, "start", kAdmin, 2).ok());
    return *r;
  }

  LeaseInfo Grant(uint32_t round, const std::string& station, EpisodeStream s, uint32_t frames,
                  int64_t now = 10) {
    const std::string site = station.substr(0, station.find('/'));
    auto g = ledger_->Grant({round, site, station, s, frames}, now);
    EXPECT_TRUE(g.ok()) << g.status().ToString();
    return g.ok() ? *g : LeaseInfo{};
  }

  Result<SegmentOutcome> Store(const LeaseInfo& l, uint32_t frames, int id, int64_t now = 20) {
    SegmentRecord s;
    s.segment_id = l.site + "/" + l.station + "/seg" + std::to_string(id);
    s.lease_id = l.lease_id;
    s.round = l.round;
    s.site = l.site;
    s.station = l.station;
    s.stream = l.stream;
    s.frames = frames;
    s.sha256 = Sha(id);
    s.file = "f" + std::to_string(id);
    return ledger_->RecordSegment(s, now);
  }

  std::string path_;
  std::unique_ptr<Ledger> ledger_;
};

TEST(SplitBudget, EqualSharesAndTheRemainderToTheFirstSitesByName) {
  const auto split = SplitBudget(10, {"zurich", "austin", "berlin"});
  ASSERT_EQ(split.size(), 3u);
  EXPECT_EQ(split[0], (std::pair<std::string, uint32_t>{"austin", 4}));
  EXPECT_EQ(split[1], (std::pair<std::string, uint32_t>{"berlin", 3}));
  EXPECT_EQ(split[2], (std::pair<std::string, uint32_t>{"zurich", 3}));
  for (uint32_t b : {3u, 7u, 2500u, 12000u, 12001u}) {
    const auto s = SplitBudget(b, {"c", "a", "b"});
    const uint32_t sum = std::accumulate(s.begin(), s.end(), 0u,
                                         [](uint32_t t, const auto& p) { return t + p.second; });
    EXPECT_EQ(sum, b);
    EXPECT_LE(s.front().second - s.back().second, 1u);
  }
}

TEST_F(LedgerTest, GrantsNeverExceedTheSiteShareOrTheLeaseSize) {
  AddSites({"a", "b"});
  const uint32_t r = PlanAndStart(11, {"a", "b"}, 4);                       // a: 6, b: 5
  EXPECT_EQ(Grant(r, "a/st1", EpisodeStream::kAdvantage, 100).frames, 4u);  // lease size
  EXPECT_EQ(Grant(r, "a/st2", EpisodeStream::kAdvantage, 100).frames, 2u);  // what is left
  const LeaseInfo none = Grant(r, "a/st1", EpisodeStream::kAdvantage, 1);
  EXPECT_EQ(none.frames, 0u);
  EXPECT_TRUE(none.lease_id.empty());
  EXPECT_NE(none.why_none.find("no advantage frames left"), std::string::npos) << none.why_none;
  // Site b and the other stream have their own shares. A grant never leaves a single
  // frame of a share behind (a segment needs 2, so nobody could record it): 3 of 5, not
  // the lease size 4; a lease is at least 2 frames, even when 1 is asked for.
  EXPECT_EQ(Grant(r, "b/st1", EpisodeStream::kAdvantage, 5).frames, 3u);
  EXPECT_EQ(Grant(r, "b/st1", EpisodeStream::kAdvantage, 1).frames, 2u);
  EXPECT_EQ(Grant(r, "b/st1", EpisodeStream::kAdvantage, 1).frames, 0u);
  EXPECT_EQ(Grant(r, "a/st1", EpisodeStream::kPolicy, 3).frames, 3u);
  // A single frame left (a lease of 3 used for 2 and given back): not granted, and said why.
  const LeaseInfo two = Grant(r, "b/st2", EpisodeStream::kPolicy, 2);
  ASSERT_EQ(two.frames, 2u);
  ASSERT_TRUE(Store(two, 2, 7).ok());
  const LeaseInfo rest = Grant(r, "b/st2", EpisodeStream::kPolicy, 5);  // b's policy: 5
  ASSERT_EQ(rest.frames, 3u);
  ASSERT_TRUE(Store(rest, 2, 8).ok());
  ASSERT_TRUE(ledger_->Return(rest.lease_id, "b/st2", 2, kSecond).ok());
  const LeaseInfo single = Grant(r, "b/st1", EpisodeStream::kPolicy, 5);
  EXPECT_EQ(single.frames, 0u);
  EXPECT_NE(single.why_none.find("a single policy frame left"), std::string::npos)
      << single.why_none;
  auto p = ledger_->Progress(r);
  ASSERT_TRUE(p.ok());
  ASSERT_EQ(p->sites.size(), 2u);
  EXPECT_EQ(p->sites[0].advantage.share, 6u);
  EXPECT_EQ(p->sites[0].advantage.reserved, 6u);
  EXPECT_EQ(p->sites[1].advantage.share, 5u);
  EXPECT_EQ(p->sites[1].advantage.reserved, 5u);
  EXPECT_EQ(p->sites[0].policy.reserved, 3u);
}

TEST_F(LedgerTest, NoLeaseOutsideTheSitesCollectionWindowInItsLocalTime) {
  SiteSpec tokyo = Site("tokyo");
  tokyo.utc_offset_min = 9 * 60;
  tokyo.window_start_min = 8 * 60;  // 08:00-18:00 in Tokyo = 23:00-09:00 UTC
  tokyo.window_end_min = 18 * 60;
  ASSERT_TRUE(ledger_->AddSite(tokyo, 0).ok());
  ASSERT_TRUE(ledger_->EnrollStation("tokyo/st1", "tokyo", 0).ok());
  const uint32_t r = PlanAndStart(10, {"tokyo"});
  const int64_t noon_utc = 12 * 3600 * kSecond;  // 21:00 in Tokyo
  const LeaseInfo closed = Grant(r, "tokyo/st1", EpisodeStream::kAdvantage, 5, noon_utc);
  EXPECT_EQ(closed.frames, 0u);
  EXPECT_EQ(closed.why_none, "site tokyo collects 08:00-18:00 local time; it is 21:00 there");
  const int64_t one_utc = 1 * 3600 * kSecond;  // 10:00 in Tokyo
  EXPECT_EQ(Grant(r, "tokyo/st1", EpisodeStream::kAdvantage, 5, one_utc).frames, 5u);
}

TEST_F(LedgerTest, BadLeaseRequestsAreRefusedWithTheReason) {
  AddSites({"a", "b", "c"});
  const uint32_t r = PlanAndStart(10, {"a", "b"});
  auto unenrolled = ledger_->Grant({r, "a", "a/ghost", EpisodeStream::kAdvantage, 5}, 10);
  EXPECT_EQ(unenrolled.status().code(), StatusCode::kNotFound);
  EXPECT_NE(unenrolled.status().message().find("not enrolled"), std::string::npos);
  auto wrong_site = ledger_->Grant({r, "b", "a/st1", EpisodeStream::kAdvantage, 5}, 10);
  EXPECT_EQ(wrong_site.status().code(), StatusCode::kInvalidArgument);
  auto not_in_round = ledger_->Grant({r, "c", "c/st1", EpisodeStream::kAdvantage, 5}, 10);
  EXPECT_EQ(not_in_round.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(not_in_round.status().message().find("does not take part"), std::string::npos);
  auto unknown_round = ledger_->Grant({r + 7, "a", "a/st1", EpisodeStream::kAdvantage, 5}, 10);
  EXPECT_EQ(unknown_round.status().code(), StatusCode::kNotFound);
  auto base = ledger_->Grant({r, "a", "a/st1", EpisodeStream::kBase, 5}, 10);
  EXPECT_EQ(base.status().code(), StatusCode::kInvalidArgument);
  auto zero = ledger_->Grant({r, "a", "a/st1", EpisodeStream::kAdvantage, 0}, 10);
  EXPECT_EQ(zero.status().code(), StatusCode::kInvalidArgument);
}

TEST_F(LedgerTest, SequentialRoundOpensThePolicyStreamOnlyOnceDAIsStoredInFull) {
  AddSites({"a"});
  const uint32_t r = PlanAndStart(5, {"a"}, 300, StreamOrder::kSequential);
  const LeaseInfo closed = Grant(r, "a/st1", EpisodeStream::kPolicy, 5);
  EXPECT_EQ(closed.frames, 0u);
  EXPECT_NE(closed.why_none.find("policy stream opens once"), std::string::npos);
  const LeaseInfo adv = Grant(r, "a/st1", EpisodeStream::kAdvantage, 5);
  ASSERT_EQ(adv.frames, 5u);
  ASSERT_TRUE(Store(adv, 3, 1).ok());
  EXPECT_EQ(Grant(r, "a/st1", EpisodeStream::kPolicy, 5).frames, 0u);  // 3 of 5 stored
  ASSERT_TRUE(Store(adv, 2, 2).ok());
  EXPECT_EQ(Grant(r, "a/st1", EpisodeStream::kPolicy, 5).frames, 5u);
}

TEST_F(LedgerTest, ARoundIsReadyOnlyWithExactlyBFramesInEachStream) {
  AddSites({"a", "b"});
  const uint32_t r = PlanAndStart(7, {"a", "b"});  // a: 4, b: 3
  std::map<EpisodeStream, uint32_t> stored;
  int id = 0;
  auto fill = [&](const char* station, EpisodeStream s) {
    const LeaseInfo l = Grant(r, station, s, 100);
    ASSERT_TRUE(Store(l, l.frames, ++id).ok());
    stored[s] += l.frames;
    EXPECT_EQ(Grant(r, station, s, 1).frames, 0u);  // stored in full: nothing more
  };
  fill("a/st1", EpisodeStream::kAdvantage);
  fill("b/st1", EpisodeStream::kAdvantage);
  fill("a/st1", EpisodeStream::kPolicy);
  ASSERT_TRUE(ledger_->SetPhase(r, Phase::kSealing, "test", kAdmin, 30).ok());
  const Status not_ready = ledger_->SetPhase(r, Phase::kReady, "test", kAdmin, 31);
  EXPECT_EQ(not_ready.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(not_ready.message().find("policy has 4 of 7"), std::string::npos)
      << not_ready.message();
  ASSERT_TRUE(ledger_->SetPhase(r, Phase::kCollecting, "test", kAdmin, 32).ok());
  fill("b/st1", EpisodeStream::kPolicy);
  EXPECT_EQ(stored[EpisodeStream::kAdvantage], 7u);
  EXPECT_EQ(stored[EpisodeStream::kPolicy], 7u);
  auto p = ledger_->Progress(r);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->stored_advantage, 7u);
  EXPECT_EQ(p->stored_policy, 7u);
  ASSERT_TRUE(ledger_->SetPhase(r, Phase::kSealing, "budget full", kAdmin, 40).ok());
  EXPECT_TRUE(ledger_->SetPhase(r, Phase::kReady, "both streams complete", kAdmin, 41).ok());
}

TEST_F(LedgerTest, AnExpiredLeaseGivesItsUnstoredFramesBackToTheSite) {
  AddSites({"a"});
  const uint32_t r = PlanAndStart(10, {"a"});
  const LeaseInfo l = Grant(r, "a/st1", EpisodeStream::kAdvantage, 10, 0);
  ASSERT_TRUE(Store(l, 4, 1).ok());
  EXPECT_EQ(Grant(r, "a/st2", EpisodeStream::kAdvantage, 10).frames, 0u);
  auto none_yet = ledger_->ExpireLeases(9 * kSecond);
  ASSERT_TRUE(none_yet.ok());
  EXPECT_EQ(*none_yet, 0);
  auto expired = ledger_->ExpireLeases(10 * kSecond);  // lease_ttl_ms 10000
  ASSERT_TRUE(expired.ok());
  EXPECT_EQ(*expired, 1);
  EXPECT_EQ(ledger_->Lease(l.lease_id)->state, "expired");
  // The 4 stored frames stay counted; the other 6 can be leased again.
  EXPECT_EQ(Grant(r, "a/st2", EpisodeStream::kAdvantage, 10).frames, 6u);
}

TEST_F(LedgerTest, AReturnedLeaseReservesTheDeclaredFramesUntilTheyAreStored) {
  AddSites({"a"});
  const uint32_t r = PlanAndStart(10, {"a"});
  const LeaseInfo l = Grant(r, "a/st1", EpisodeStream::kAdvantage, 10, 0);
  ASSERT_TRUE(Store(l, 2, 1).ok());
  ASSERT_TRUE(ledger_->Return(l.lease_id, "a/st1", 7, kSecond).ok());  // 5 still uploading
  EXPECT_EQ(Grant(r, "a/st2", EpisodeStream::kAdvantage, 10).frames, 3u);
  auto too_many = Store(l, 6, 2);
  EXPECT_EQ(too_many.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(too_many.status().message().find("declared 5 more"), std::string::npos)
      << too_many.status().message();
  EXPECT_TRUE(Store(l, 5, 3).ok());
  // Returning twice, or for another station, is refused.
  EXPECT_EQ(ledger_->Return(l.lease_id, "a/st1", 7, kSecond).code(),
            StatusCode::kFailedPrecondition);
  const LeaseInfo other = Grant(r, "a/st1", EpisodeStream::kPolicy, 3);
  EXPECT_EQ(ledger_->Return(other.lease_id, "a/st2", 0, kSecond).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(ledger_->Return(other.lease_id, "a/st1", 4, kSecond).code(),
            StatusCode::kInvalidArgument);  // more than granted
}

TEST_F(LedgerTest, ALateSegmentOfAnExpiredLeaseCountsOnlyWhileItsSiteHasRoom) {
  AddSites({"a"});
  const uint32_t r = PlanAndStart(10, {"a"});
  const LeaseInfo first = Grant(r, "a/st1", EpisodeStream::kAdvantage, 10, 0);
  ASSERT_TRUE(ledger_->ExpireLeases(11 * kSecond).ok());
  const LeaseInfo second = Grant(r, "a/st2", EpisodeStream::kAdvantage, 7, 11 * kSecond);
  ASSERT_EQ(second.frames, 7u);
  EXPECT_TRUE(Store(first, 3, 1).ok());  // 10 - 7 reserved = 3 free
  auto over = Store(first, 1, 2);
  EXPECT_EQ(over.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(over.status().message().find("lease expired"), std::string::npos);
  auto p = ledger_->Progress(r);
  EXPECT_EQ(p->sites[0].advantage.stored + p->sites[0].advantage.reserved, 10u);
}

TEST_F(LedgerTest, ALateSegmentOfAnExpiredLeaseIsAlsoBoundedByThatLease) {
  AddSites({"a"});
  const uint32_t r = PlanAndStart(10, {"a"});
  const LeaseInfo small = Grant(r, "a/st1", EpisodeStream::kAdvantage, 2, 0);
  ASSERT_EQ(small.frames, 2u);
  ASSERT_TRUE(ledger_->ExpireLeases(11 * kSecond).ok());
  auto over = Store(small, 3, 1);  // the site has 10 free, the lease covered 2
  EXPECT_EQ(over.status().code(), StatusCode::kResourceExhausted);
  EXPECT_TRUE(Store(small, 2, 2).ok());
}

TEST_F(LedgerTest, OneFileIsStoredUnderOneSegmentIdOnly) {
  AddSites({"a"});
  const uint32_t r = PlanAndStart(40, {"a"});
  const LeaseInfo l = Grant(r, "a/st1", EpisodeStream::kAdvantage, 20);
  SegmentRecord s{"a/seg1", l.lease_id, r,
                  "a",      "a/st1",    EpisodeStream::kAdvantage,
                  6,        Sha(1),     "rounds/1/advantage/a/episode_x.hdf5"};
  ASSERT_TRUE(ledger_->RecordSegment(s, 1).ok());
  s.segment_id = "a/seg2";  // the same file uploaded under a new id
  auto twice = ledger_->RecordSegment(s, 2);
  EXPECT_EQ(twice.status().code(), StatusCode::kAlreadyExists);
  EXPECT_NE(twice.status().message().find("already stored as segment a/seg1"), std::string::npos)
      << twice.status().message();
  // A known id re-sent for another lease is not acknowledged as stored.
  const LeaseInfo other = Grant(r, "a/st1", EpisodeStream::kAdvantage, 5);
  s.segment_id = "a/seg1";
  s.lease_id = other.lease_id;
  EXPECT_EQ(ledger_->RecordSegment(s, 3).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ledger_->Progress(r)->stored_advantage, 6u);
}

TEST_F(LedgerTest, SegmentsAreIdempotentByIdAndAnotherChecksumUnderTheSameIdIsRefused) {
  AddSites({"a"});
  const uint32_t r = PlanAndStart(10, {"a"});
  const LeaseInfo l = Grant(r, "a/st1", EpisodeStream::kAdvantage, 10);
  auto first = Store(l, 4, 1);
  ASSERT_TRUE(first.ok());
  EXPECT_FALSE(first->already_stored);
  auto again = Store(l, 4, 1);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->already_stored);
  EXPECT_EQ(again->frames_counted, 4u);
  EXPECT_EQ(ledger_->Progress(r)->stored_advantage, 4u);  // counted once
  SegmentRecord other;
  other.segment_id = "a/a/st1/seg1";
  other.lease_id = l.lease_id;
  other.round = r;
  other.site = "a";
  other.station = "a/st1";
  other.stream = EpisodeStream::kAdvantage;
  other.frames = 4;
  other.sha256 = Sha(99);
  other.file = "x";
  auto clash = ledger_->RecordSegment(other, 30);
  EXPECT_EQ(clash.status().code(), StatusCode::kAlreadyExists);
  EXPECT_NE(clash.status().message().find("two different files under one segment id"),
            std::string::npos);
  // A segment that does not match its lease is refused.
  other.segment_id = "a/a/st1/seg2";
  other.stream = EpisodeStream::kPolicy;
  EXPECT_EQ(ledger_->RecordSegment(other, 30).status().code(), StatusCode::kInvalidArgument);
}

TEST_F(LedgerTest, PhaseChangesFollowTheStateMachineAndAreRecordedWithCauseAndActor) {
  AddSites({"a"});
  RoundPlan p;
  p.task = "stack";
  p.budget = 4;
  p.sites = {"a"};
  auto r = ledger_->Plan(p, kAdmin, 100);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(ledger_->SetPhase(*r, Phase::kPaused, "x", kAdmin, 101).code(),
            StatusCode::kFailedPrecondition);
  ASSERT_TRUE(ledger_->SetPhase(*r, Phase::kCollecting, "start now", kAdmin, 102).ok());
  ASSERT_TRUE(ledger_->SetPhase(*r, Phase::kPaused, "lunch", Actor{"admin:bob"}, 103).ok());
  EXPECT_EQ(Grant(*r, "a/st1", EpisodeStream::kAdvantage, 2).frames, 0u);  // paused
  ASSERT_TRUE(ledger_->SetPhase(*r, Phase::kCollecting, "resume", kAdmin, 104).ok());
  // Another round cannot collect at the same time.
  auto r2 = ledger_->Plan(p, kAdmin, 105);
  ASSERT_TRUE(r2.ok());
  EXPECT_EQ(ledger_->SetPhase(*r2, Phase::kCollecting, "start", kAdmin, 106).code(),
            StatusCode::kFailedPrecondition);
  ASSERT_TRUE(ledger_->SetPhase(*r, Phase::kAborted, "wrong task", kAdmin, 107).ok());
  EXPECT_EQ(ledger_->SetPhase(*r, Phase::kCollecting, "x", kAdmin, 108).code(),
            StatusCode::kFailedPrecondition);
  EXPECT_TRUE(ledger_->SetPhase(*r2, Phase::kCollecting, "start", kAdmin, 109).ok());

  auto t = ledger_->Transitions(*r);
  ASSERT_TRUE(t.ok());
  ASSERT_EQ(t->size(), 5u);
  EXPECT_EQ((*t)[0].cause, "planned");
  EXPECT_EQ((*t)[2].from, Phase::kCollecting);
  EXPECT_EQ((*t)[2].to, Phase::kPaused);
  EXPECT_EQ((*t)[2].cause, "lunch");
  EXPECT_EQ((*t)[2].actor, "admin:bob");
  EXPECT_EQ((*t)[2].stamp_ns, 103);
  EXPECT_EQ((*t)[2].epoch, ledger_->epoch());
  EXPECT_EQ((*t)[4].to, Phase::kAborted);
}

TEST_F(LedgerTest, PlansThatCannotBeMetAreRefused) {
  AddSites({"a", "b"});
  RoundPlan p;
  p.task = "stack";
  p.budget = 1;
  p.sites = {"a", "b"};
  EXPECT_EQ(ledger_->Plan(p, kAdmin, 1).status().code(), StatusCode::kInvalidArgument);
  p.budget = 3;  // a site would get 1 frame per stream: no segment is that short
  auto short_share = ledger_->Plan(p, kAdmin, 1);
  EXPECT_EQ(short_share.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(short_share.status().message().find("fewer than 2 frames"), std::string::npos)
      << short_share.status().message();
  p.lease_frames = 1;
  p.budget = 10;
  EXPECT_EQ(ledger_->Plan(p, kAdmin, 1).status().code(), StatusCode::kInvalidArgument);
  p.lease_frames = 300;
  p.sites = {"a", "a"};
  EXPECT_EQ(ledger_->Plan(p, kAdmin, 1).status().code(), StatusCode::kInvalidArgument);
  p.sites = {"a", "mars"};
  EXPECT_EQ(ledger_->Plan(p, kAdmin, 1).status().code(), StatusCode::kNotFound);
  p.sites = {};
  EXPECT_EQ(ledger_->Plan(p, kAdmin, 1).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ledger_->AddSite(Site("bad site"), 0).code(), StatusCode::kInvalidArgument);
  for (const char* escape : {"..", "a/b", ".hidden"}) {
    EXPECT_EQ(ledger_->AddSite(Site(escape), 0).code(), StatusCode::kInvalidArgument) << escape;
  }
  SiteSpec empty_window = Site("c");
  empty_window.window_start_min = 8 * 60;
  empty_window.window_end_min = 8 * 60;
  EXPECT_EQ(ledger_->AddSite(empty_window, 0).code(), StatusCode::kInvalidArgument);
  p.sites = {"a", "b"};
  p.lease_ttl_ms = 10000000000000;  // would overflow the expiry in ns
  EXPECT_EQ(ledger_->Plan(p, kAdmin, 1).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ledger_->EnrollStation("x/st9", "nowhere", 0).code(), StatusCode::kNotFound);
}

TEST_F(LedgerTest, RebalancingMovesOnlyUnusedShareWhileCollectingAndIsRecorded) {
  AddSites({"a", "b"});
  const uint32_t r = PlanAndStart(10, {"a", "b"}, 300);  // 5 each
  const LeaseInfo l = Grant(r, "a/st1", EpisodeStream::kPolicy, 3);
  ASSERT_EQ(l.frames, 3u);
  RebalanceRecord move{r, EpisodeStream::kPolicy, "a", "b", 3, "site a idle for 600 s", 50};
  EXPECT_EQ(ledger_->Rebalance(move).code(), StatusCode::kFailedPrecondition);  // 2 unused
  move.frames = 2;
  ASSERT_TRUE(ledger_->Rebalance(move).ok());
  auto p = ledger_->Progress(r);
  EXPECT_EQ(p->sites[0].policy.share, 3u);
  EXPECT_EQ(p->sites[1].policy.share, 7u);
  EXPECT_EQ(Grant(r, "b/st1", EpisodeStream::kPolicy, 100).frames, 7u);
  auto moves = ledger_->Rebalances(r);
  ASSERT_EQ(moves->size(), 1u);
  EXPECT_EQ((*moves)[0].cause, "site a idle for 600 s");
  EXPECT_EQ((*moves)[0].frames, 2u);
  // Shares move only while the round collects or is paused.
  ASSERT_TRUE(ledger_->SetPhase(r, Phase::kAborted, "test", kAdmin, 60).ok());
  move = {r, EpisodeStream::kAdvantage, "a", "b", 1, "late", 70};
  const Status late = ledger_->Rebalance(move);
  EXPECT_EQ(late.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(late.message().find("is aborted"), std::string::npos) << late.message();
}

TEST_F(LedgerTest, ReopeningRaisesTheEpochAndKeepsEverything) {
  AddSites({"a"});
  const uint64_t first = ledger_->epoch();
  const uint32_t r = PlanAndStart(10, {"a"});
  const LeaseInfo l = Grant(r, "a/st1", EpisodeStream::kAdvantage, 6);
  ASSERT_TRUE(Store(l, 2, 1).ok());
  Reopen();
  EXPECT_EQ(ledger_->epoch(), first + 1);
  EXPECT_EQ(ledger_->Round(r)->phase, Phase::kCollecting);
  const LeaseInfo kept = *ledger_->Lease(l.lease_id);
  EXPECT_EQ(kept.state, "open");
  EXPECT_EQ(kept.stored, 2u);
  EXPECT_EQ(kept.epoch, first);
  EXPECT_EQ(Grant(r, "a/st2", EpisodeStream::kAdvantage, 100).frames, 4u);
  EXPECT_EQ(Grant(r, "a/st2", EpisodeStream::kAdvantage, 100).epoch, first + 1);
  EXPECT_TRUE(Store(l, 2, 1)->already_stored);
}

TEST(LedgerOpen, ADamagedOrForeignFileIsRefusedAndNotTouched) {
  const std::string dir = hilumi::testing::FreshTempDir("ledger-bad");
  const std::string garbage = dir + "/garbage.db";
  {
    std::ofstream out(garbage);
    out << std::string(8192, 'x');
  }
  auto bad = Ledger::Open(garbage);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kDataLoss) << bad.status().ToString();

  const std::string foreign = dir + "/foreign.db";
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(foreign.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "CREATE TABLE photos(id INTEGER)", nullptr, nullptr, nullptr),
            SQLITE_OK);
  sqlite3_close(db);
  auto other = Ledger::Open(foreign);
  EXPECT_EQ(other.status().code(), StatusCode::kFailedPrecondition) << other.status().ToString();

  const std::string newer = dir + "/newer.db";
  ASSERT_TRUE(Ledger::Open(newer).ok());
  ASSERT_EQ(sqlite3_open(newer.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "PRAGMA user_version = 99", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  auto future = Ledger::Open(newer);
  EXPECT_EQ(future.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(future.status().message().find("schema version 99"), std::string::npos);

  auto missing_dir = Ledger::Open(dir + "/no/such/dir/ledger.db");
  EXPECT_FALSE(missing_dir.ok());
}

// A child process grants leases and stores segments as fast as it can and is
// SIGKILLed at some moment; the ledger it leaves must open, pass SQLite's
// integrity check, and hold the budget rules: per site, stored + reserved <=
// share, and every lease's stored count equals its segments' frames.
TEST(LedgerDurability, KillDashNineAtAnyMomentLeavesAConsistentLedger) {
  for (int run = 0; run < 3; ++run) {
    SCOPED_TRACE("run " + std::to_string(run));
    const std::string path =
        hilumi::testing::FreshTempDir("ledger-kill-" + std::to_string(run)) + "/ledger.db";
    uint32_t round = 0;
    {
      auto l = Ledger::Open(path);
      ASSERT_TRUE(l.ok());
      for (const char* s : {"a", "b"}) {
        ASSERT_TRUE((*l)->AddSite(Site(s), 0).ok());
        ASSERT_TRUE((*l)->EnrollStation(std::string(s) + "/st1", s, 0).ok());
      }
      RoundPlan p;
      p.task = "stack";
      p.budget = 1000000;
      p.sites = {"a", "b"};
      p.lease_frames = 7;
      round = *(*l)->Plan(p, kAdmin, 1);
      ASSERT_TRUE((*l)->SetPhase(round, Phase::kCollecting, "start", kAdmin, 2).ok());
    }
    const pid_t child = ::fork();
    if (child == 0) {
      auto l = Ledger::Open(path);
      if (!l.ok()) ::_exit(3);
      for (int i = 0;; ++i) {
        const std::string site = i % 2 ? "a" : "b";
        auto g = (*l)->Grant({round, site, site + "/st1", EpisodeStream::kAdvantage, 7}, i);
        if (!g.ok() || g->frames == 0) ::_exit(4);
        SegmentRecord s{site + "/seg" + std::to_string(i),
                        g->lease_id,
                        round,
                        site,
                        site + "/st1",
                        EpisodeStream::kAdvantage,
                        5,
                        Sha(i),
                        "f" + std::to_string(i)};
        if (!(*l)->RecordSegment(s, i).ok()) ::_exit(5);
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(150 + 70 * run));
    ::kill(child, SIGKILL);
    int status = 0;
    ::waitpid(child, &status, 0);
    ASSERT_TRUE(WIFSIGNALED(status)) << "the child stopped by itself: " << WEXITSTATUS(status);

    auto l = Ledger::Open(path);
    ASSERT_TRUE(l.ok()) << l.status().ToString();
    auto p = (*l)->Progress(round);
    ASSERT_TRUE(p.ok());
    uint32_t stored = 0;
    for (const auto& s : p->sites) {
      EXPECT_LE(s.advantage.stored + s.advantage.reserved, s.advantage.share);
      stored += s.advantage.stored;
    }
    EXPECT_GT(stored, 0u);
    auto segs = (*l)->Segments(round, EpisodeStream::kAdvantage);
    ASSERT_TRUE(segs.ok());
    std::map<std::string, uint32_t> per_lease;
    uint32_t sum = 0;
    for (const auto& s : *segs) {
      per_lease[s.lease_id] += s.frames;
      sum += s.frames;
    }
    EXPECT_EQ(sum, stored);
    for (const auto& [lease, frames] : per_lease) EXPECT_EQ((*l)->Lease(lease)->stored, frames);
    auto defects = (*l)->Audit();
    ASSERT_TRUE(defects.ok());
    for (const auto& d : *defects) ADD_FAILURE() << d;
  }
}

}  // namespace
}  // namespace hilumi::coordinator
