// FleetView: what the coordinator makes of station statuses and operator cues,
// with the times passed in.
#include "fleet.h"

#include <gtest/gtest.h>

#include <cmath>

namespace hilumi::coordinator {
namespace {

using namespace std::chrono_literals;
using Clock = FleetView::Clock;

msg::StationStatus Status(const std::string& site, const std::string& station,
                          msg::StationState state, uint32_t round, msg::Stream stream,
                          uint64_t recorded) {
  msg::StationStatus s;
  s.station_key(site + "/" + station);
  s.site(site);
  s.station(station);
  s.state(state);
  s.round(round);
  s.stream(stream);
  s.frames_recorded(recorded);
  return s;
}

msg::OperatorEvent Trigger(const std::string& site, const std::string& station,
                           msg::TriggerKind kind) {
  msg::OperatorEvent e;
  e.kind(msg::EVENT_TRIGGER);
  e.id().site(site);
  e.id().station(station);
  e.trigger().kind(kind);
  return e;
}

TEST(FleetView, CollectingTimeCountsOnlyShortGapsBetweenCollectingStatusesAndEachRoundKeepsItsOwn) {
  FleetView f;
  const Clock::time_point t0 = Clock::now();
  f.OnStatus(Status("a", "s1", msg::STATION_OBSERVING, 1, msg::STREAM_POLICY, 0), t0);
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 30), t0 + 1s);
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 60), t0 + 2s);
  // A 10 s silence (beyond max_gap 3 s) and an idle spell do not count.
  f.OnStatus(Status("a", "s1", msg::STATION_OBSERVING, 1, msg::STREAM_POLICY, 60), t0 + 12s);
  f.OnStatus(Status("a", "s1", msg::STATION_IDLE, 1, msg::STREAM_POLICY, 60), t0 + 13s);
  f.OnStatus(Status("a", "s1", msg::STATION_OBSERVING, 1, msg::STREAM_POLICY, 60), t0 + 14s);
  // A second station of the site adds its time and frames.
  f.OnStatus(Status("a", "s2", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 0), t0 + 12s);
  f.OnStatus(Status("a", "s2", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 40), t0 + 14s);
  FleetView::SiteLive l = f.Site("a", 1, msg::STREAM_POLICY, t0 + 14s);
  EXPECT_EQ(l.recorded, 100u);
  EXPECT_DOUBLE_EQ(l.collecting_ms, 2000 + 2000);  // s1: 0->1->2 s; s2: 12->14 s
  EXPECT_DOUBLE_EQ(l.ms_per_frame, 40.0);
  EXPECT_EQ(l.online, 2u);
  // Nothing for the other stream or round, and ms/frame is NaN without frames.
  FleetView::SiteLive other = f.Site("a", 1, msg::STREAM_ADVANTAGE, t0 + 14s);
  EXPECT_EQ(other.recorded, 0u);
  EXPECT_TRUE(std::isnan(other.ms_per_frame));
  EXPECT_EQ(f.Site("a", 2, msg::STREAM_POLICY, t0 + 14s).online, 0u);
  // The stations move on to round 2: round 1's figures stay, round 2 starts from nothing.
  f.OnStatus(Status("a", "s1", msg::STATION_OBSERVING, 2, msg::STREAM_POLICY, 0), t0 + 15s);
  f.OnStatus(Status("a", "s2", msg::STATION_OBSERVING, 2, msg::STREAM_POLICY, 0), t0 + 15s);
  l = f.Site("a", 1, msg::STREAM_POLICY, t0 + 15s);
  EXPECT_EQ(l.recorded, 100u);
  EXPECT_DOUBLE_EQ(l.collecting_ms, 4000);
  EXPECT_EQ(l.online, 0u);  // nobody collects for round 1 any more
  FleetView::SiteLive r2 = f.Site("a", 2, msg::STREAM_POLICY, t0 + 15s);
  EXPECT_EQ(r2.recorded, 0u);
  EXPECT_DOUBLE_EQ(r2.collecting_ms, 0);
  EXPECT_EQ(r2.online, 2u);
}

// frames_recorded counts the whole round; a station that goes from the
// advantage stream to the policy stream (a sequential round) keeps what it
// recorded for each apart, and a count that goes down (a restart) adds nothing.
TEST(FleetView, EachStreamOfARoundKeepsWhatWasRecordedForIt) {
  FleetView f;
  const Clock::time_point t0 = Clock::now();
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_ADVANTAGE, 0), t0);
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_ADVANTAGE, 50), t0 + 2s);
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 50), t0 + 3s);
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 80), t0 + 4s);
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 10), t0 + 5s);
  f.OnStatus(Status("a", "s1", msg::STATION_RECORDING, 1, msg::STREAM_POLICY, 20), t0 + 6s);
  const FleetView::SiteLive adv = f.Site("a", 1, msg::STREAM_ADVANTAGE, t0 + 6s);
  const FleetView::SiteLive pol = f.Site("a", 1, msg::STREAM_POLICY, t0 + 6s);
  EXPECT_EQ(adv.recorded, 50u);
  EXPECT_DOUBLE_EQ(adv.collecting_ms, 2000);
  EXPECT_DOUBLE_EQ(adv.ms_per_frame, 40);
  EXPECT_EQ(adv.online, 0u);
  EXPECT_EQ(pol.recorded, 30u + 10u);  // 50 -> 80, then 10 (down: nothing) -> 20
  EXPECT_DOUBLE_EQ(pol.collecting_ms, 3000);
  EXPECT_EQ(pol.online, 1u);
}

