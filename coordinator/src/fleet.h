// What the coordinator hears from the fleet, for `round status`, `station list`
// and the dashboard: each station's latest hilumi/station_status and the
// operator cues (hilumi/operator_event) of the last minute.
//
// Bounded: at most `max_stations` stations are tracked (statuses of further
// ones are counted in dropped_statuses(), never stored), at most
// `max_recent` triggers are kept for display, and per site at most
// `max_window_events` triggers of the last minute are counted (beyond it the
// oldest is forgotten and counted in dropped_events()).
//
// Per station, round and stream the coordinator keeps a tally, so a stream's
// or a finished round's figures stay when the station moves on:
//  - recorded: what frames_recorded (a count for the whole round, both
//    streams) grew by while the station said it collected that stream (the
//    first status heard of a station in a round credits its whole count to
//    the stream it names: the split is not announced); a count that goes
//    down (a restarted station) adds nothing;
//  - collecting time: the time between consecutive statuses that both say
//    OBSERVING or RECORDING for that round and stream, each gap counted up
//    to `max_gap`.
// A site's collection time per recorded frame (the paper's ms/frame) is the
// sum of its stations' collecting time over the sum of their recorded
// frames; NaN before any frame. With one operator per station this is the
// operator time per frame. Each station keeps at most `max_tallies` tallies
// (beyond, the lowest round goes). Triggers count for the round and
// stream their station last announced (a station not heard yet: no round;
// such a trigger is listed but counted for no round).
//
// Times are passed in (steady clock), so the logic is tested without waiting.
// Threading: all methods thread-safe.
#ifndef HILUMI_COORDINATOR_FLEET_H_
#define HILUMI_COORDINATOR_FLEET_H_

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "hilumi/status.h"

namespace hilumi::coordinator {

class FleetView {
 public:
  using Clock = std::chrono::steady_clock;

  struct Options {
    size_t max_stations = 4096;
    size_t max_recent = 50;
    size_t max_window_events = 4096;
    size_t max_tallies = 8;  // per station
    // Heard within this (and its instance not gone): online.
    std::chrono::milliseconds online_within{3000};
    // A longer silence between two statuses does not count as collecting time.
    std::chrono::milliseconds max_gap{3000};
  };

  struct Tally {
    uint64_t recorded = 0;
    double collecting_ms = 0;
  };
  using TallyKey = std::pair<uint32_t, msg::Stream>;  // round, stream

  struct StationSeen {
    msg::StationStatus status;
    Clock::time_point heard;
    bool gone = false;  // its instance was disposed or lost its writer
    std::map<TallyKey, Tally> tallies;
  };

  struct SiteLive {
    uint64_t recorded = 0;        // frames recorded, summed over the site's stations
    double collecting_ms = 0;     // their collecting time
    double ms_per_frame = 0;      // collecting_ms / recorded; NaN if nothing is recorded
    double triggers_per_min = 0;  // triggers of this stream in the last minute
    uint32_t online = 0;          // stations online collecting this round and stream
  };

  struct Trigger {
    msg::OperatorEvent event;
    int64_t heard_ns = 0;  // Unix ns, when the coordinator heard it
  };

  FleetView() : FleetView(Options{}) {}
  explicit FleetView(Options options) : options_(options) {}

  void OnStatus(const msg::StationStatus& status, Clock::time_point now);
  void OnGone(const std::string& station_key);
  // Only EVENT_TRIGGER events are kept; the rest are ignored. A policy trigger counts for the
  // policy stream, an advantage trigger for the advantage stream, a manual one for the stream
  // its station's latest status names; each for the round that status names (0 if none).
  void OnEvent(const msg::OperatorEvent& event, Clock::time_point now, int64_t now_ns);

  bool Online(const StationSeen& s, Clock::time_point now) const;
  // By station_key.

  std::map<std::string, StationSeen> Stations() const;
  SiteLive Site(const std::string& site, uint32_t round, msg::Stream stream, Clock::time_point now);
  std::vector<Trigger> RecentTriggers() const;  // newest first

  uint64_t dropped_statuses() const;
  uint64_t dropped_events() const;

 private:
  struct Event {
    Clock::time_point when;
    uint32_t round = 0;
    msg::Stream stream = msg::STREAM_BASE;
  };
  struct Window {
    std::deque<Event> events;
  };
  void Trim(Window& w, Clock::time_point now);

  const Options options_;
  mutable std::mutex mutex_;
  std::map<std::string, StationSeen> stations_;
  std::map<std::string, Window> windows_;  // by site
  std::deque<Trigger> recent_;
  uint64_t dropped_statuses_ = 0;
  uint64_t dropped_events_ = 0;
};

}  // namespace hilumi::coordinator

#endif  // HILUMI_COORDINATOR_FLEET_H_
