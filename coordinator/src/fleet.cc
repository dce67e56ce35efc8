#include "fleet.h"

#include <cmath>
#include <limits>

namespace hilumi::coordinator {

namespace {

bool Collecting(const msg::StationStatus& s) {
  return s.state() == msg::STATION_OBSERVING || s.state() == msg::STATION_RECORDING;
}

}  // namespace

void FleetView::OnStatus(const msg::StationStatus& status, Clock::time_point now) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = stations_.find(status.station_key());
  const TallyKey key{status.round(), status.stream()};
  if (it == stations_.end()) {
    if (stations_.size() >= options_.max_stations) {
      ++dropped_statuses_;
      return;
    }
    StationSeen seen{status, now, false, {}};
    seen.tallies[key].recorded = status.frames_recorded();
    stations_.emplace(status.station_key(), std::move(seen));
    return;
  }
  StationSeen& s = it->second;
  const msg::StationStatus& last = s.status;
  Tally& t = s.tallies[key];
  if (last.round() != status.round()) {
    t.recorded += status.frames_recorded();  // the new round's count starts
  } else if (status.frames_recorded() > last.frames_recorded()) {
    t.recorded += status.frames_recorded() - last.frames_recorded();
  }
  if (!s.gone && last.round() == status.round() && last.stream() == status.stream() &&
      Collecting(last) && Collecting(status) && now > s.heard &&
      now - s.heard <= options_.max_gap) {
    t.collecting_ms += std::chrono::duration<double, std::milli>(now - s.heard).count();
  }
  while (s.tallies.size() > options_.max_tallies) {
    s.tallies.erase(s.tallies.begin());  // the oldest round
  }
  s.status = status;
  s.heard = now;
  s.gone = false;
}

void FleetView::OnGone(const std::string& station_key) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = stations_.find(station_key);
  if (it != stations_.end()) it->second.gone = true;
}

void FleetView::OnEvent(const msg::OperatorEvent& event, Clock::time_point now, int64_t now_ns) {
  if (event.kind() != msg::EVENT_TRIGGER) return;
  std::lock_guard<std::mutex> lock(mutex_);
  msg::Stream stream = msg::STREAM_BASE;  // counted for no stream
  uint32_t round = 0;
  auto station = stations_.find(event.id().site() + "/" + event.id().station());
  if (station != stations_.end()) {
    stream = station->second.status.stream();
    round = station->second.status.round();
  }
  if (event.trigger().kind() == msg::TRIGGER_POLICY) {
    stream = msg::STREAM_POLICY;
  } else if (event.trigger().kind() == msg::TRIGGER_ADVANTAGE) {
    stream = msg::STREAM_ADVANTAGE;
  }
  auto w = windows_.find(event.id().site());
  if (w == windows_.end()) {
    if (windows_.size() >= options_.max_stations) {
      ++dropped_events_;
      return;
    }
    w = windows_.emplace(event.id().site(), Window{}).first;
  }
  Trim(w->second, now);
  if (w->second.events.size() >= options_.max_window_events) {
    w->second.events.pop_front();
    ++dropped_events_;
  }
  w->second.events.push_back(Event{now, round, stream});
  recent_.push_front(Trigger{event, now_ns});
  while (recent_.size() > options_.max_recent) recent_.pop_back();
}

void FleetView::Trim(Window& w, Clock::time_point now) {
  while (!w.events.empty() && now - w.events.front().when > std::chrono::minutes(1)) {
    w.events.pop_front();
  }
}

bool FleetView::Online(const StationSeen& s, Clock::time_point now) const {
  return !s.gone && now - s.heard <= options_.online_within;
}

std::map<std::string, FleetView::StationSeen> FleetView::Stations() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stations_;
}

FleetView::SiteLive FleetView::Site(const std::string& site, uint32_t round, msg::Stream stream,
                                    Clock::time_point now) {
  std::lock_guard<std::mutex> lock(mutex_);
  SiteLive out;
  for (const auto& [key, s] : stations_) {
    if (s.status.site() != site) continue;
    if (auto t = s.tallies.find(TallyKey{round, stream}); t != s.tallies.end()) {
      out.recorded += t->second.recorded;
      out.collecting_ms += t->second.collecting_ms;
    }
    if (s.status.round() == round && s.status.stream() == stream && Online(s, now)) ++out.online;
  }
  out.ms_per_frame = out.recorded > 0 ? out.collecting_ms / static_cast<double>(out.recorded)
                                      : std::numeric_limits<double>::quiet_NaN();
  auto w = windows_.find(site);
  if (w != windows_.end()) {
    Trim(w->second, now);
    for (const Event& e : w->second.events) {
      if (e.round == round && e.stream == stream) out.triggers_per_min += 1;
    }
  }
  return out;
}

std::vector<FleetView::Trigger> FleetView::RecentTriggers() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return {recent_.begin(), recent_.end()};
}

uint64_t FleetView::dropped_statuses() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_statuses_;
}

uint64_t FleetView::dropped_events() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_events_;
}

}  // namespace hilumi::coordinator