TEST(FleetView, AStationIsOnlineUntilSilentForThreeSecondsOrItsInstanceIsGone) {
  FleetView f;
  const Clock::time_point t0 = Clock::now();
  f.OnStatus(Status("a", "s1", msg::STATION_OBSERVING, 1, msg::STREAM_POLICY, 0), t0);
  f.OnStatus(Status("a", "s2", msg::STATION_OBSERVING, 1, msg::STREAM_POLICY, 0), t0);
  const auto seen = f.Stations();
  EXPECT_TRUE(f.Online(seen.at("a/s1"), t0 + 3s));
  EXPECT_FALSE(f.Online(seen.at("a/s1"), t0 + 3001ms));
  f.OnGone("a/s2");
  EXPECT_FALSE(f.Online(f.Stations().at("a/s2"), t0 + 1s));
  EXPECT_EQ(f.Site("a", 1, msg::STREAM_POLICY, t0 + 1s).online, 1u);
  // Heard again: online again.
  f.OnStatus(Status("a", "s2", msg::STATION_OBSERVING, 1, msg::STREAM_POLICY, 0), t0 + 2s);
  EXPECT_TRUE(f.Online(f.Stations().at("a/s2"), t0 + 2s));
}

TEST(FleetView,
     TriggersPerMinuteCountTheLastMinutePerRoundAndStreamAndManualOnesGoToTheStationsStream) {
  FleetView f;
  const Clock::time_point t0 = Clock::now();
  f.OnStatus(Status("a", "s1", msg::STATION_OBSERVING, 1, msg::STREAM_ADVANTAGE, 0), t0);
  f.OnEvent(Trigger("a", "s1", msg::TRIGGER_POLICY), t0, 1);
  f.OnEvent(Trigger("a", "s1", msg::TRIGGER_POLICY), t0 + 30s, 2);
  f.OnEvent(Trigger("a", "s1", msg::TRIGGER_ADVANTAGE), t0 + 30s, 3);
  f.OnEvent(Trigger("a", "s1", msg::TRIGGER_MANUAL), t0 + 40s, 4);
  f.OnEvent(Trigger("b", "s1", msg::TRIGGER_POLICY), t0 + 40s, 5);
  msg::OperatorEvent not_a_trigger = Trigger("a", "s1", msg::TRIGGER_POLICY);
  not_a_trigger.kind(msg::EVENT_SEGMENT_STARTED);
  f.OnEvent(not_a_trigger, t0 + 40s, 6);
  EXPECT_EQ(f.Site("a", 1, msg::STREAM_POLICY, t0 + 50s).triggers_per_min, 2);
  EXPECT_EQ(f.Site("a", 1, msg::STREAM_ADVANTAGE, t0 + 50s).triggers_per_min, 2);
  EXPECT_EQ(f.Site("a", 2, msg::STREAM_POLICY, t0 + 50s).triggers_per_min, 0);  // round 1's
  // A minute after the first, it has left the window.
  EXPECT_EQ(f.Site("a", 1, msg::STREAM_POLICY, t0 + 61s).triggers_per_min, 1);
  const auto recent = f.RecentTriggers();
  ASSERT_EQ(recent.size(), 5u);
  EXPECT_EQ(recent.front().heard_ns, 5);  // newest first
  EXPECT_EQ(recent.back().heard_ns, 1);
}

TEST(FleetView, EveryTableIsBoundedAndWhatDidNotFitIsCounted) {
  FleetView::Options o;
  o.max_stations = 2;
  o.max_recent = 3;
  o.max_window_events = 4;
  FleetView f(o);
  const Clock::time_point t0 = Clock::now();
  for (const char* st : {"s1", "s2", "s3", "s4"}) {
    f.OnStatus(Status("a", st, msg::STATION_OBSERVING, 1, msg::STREAM_POLICY, 0), t0);
  }
  EXPECT_EQ(f.Stations().size(), 2u);
  EXPECT_EQ(f.dropped_statuses(), 2u);
  for (int i = 0; i < 6; ++i) f.OnEvent(Trigger("a", "s1", msg::TRIGGER_POLICY), t0, i);
  EXPECT_EQ(f.RecentTriggers().size(), 3u);
  EXPECT_EQ(f.Site("a", 1, msg::STREAM_POLICY, t0).triggers_per_min, 4);
  EXPECT_EQ(f.dropped_events(), 2u);
  // Sites are bounded like stations.
  f.OnEvent(Trigger("b", "s1", msg::TRIGGER_POLICY), t0, 7);
  f.OnEvent(Trigger("c", "s1", msg::TRIGGER_POLICY), t0, 8);
  EXPECT_EQ(f.dropped_events(), 3u);
}

}  // namespace
}  // namespace hilumi::coordinator
