// Operator stations: the HIL-UMI collection loop of one operator and gripper, and a host
// that runs many of them in one process on one DDS participant (`hilumi station`).
//
// Per station, every 1/fps s on the host's one tick thread:
//  1. take a frame from its source (sources.h); an unusable frame is reported (status
//     FAULT with the reason, a warning event) and nothing of it is recorded;
//  2. publish it as msg::Observation on hilumi/observation (sensor profile; optional);
//  3. while recording: append the previous frame to the spool with this frame's pose as
//     its action; the segment ends when the operator marks the subtask done (sealed),
//     at max_segment_frames or when the lease is used up (sealed as truncated); with
//     `action_tail`, it is sealed T - 1 frames later, with the poses of those frames as its
//     action tail (the human goes on moving: the segment's last frames get whole chunks),
//     or sooner if the scene ends, a frame is unusable, the round changes or the host stops;
//     a new segment may start meanwhile;
//  4. otherwise, while the round collects and the station holds a lease with frames left:
//     run the detector of the lease's stream (detectors.h), asking the pool (PoolClient,
//     one per host) and cueing the operator on a trigger: a terminal line, the optional
//     cue command, and an EVENT_TRIGGER on hilumi/operator_event; recording starts at the
//     frame the verdict arrives, and a policy segment takes the frames since its probe's
//     frame from the pre-roll buffer first (`pre_roll_frames`, within the lease).
// A sealed segment is uploaded at once (SegmentSender, one per host) and deleted from the
// spool only after ACK_STORED; a rejected one is kept under <spool>/rejected/. Leases are
// asked for `lease_frames` at a time (LeaseRequest to the coordinator), and given back
// (LeaseReturn with the frames used) when the round stops collecting or the station stops.
//
// Stream choice ("auto"): the advantage stream while the site's D^A share has room (as the
// round state says), then the policy stream; a grant of 0 frames closes a stream for the
// round. Thresholds and model versions come from the round state.
//
// Fencing: the highest coordinator epoch seen is kept; a round state, grant or ack with a
// lower epoch is ignored (and counted), so a stale coordinator cannot steer the station.
//
// Identity: the coordinator knows a station as "<site>/<station>" (its enrolment id): that
// string goes into leases, manifests and the file's station attribute; FrameId.station and
// StationStatus.station carry the short "<station>".
// Threading: Create() builds, Start() runs the tick thread; every method is thread-safe.
#ifndef HILUMI_STATIONS_STATION_H_
#define HILUMI_STATIONS_STATION_H_

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/stations/sources.h"
#include "hilumi/stations/spool.h"
#include "hilumi/status.h"
#include "hilumi/transport/participant.h"

namespace hilumi::stations {

struct StationConfig {
  std::string site;
  std::string station;  // short id, unique within the site; [A-Za-z0-9_.-]
  std::string operator_id = "operator";
  std::string prompt;           // instruction c ("" = the simulator's task prompt)
  std::string stream = "auto";  // auto | advantage | policy
  uint32_t policy_stride = 10;
  uint32_t advantage_stride = 10;
  uint32_t horizon_k = 50;            // K
  uint32_t num_samples = 10;          // N
  uint32_t chunk_length = 20;         // T
  uint32_t lease_frames = 150;        // asked per lease
  uint32_t max_segment_frames = 300;  // a longer segment is sealed as truncated
  // Record the T - 1 poses after a segment's last action as its action tail (not frames:
  // no observation, no budget). Without it the policy index leaves out the last T - 1
  // frames of every segment (docs/reference-models.md).
  bool action_tail = true;
  // A policy segment begins at the frame o_t whose N samples disagreed with the human (the
  // probe), not at the frame the verdict came (T frames or more later, once H_t was seen):
  // the station keeps the last `pre_roll_frames` usable frames of a policy-stream scene and
  // records those from the probe's frame on. 0 = the segment begins at the verdict's frame.
  uint32_t pre_roll_frames = 60;
  uint32_t request_budget_ms = 1000;  // per pool request
  // A pose this far (m) from the previous frame's is a tracking glitch: the frame is not used.
  double max_pose_jump_m = 0.1;
  std::string cue_command;  // run (sh -c) on every trigger; "" = none
  bool publish_observations = true;
  // The frame source: "sim" (SimSourceOptions), "replay" (replay_path) or "capture"
  // (two VideoCapture cameras and the UDP tracker: CaptureSourceOptions).
  std::string source = "sim";
  SimSourceOptions sim;
  std::string replay_path;
  CaptureSourceOptions capture;
  // A source of the caller's own (tests, programs embedding the library); set, it is used
  // instead of `source`.
  std::function<Result<std::unique_ptr<FrameSource>>()> make_source;
  SpoolOptions spool;
};
Status ValidateStationConfig(const StationConfig& config);

struct HostOptions {
  std::string host_id = "stations";  // pool and lease client id (ValidateEndpointId)
  std::string coordinator_id = "coordinator";
  double fps = 30.0;
  uint32_t status_every_ms = 1000;
  // On Stop(): how long to keep uploading sealed segments before leaving them in the spool.
  uint32_t drain_ms = 10000;
  // Called with (station key, event kind, message) for every cue and operator event, on the
  // tick thread (must not block): how `hilumi station` shows them. null = not shown.
  std::function<void(const std::string&, msg::OperatorEventKind, const std::string&)> on_event;
};

// What one station is doing (for the terminal line, tests, and StationStatus).
struct StationView {
  std::string key;     // "<site>/<station>"
  std::string source;  // what its frame source is (FrameSource::Describe)
  std::string state;   // idle | observing | recording | uploading | fault
  std::string detail;
  uint32_t round = 0;
  std::string stream;  // advantage | policy | ""
  double tau_p = 0, tau_a = 0;
  double last_es = 0, last_advantage = 0;  // NaN before the first
  uint32_t lease_left = 0;
  uint64_t frames = 0;           // frames taken from the source
  uint64_t frames_bad = 0;       // unusable frames (not recorded)
  uint64_t frames_recorded = 0;  // into segments, this process
  uint64_t frames_spooled = 0;   // sealed or recording, not acknowledged
  uint64_t frames_acked = 0;     // acknowledged and counted, this process
  uint64_t triggers = 0;
  uint64_t segments_sealed = 0, segments_acked = 0, segments_rejected = 0;
  uint64_t uploads_pending = 0;    // sealed, not acknowledged yet
  uint64_t segments_unsealed = 0;  // whose seal failed (frames in the log), sealed again
  uint64_t requests_failed = 0;
};

struct HostStats {
  uint64_t ticks = 0;
  uint64_t late_ticks = 0;      // a tick that started over one period late
  uint64_t frames_dropped = 0;  // frames skipped because the host fell behind
  uint64_t stale_ignored = 0;   // round states, grants, acks of an older epoch
  uint64_t max_epoch = 0;
  double mean_tick_ms = 0;  // over the last second, all stations
  double measured_fps = 0;
};

class StationHost {
 public:
  // Opens every station's spool (recovering what a crash left: docs/station.md) and joins
  // the topics. `participant` must outlive the host.
  static Result<std::unique_ptr<StationHost>> Create(transport::Participant& participant,
                                                     HostOptions options,
                                                     std::vector<StationConfig> stations);
  ~StationHost();
  StationHost(const StationHost&) = delete;
  StationHost& operator=(const StationHost&) = delete;

  void Start();
  // Stops the tick: open segments are sealed (truncated), leases given back, and uploads
  // go on for up to drain_ms. Idempotent; the destructor calls it.
  void Stop();

  // The operator marks the current subtask done at station `key` ("<site>/<station>"), as
  // the done button of a tracker does (the terminal's Enter key in `hilumi station`); the
  // segment being recorded ends at the next frame. NOT_FOUND for an unknown key.
  Status MarkDone(const std::string& key);

  // One view per station, each as its last frame step left it: state and counters are of
  // the same moment (a segment sealed by a frame is never shown with the state before it).
  std::vector<StationView> Views() const;
  HostStats stats() const;
  // Whether every sealed segment was acknowledged (nothing waits in any spool).
  bool Drained() const;

  class Impl;

 private:
  explicit StationHost(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<Impl> impl_;
};

}  // namespace hilumi::stations

#endif  // HILUMI_STATIONS_STATION_H_
