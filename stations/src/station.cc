#include "hilumi/stations/station.h"

#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <thread>

#include "hilumi/coordination.h"
#include "hilumi/inference.h"
#include "hilumi/inference/observation.h"
#include "hilumi/inference/pool_client.h"
#include "hilumi/math/advantage.h"
#include "hilumi/models/episode_scoring.h"
#include "hilumi/sim/world.h"
#include "hilumi/stations/detectors.h"
#include "hilumi/status.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/segment_transfer.h"
#include "hilumi/transport/topics.h"

extern char** environ;

namespace hilumi::stations {
namespace {

namespace fs = std::filesystem;
namespace topics = transport::topics;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr size_t kMaxCueProcesses = 4;

const char* StreamName(msg::Stream s) {
  return s == msg::STREAM_ADVANTAGE ? "advantage" : s == msg::STREAM_POLICY ? "policy" : "base";
}

bool ValidId(const std::string& s) {
  if (s.empty() || s.size() > 64) return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '-')) {
      return false;
    }
  }
  return true;
}

msg::TriggerInfo TriggerMsg(const dataset::TriggerRecord& t) {
  msg::TriggerInfo out;
  out.kind(t.kind == "policy_ood"  ? msg::TRIGGER_POLICY
           : t.kind == "advantage" ? msg::TRIGGER_ADVANTAGE
           : t.kind == "manual"    ? msg::TRIGGER_MANUAL
                                   : msg::TRIGGER_NONE);
  out.score(t.score);
  out.threshold(t.threshold);
  out.frame(t.frame);
  return out;
}

Result<math::Chunk> ChunkFromMsg(const msg::ActionChunk& c, size_t n) {
  math::Chunk out;
  out.reserve(c.actions().size());
  for (size_t k = 0; k < c.actions().size(); ++k) {
    const msg::ActionPose& p = c.actions()[k];
    HILUMI_ASSIGN_OR_RETURN(
        math::Action a,
        math::MakeAction(Eigen::Vector3d(p.position().x(), p.position().y(), p.position().z()),
                         Eigen::Quaterniond(p.orientation().w(), p.orientation().x(),
                                            p.orientation().y(), p.orientation().z()),
                         p.gripper(),
                         "samples[" + std::to_string(n) + "][" + std::to_string(k) + "]"));
    out.push_back(a);
  }
  return out;
}

// Frame t of a station's episode as the observation it publishes and asks the pool about.
std::shared_ptr<const msg::Observation> MakeObservation(const StationConfig& cfg,
                                                        const std::string& episode, uint64_t t,
                                                        const std::string& task,
                                                        const CapturedFrame& f, int64_t now_ns) {
  auto o = std::make_shared<msg::Observation>();
  o->id().site(cfg.site);
  o->id().station(cfg.station);
  o->id().episode(episode);
  o->id().frame(t);
  o->task(task);
  o->capture_ns(now_ns);
  o->pose_ns(now_ns);
  for (auto [img, bytes, name] :
       {std::tuple{&o->wrist(), &f.wrist, "wrist"}, std::tuple{&o->third(), &f.third, "third"}}) {
    img->camera(name);
    img->encoding("jpeg");
    img->width(static_cast<uint32_t>(f.width));
    img->height(static_cast<uint32_t>(f.height));
    img->data(*bytes);
  }
  o->state(inference::PoseToMsg(f.pose));
  return o;
}

struct Lease {
  std::string id;
  uint32_t round = 0;
  msg::Stream stream = msg::STREAM_POLICY;
  uint32_t granted = 0;
  uint32_t used = 0;  // frames appended to segments under it
  int64_t expires_ns = 0;
  uint32_t left() const { return granted > used ? granted - used : 0; }
};

SpoolFrame ToSpoolFrame(const CapturedFrame& f, uint64_t t, double ts) {
  SpoolFrame sf;
  sf.frame_id = static_cast<int64_t>(t);
  sf.timestamp = ts;
  sf.qpos = f.pose;
  sf.wrist = f.wrist;
  sf.third = f.third;
  return sf;
}

// A source's problem without the " for N ms" of its age ("tracker silent for 130 ms" ->
// "tracker silent"), so that a lasting problem reads the same from frame to frame.
std::string WithoutAge(const std::string& problem) {
  const size_t at = problem.rfind(" for ");
  if (at == std::string::npos || problem.size() < at + 8 ||
      problem.compare(problem.size() - 3, 3, " ms") != 0) {
    return problem;
  }
  const std::string digits = problem.substr(at + 5, problem.size() - 3 - at - 5);
  if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) {
    return problem;
  }
  return problem.substr(0, at);
}

struct Upload {
  SealedSegment segment;
  bool in_flight = false;
  Clock::time_point retry_at{};
};

}  // namespace

Status ValidateStationConfig(const StationConfig& c) {
  if (!ValidId(c.site))
    return InvalidArgumentError("site '" + c.site + "': 1..64 of [A-Za-z0-9_.-]");
  if (!ValidId(c.station)) {
    return InvalidArgumentError("station '" + c.station + "': 1..64 of [A-Za-z0-9_.-]");
  }
  if (c.stream != "auto" && c.stream != "advantage" && c.stream != "policy") {
    return InvalidArgumentError("stream '" + c.stream + "': expected auto, advantage or policy");
  }
  PolicyDetector::Options p;
  p.stride = c.policy_stride;
  p.chunk_length = c.chunk_length;
  p.samples = c.num_samples;
  HILUMI_RETURN_IF_ERROR(PolicyDetector::Validate(p));
  HILUMI_RETURN_IF_ERROR(AdvantageDetector::Validate({c.advantage_stride, c.horizon_k, 0.0}));
  if (c.lease_frames == 0) return InvalidArgumentError("lease_frames must be >= 1");
  if (c.max_segment_frames < 2) return InvalidArgumentError("max_segment_frames must be >= 2");
  if (c.pre_roll_frames > 1000) return InvalidArgumentError("pre_roll_frames must be 0..1000");
  if (!(c.max_pose_jump_m > 0)) return InvalidArgumentError("max_pose_jump_m must be > 0");
  if (c.request_budget_ms < 10 || c.request_budget_ms > 60000) {
    return InvalidArgumentError("request_budget_ms must be 10..60000");
  }
  if (c.source == "sim") return ValidateSimSourceOptions(c.sim);
  if (c.source == "replay") {
    if (c.replay_path.empty()) return InvalidArgumentError("source replay needs replay_path");
    return Status::Ok();
  }
  if (c.make_source) return Status::Ok();
  if (c.source == "capture") {
    if (c.capture.wrist_camera.empty() || c.capture.third_camera.empty()) {
      return InvalidArgumentError("source capture needs capture.wrist_camera and third_camera");
    }
    return Status::Ok();
  }
  return InvalidArgumentError("source '" + c.source + "': expected sim, replay or capture");
}

class StationHost::Impl : public std::enable_shared_from_this<StationHost::Impl> {
 public:
  struct Run;

  Impl(transport::Participant& p, HostOptions o) : participant_(p), options_(std::move(o)) {}
  ~Impl() { StopAll(); }

  Status Init(std::vector<StationConfig> configs);
  void Start();
  void StopAll();
  std::vector<StationView> Views() const;
  Status MarkDone(const std::string& key);
  HostStats stats() const {
    std::lock_guard<std::mutex> lock(stats_mu_);
    return stats_;
  }
  bool Drained() const;

 private:
  void TickLoop();
  void Step(Run& r, int64_t now_ns);
  void DrainInbox(Run& r);
  void OnRoundState(const msg::RoundState& s);
  std::optional<msg::RoundState> CurrentRound() const;
  bool FreshEpoch(uint64_t epoch);

  void HandleFrame(Run& r, CapturedFrame f, const std::optional<msg::RoundState>& round,
                   int64_t now_ns);
  void RunDetectors(Run& r, const CapturedFrame& f,
                    const std::shared_ptr<const msg::Observation>& obs,
                    const msg::RoundState& round, int64_t now_ns);
  // Starts a segment at this frame, or, with `from` < r.t, at frame `from` with the frames
  // before this one taken from the pre-roll buffer (as far as it and the lease reach);
  // `pose` is this frame's pose, the last pre-roll frame's action.
  void StartRecording(Run& r, const dataset::TriggerRecord& trigger, const msg::RoundState& round,
                      uint64_t from, const dataset::PoseVector& pose);
  // Ends the segment's frames. With `with_tail` (and action_tail on), the writer moves to
  // r.tail_rec to take its action tail, and is sealed later; else it is sealed now.
  void FinishRecording(Run& r, bool truncated, const std::string& why, bool with_tail = false);
  void SealTail(Run& r);
  void SealWriter(Run& r, std::unique_ptr<SpoolWriter> w, bool truncated, const std::string& why);
  void AskLease(Run& r, const msg::RoundState& round, msg::Stream stream);
  void ReturnLease(Run& r);
  void SendUploads(Run& r);
  // A segment sealed in the spool: counted, announced and queued for upload.
  void Sealed(Run& r, SealedSegment sealed, const std::string& note);
  void RetrySeals(Run& r);
  void OnAck(Run& r, const std::string& segment_id, Result<msg::SegmentAck> ack);
  void Event(Run& r, msg::OperatorEventKind kind, const std::string& message,
             const dataset::TriggerRecord* trigger = nullptr);
  // Starts the station's cue command (if any) for trigger `t`.
  void Cue(Run& r, const dataset::TriggerRecord& t);
  void PublishStatus(Run& r, int64_t now_ns);
  void SetState(Run& r, msg::StationState s, std::string detail);
  void Post(size_t index, std::function<void(Run&)> fn);

  transport::Participant& participant_;
  HostOptions options_;
  std::shared_ptr<inference::ServerDirectory> directory_;
  std::unique_ptr<inference::PoolClient> pool_;
  std::unique_ptr<transport::Requester<msg::LeaseRequest, msg::LeaseGrant>> leases_;
  std::unique_ptr<transport::SegmentSender> sender_;
  std::unique_ptr<transport::Publisher<msg::Observation>> observations_;
  std::unique_ptr<transport::Publisher<msg::HumanAction>> actions_;
  std::unique_ptr<transport::Publisher<msg::StationStatus>> statuses_;
  std::unique_ptr<transport::Publisher<msg::OperatorEvent>> events_;
  std::unique_ptr<transport::Publisher<msg::LeaseReturn>> returns_;
  std::unique_ptr<transport::Subscriber<msg::RoundState>> round_sub_;

  mutable std::mutex round_mu_;
  std::optional<msg::RoundState> round_;
  std::atomic<uint64_t> max_epoch_{0};

  std::vector<std::unique_ptr<Run>> runs_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  bool started_ = false, stopped_ = false;
  std::mutex stop_mu_;
  std::vector<pid_t> cue_children_;

  mutable std::mutex stats_mu_;
  HostStats stats_;
};

struct StationHost::Impl::Run {
  size_t index = 0;
  StationConfig cfg;
  std::string key;     // "<site>/<station>"
  std::string prompt;  // instruction c
  std::unique_ptr<Spool> spool;
  std::unique_ptr<FrameSource> source;
  std::unique_ptr<PolicyDetector> policy;
  std::unique_ptr<AdvantageDetector> advantage;
  std::string boot;  // 8 hex digits, new per process start: episode ids never repeat
  uint64_t episode_n = 0;
  uint64_t t = 0;              // frame index in the episode
  bool operator_done = false;  // MarkDone() since the last frame
  // An advantage verdict that came between frames: recording starts at the next frame.
  std::optional<dataset::TriggerRecord> queued_trigger;
  std::optional<dataset::PoseVector> last_pose;  // of the last usable frame of the episode
  // The last usable frame t of the episode whose action a_t (= the next frame's pose) is
  // still to be published on hilumi/action; unset after a frame that was not usable.
  std::optional<uint64_t> action_frame;
  double last_ts = 0;

  std::optional<Lease> lease;
  bool lease_asking = false;
  std::string lease_error;  // why the last lease request was refused ("" = it was not)
  Clock::time_point lease_retry_at{};
  uint32_t closed_round = 0;
  // A grant of 0 frames (the site's share leased or stored): the stream is not asked for
  // again until then (frames given back by other stations may reopen it); told once a round.
  Clock::time_point closed_advantage_until{}, closed_policy_until{};
  bool told_closed_advantage = false, told_closed_policy = false;
  uint32_t seen_round = 0;

  std::unique_ptr<SpoolWriter> rec;
  std::optional<SpoolFrame> pending;  // the last frame, waiting for the next pose
  bool first_pending = false;         // a segment just started: this frame becomes pending
  // The last pre_roll_frames usable frames of the scene, consecutive, while the station
  // observes for the policy stream (StationConfig::pre_roll_frames).
  std::deque<SpoolFrame> pre_roll;
  bool ending = false, ending_truncated = false;
  // The operator's done came with exactly 2 frames left in the lease: one more frame is
  // recorded, so that the lease is not left with a single frame no segment could use.
  bool done_next = false;
  // A segment whose frames are done, taking each next pose as an action of its action tail
  // (StationConfig::action_tail) until tail_left is 0; then, or sooner, SealTail().
  std::unique_ptr<SpoolWriter> tail_rec;
  uint32_t tail_left = 0;
  bool tail_truncated = false;
  std::string tail_why;
  std::map<std::string, Upload> uploads;
  // Segments whose seal failed (e.g. a full disk while segment.hdf5 was written): their
  // frames are in the spool's log; sealed again every 5 s until it works.
  struct Unsealed {
    std::string dir;
    bool truncated = false;
    uint32_t frames = 0;
  };
  std::vector<Unsealed> unsealed;
  Clock::time_point reseal_at{};

  msg::StationState state = msg::STATION_IDLE;
  std::string detail = "starting";
  Clock::time_point last_status{};
  bool status_dirty = true;
  uint64_t frames_round_recorded = 0, frames_round_acked = 0;

  std::mutex inbox_mu;
  std::vector<std::function<void(Run&)>> inbox;

  mutable std::mutex view_mu;
  StationView view;       // updated as things happen within a step
  StationView published;  // `view` as the last step left it: what Views() returns
};

Status StationHost::Impl::Init(std::vector<StationConfig> configs) {
  if (configs.empty()) return InvalidArgumentError("no stations to run");
  HILUMI_RETURN_IF_ERROR(transport::ValidateEndpointId(options_.host_id, "host id"));
  if (!(options_.fps > 0 && options_.fps <= 120))
    return InvalidArgumentError("fps must be in (0, 120]");
  std::random_device rd;
  std::map<std::string, int> keys, spools;
  for (size_t i = 0; i < configs.size(); ++i) {
    auto r = std::make_unique<Run>();
    r->index = i;
    r->cfg = std::move(configs[i]);
    HILUMI_RETURN_IF_ERROR(ValidateStationConfig(r->cfg));
    r->key = r->cfg.site + "/" + r->cfg.station;
    if (keys[r->key]++) return InvalidArgumentError("station " + r->key + " is listed twice");
    if (spools[r->cfg.spool.dir]++) {
      return InvalidArgumentError("stations share the spool directory " + r->cfg.spool.dir);
    }
    r->prompt = r->cfg.prompt.empty() ? sim::kTaskPrompt : r->cfg.prompt;
    HILUMI_ASSIGN_OR_RETURN(r->spool, Spool::Open(r->cfg.spool));
    if (r->cfg.make_source) {
      HILUMI_ASSIGN_OR_RETURN(r->source, r->cfg.make_source());
    } else if (r->cfg.source == "sim") {
      SimSourceOptions so = r->cfg.sim;
      HILUMI_ASSIGN_OR_RETURN(r->source, MakeSimSource(so));
    } else if (r->cfg.source == "capture") {
      HILUMI_ASSIGN_OR_RETURN(auto capture, CaptureSource::Create(r->cfg.capture));
      r->source = std::move(capture);
    } else {
      HILUMI_ASSIGN_OR_RETURN(r->source, MakeReplaySource(r->cfg.replay_path));
    }
    r->view.key = r->key;
    r->view.source = r->source->Describe();
    PolicyDetector::Options po;
    po.stride = r->cfg.policy_stride;
    po.chunk_length = r->cfg.chunk_length;
    po.samples = r->cfg.num_samples;
    r->policy = std::make_unique<PolicyDetector>(po);
    r->view.last_es = r->view.last_advantage = kNan;
    r->published = r->view;
    r->advantage = std::make_unique<AdvantageDetector>(
        AdvantageDetector::Options{r->cfg.advantage_stride, r->cfg.horizon_k, 0.0});
    char boot[16];
    std::snprintf(boot, sizeof boot, "%08x", static_cast<unsigned>(rd()));
    r->boot = boot;
    HILUMI_ASSIGN_OR_RETURN(Recovery rec, r->spool->Recover());
    for (SealedSegment& s : rec.ready) {
      Upload u;
      u.segment = std::move(s);
      const std::string id = u.segment.header.segment_id;
      r->uploads.emplace(id, std::move(u));
    }
    for (const std::string& p : rec.problems) {
      std::fprintf(stderr, "station %s: spool: %s (left in place)\n", r->key.c_str(), p.c_str());
    }
    if (!rec.ready.empty() || !rec.discarded.empty() || rec.torn_bytes > 0) {
      size_t recovered = 0;
      for (const auto& [id, u] : r->uploads) recovered += u.segment.recovered ? 1 : 0;
      std::fprintf(stderr,
                   "station %s: spool holds %zu sealed segment(s) to upload (%zu sealed now "
                   "from a cut recording, %llu torn bytes cut), %zu empty cut segment(s) "
                   "removed\n",
                   r->key.c_str(), r->uploads.size(), recovered,
                   static_cast<unsigned long long>(rec.torn_bytes), rec.discarded.size());
    }
    runs_.push_back(std::move(r));
  }

  HILUMI_ASSIGN_OR_RETURN(directory_, inference::ServerDirectory::Create(participant_));
  inference::PoolClientOptions po;
  po.client_id = options_.host_id;
  po.max_in_flight = std::max<size_t>(256, runs_.size() * 8);
  HILUMI_ASSIGN_OR_RETURN(pool_, inference::PoolClient::Create(participant_, po, directory_));
  HILUMI_ASSIGN_OR_RETURN(
      leases_, (transport::Requester<msg::LeaseRequest, msg::LeaseGrant>::Create(
                   participant_, {options_.host_id, topics::kLeaseRequest, topics::kLeaseGrant})));
  transport::SegmentSender::Options so;
  so.receiver_id = options_.coordinator_id;
  HILUMI_ASSIGN_OR_RETURN(sender_, transport::SegmentSender::Create(participant_, so));
  HILUMI_ASSIGN_OR_RETURN(observations_,
                          participant_.CreatePublisher<msg::Observation>(topics::kObservation));
  HILUMI_ASSIGN_OR_RETURN(actions_,
                          participant_.CreatePublisher<msg::HumanAction>(topics::kAction));
  HILUMI_ASSIGN_OR_RETURN(statuses_,
                          participant_.CreatePublisher<msg::StationStatus>(topics::kStationStatus));
  HILUMI_ASSIGN_OR_RETURN(events_,
                          participant_.CreatePublisher<msg::OperatorEvent>(topics::kOperatorEvent));
  HILUMI_ASSIGN_OR_RETURN(returns_,
                          participant_.CreatePublisher<msg::LeaseReturn>(topics::kLeaseReturn));
  std::weak_ptr<Impl> weak = weak_from_this();
  HILUMI_ASSIGN_OR_RETURN(
      round_sub_, participant_.CreateSubscriber<msg::RoundState>(
                      topics::kRoundState,
                      {.on_sample = [weak](const msg::RoundState& s, const transport::SampleInfo&) {
                        if (auto self = weak.lock()) self->OnRoundState(s);
                      }}));
  return Status::Ok();
}

bool StationHost::Impl::FreshEpoch(uint64_t epoch) {
  uint64_t seen = max_epoch_.load();
  while (epoch > seen && !max_epoch_.compare_exchange_weak(seen, epoch)) {
  }
  if (epoch < max_epoch_.load()) {
    std::lock_guard<std::mutex> lock(stats_mu_);
    ++stats_.stale_ignored;
    return false;
  }
  return true;
}

void StationHost::Impl::OnRoundState(const msg::RoundState& s) {
  if (!FreshEpoch(s.epoch())) return;
  std::lock_guard<std::mutex> lock(round_mu_);
  // The newest round wins; for the same round the newest stamp.
  if (round_ && (s.round() < round_->round() ||
                 (s.round() == round_->round() && s.stamp_ns() < round_->stamp_ns()))) {
    return;
  }
  round_ = s;
}

std::optional<msg::RoundState> StationHost::Impl::CurrentRound() const {
  std::lock_guard<std::mutex> lock(round_mu_);
  return round_;
}

void StationHost::Impl::Post(size_t index, std::function<void(Run&)> fn) {
  Run& r = *runs_[index];
  std::lock_guard<std::mutex> lock(r.inbox_mu);
  r.inbox.push_back(std::move(fn));
}

void StationHost::Impl::DrainInbox(Run& r) {
  std::vector<std::function<void(Run&)>> work;
  {
    std::lock_guard<std::mutex> lock(r.inbox_mu);
    work.swap(r.inbox);
  }
  for (auto& fn : work) fn(r);
}

void StationHost::Impl::Start() {
  std::lock_guard<std::mutex> lock(stop_mu_);
  if (started_) return;
  started_ = true;
  thread_ = std::thread([this] { TickLoop(); });
}

void StationHost::Impl::TickLoop() {
  const auto period = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(1.0 / options_.fps));
  auto next = Clock::now();
  auto window_start = Clock::now();
  uint64_t window_ticks = 0;
  double window_busy_ms = 0;
  while (!stop_.load()) {
    const auto begin = Clock::now();
    const int64_t now_ns = transport::UnixNanos();
    for (auto& r : runs_) Step(*r, now_ns);
    // Reap cue commands that finished.
    for (auto it = cue_children_.begin(); it != cue_children_.end();) {
      int status = 0;
      it = ::waitpid(*it, &status, WNOHANG) != 0 ? cue_children_.erase(it) : it + 1;
    }
    const auto end = Clock::now();
    window_busy_ms += std::chrono::duration<double, std::milli>(end - begin).count();
    ++window_ticks;
    next += period;
    uint64_t dropped = 0;
    if (end > next + period) {
      // Fell behind by more than a frame: skip the frames that cannot be made up.
      dropped = static_cast<uint64_t>((end - next) / period);
      next += period * dropped;
    }
    {
      std::lock_guard<std::mutex> lock(stats_mu_);
      ++stats_.ticks;
      stats_.frames_dropped += dropped * runs_.size();
      if (dropped > 0) ++stats_.late_ticks;
      stats_.max_epoch = max_epoch_.load();
      const double window_s = std::chrono::duration<double>(end - window_start).count();
      if (window_s >= 1.0) {
        stats_.mean_tick_ms = window_busy_ms / static_cast<double>(window_ticks);
        stats_.measured_fps = static_cast<double>(window_ticks) / window_s;
        window_start = end;
        window_ticks = 0;
        window_busy_ms = 0;
      }
    }
    std::this_thread::sleep_until(next);
  }
}

void StationHost::Impl::SetState(Run& r, msg::StationState s, std::string detail) {
  if (r.state != s || r.detail != detail) r.status_dirty = true;
  r.state = s;
  r.detail = std::move(detail);
}

void StationHost::Impl::Step(Run& r, int64_t now_ns) {
  DrainInbox(r);
  const std::optional<msg::RoundState> round = CurrentRound();
  auto frame = r.source->Next();
  if (!frame.ok()) {
    if (r.rec) FinishRecording(r, true, "source failed: " + frame.status().message());
    SealTail(r);
    r.pre_roll.clear();  // the frames after the failure do not follow these
    SetState(r, msg::STATION_FAULT, "source: " + frame.status().message());
  } else {
    HandleFrame(r, std::move(*frame), round, now_ns);
  }
  SendUploads(r);
  PublishStatus(r, now_ns);
}

void StationHost::Impl::HandleFrame(Run& r, CapturedFrame f,
                                    const std::optional<msg::RoundState>& round, int64_t now_ns) {
  {
    std::lock_guard<std::mutex> lock(r.view_mu);
    ++r.view.frames;
  }
  if (f.episode_start) {
    if (r.rec) FinishRecording(r, true, "the scene ended");
    SealTail(r);  // the next pose is another scene's
    r.pre_roll.clear();
    ++r.episode_n;
    r.t = 0;
    r.last_pose.reset();
    r.action_frame.reset();
    r.queued_trigger.reset();
    r.policy->Reset();
    r.advantage->Reset();
  } else {
    ++r.t;
  }
  const uint64_t t = r.t;
  if (r.operator_done) {
    f.subtask_done = true;
    r.operator_done = false;
  }
  const std::string pose_defect = dataset::PoseDefect(f.pose);
  if (f.problem.empty() && !pose_defect.empty()) f.problem = "pose " + pose_defect;
  if (f.problem.empty() && (f.wrist.empty() || f.third.empty())) {
    f.problem = "a camera gave no image";
  }
  if (f.problem.empty() && r.last_pose) {
    const double jump = std::hypot(f.pose[0] - (*r.last_pose)[0], f.pose[1] - (*r.last_pose)[1],
                                   f.pose[2] - (*r.last_pose)[2]);
    if (jump > r.cfg.max_pose_jump_m) {
      char buf[128];
      std::snprintf(buf, sizeof buf, "pose jumped %.3f m in one frame (more than %.3f)", jump,
                    r.cfg.max_pose_jump_m);
      f.problem = buf;
    }
  }
  // Only the frame of a jump is refused: the next one is measured from where the pose is now.
  if (pose_defect.empty()) r.last_pose = f.pose;
  if (!f.problem.empty()) {
    {
      std::lock_guard<std::mutex> lock(r.view_mu);
      ++r.view.frames_bad;
    }
    if (r.rec) FinishRecording(r, true, "bad frame: " + f.problem);
    SealTail(r);
    r.pre_roll.clear();  // its frames must be consecutive
    // Once per problem, not once per frame of a lasting one (a camera gone at 30 Hz): the
    // state shows the problem without its growing age, so it stays the same while it lasts.
    const std::string problem = WithoutAge(f.problem);
    if (r.state != msg::STATION_FAULT || r.detail != problem) {
      Event(r, msg::EVENT_WARNING, "frame not usable: " + f.problem);
    }
    SetState(r, msg::STATION_FAULT, problem);
    r.action_frame.reset();
    r.queued_trigger.reset();
    r.policy->Reset();
    r.advantage->Reset();
    return;
  }
  double ts = static_cast<double>(now_ns) * 1e-9;
  if (ts <= r.last_ts) ts = r.last_ts + 1e-6;
  r.last_ts = ts;

  // Round bookkeeping.
  const bool collecting = round && round->phase() == msg::ROUND_COLLECTING;
  if (round && round->round() != r.seen_round) {
    if (r.rec) FinishRecording(r, true, "round " + std::to_string(round->round()) + " began");
    SealTail(r);
    if (r.lease) ReturnLease(r);
    r.seen_round = round->round();
    r.frames_round_recorded = r.frames_round_acked = 0;
    r.closed_advantage_until = r.closed_policy_until = Clock::time_point{};
    r.told_closed_advantage = r.told_closed_policy = false;
    r.queued_trigger.reset();
    r.policy->Reset();
    r.advantage->Reset();
  }
  if (r.rec && round &&
      !(round->phase() == msg::ROUND_COLLECTING || round->phase() == msg::ROUND_PAUSED ||
        round->phase() == msg::ROUND_SEALING)) {
    FinishRecording(r, true, "the round stopped collecting");
  }
  if (r.tail_rec && round &&
      !(round->phase() == msg::ROUND_COLLECTING || round->phase() == msg::ROUND_PAUSED ||
        round->phase() == msg::ROUND_SEALING)) {
    SealTail(r);
  }
  // An ended segment's action tail: this frame's pose is the next action.
  if (r.tail_rec) {
    Status s = r.tail_rec->AppendTailAction(f.pose);
    if (!s.ok()) Event(r, msg::EVENT_WARNING, "spool: action tail: " + s.message());
    if (!s.ok() || --r.tail_left == 0) SealTail(r);
  }
  if (r.lease && r.lease->expires_ns > 0 && now_ns >= r.lease->expires_ns && !r.rec) {
    r.lease.reset();  // expired: the coordinator has reclaimed it
  }

  // Recording: the pending frame gets this frame's pose as its action.
  if (r.rec) {
    if (r.pending) {
      r.pending->action = f.pose;
      Status s = r.rec->Append(*r.pending);
      r.pending.reset();
      if (!s.ok()) {
        Event(r, msg::EVENT_WARNING, "spool: " + s.message());
        FinishRecording(r, true, "spool: " + s.message());
        SetState(r, msg::STATION_FAULT, "spool: " + s.message());
        return;
      }
      ++r.lease->used;
    }
    if (r.ending) {
      FinishRecording(r, r.ending_truncated, r.ending_truncated ? "lease or length limit" : "done",
                      /*with_tail=*/true);
    } else {
      r.pending = ToSpoolFrame(f, t, ts);
      const uint32_t in_segment = r.rec->frames() + 1;
      if (f.subtask_done && r.lease->used + 2 == r.lease->granted) {
        r.done_next = true;
      } else if (f.subtask_done || r.done_next) {
        r.ending = true;
        r.ending_truncated = false;
      } else if ((in_segment >= r.cfg.max_segment_frames &&
                  r.lease->used + 2 != r.lease->granted) ||
                 r.lease->used + 1 >= r.lease->granted) {
        // At max_segment_frames, unless that would leave the lease a single frame: then
        // one frame more, where the lease ends.
        r.ending = true;
        r.ending_truncated = true;
      }
    }
  }

  // Pre-roll: this frame too, while a policy segment could start (a probe needs a lease of
  // the policy stream, and no probe runs while recording).
  if (r.cfg.pre_roll_frames > 0 && !r.rec && r.lease && r.lease->stream == msg::STREAM_POLICY) {
    if (!r.pre_roll.empty() && r.pre_roll.back().frame_id + 1 != static_cast<int64_t>(t)) {
      r.pre_roll.clear();
    }
    r.pre_roll.push_back(ToSpoolFrame(f, t, ts));
    while (r.pre_roll.size() > r.cfg.pre_roll_frames) r.pre_roll.pop_front();
  } else {
    r.pre_roll.clear();
  }

  const std::string episode = r.boot + "-e" + std::to_string(r.episode_n);
  std::shared_ptr<const msg::Observation> obs;
  if (r.cfg.publish_observations) {
    obs = MakeObservation(r.cfg, episode, t, round ? round->task() : "", f, now_ns);
    (void)observations_->Publish(*obs);
    if (r.action_frame && *r.action_frame + 1 == t) {
      msg::HumanAction a;
      a.id(obs->id());
      a.id().frame(*r.action_frame);
      a.pose_ns(obs->pose_ns());
      a.action(obs->state());
      (void)actions_->Publish(a);
    }
    r.action_frame = t;
  }

  if (!round || round->round() == 0) {
    SetState(r, msg::STATION_IDLE,
             round ? "waiting for a round"
                   : "waiting for a round: no round state heard from any coordinator yet");
    return;
  }
  if (r.rec) {
    SetState(r, msg::STATION_RECORDING,
             "recording " + std::string(StreamName(r.lease->stream)) + " segment");
    return;
  }
  // SEALING: every frame is stored or reserved by a lease; a station holding one goes on
  // using it (giving it back would reopen the round, and the next lease close it again).
  const bool sealing = round->phase() == msg::ROUND_SEALING && r.lease.has_value();
  if (!collecting && !sealing) {
    if (r.lease) ReturnLease(r);
    SetState(r, r.uploads.empty() ? msg::STATION_IDLE : msg::STATION_UPLOADING,
             "round " + std::to_string(round->round()) + " is not collecting");
    return;
  }
  // Which stream, and a lease for it.
  msg::Stream want = msg::STREAM_POLICY;
  if (sealing) {
    want = r.lease->stream;
  } else if (r.cfg.stream == "advantage") {
    want = msg::STREAM_ADVANTAGE;
  } else if (r.cfg.stream == "auto") {
    bool site_full = false;
    for (const msg::SiteProgress& p : round->sites()) {
      if (p.site() == r.cfg.site) site_full = p.done_advantage() >= p.budget_advantage();
    }
    // A policy lease in hand is used up first: going back to the advantage stream after a
    // refused advantage grant would give it back, and ask for it again, every 2 s.
    const bool policy_in_hand =
        r.lease && r.lease->stream == msg::STREAM_POLICY && r.lease->left() >= 2;
    if (Clock::now() >= r.closed_advantage_until && !site_full && !policy_in_hand) {
      want = msg::STREAM_ADVANTAGE;
    }
  }
  const auto now = Clock::now();
  if ((want == msg::STREAM_ADVANTAGE && now < r.closed_advantage_until) ||
      (want == msg::STREAM_POLICY && now < r.closed_policy_until)) {
    SetState(r, r.uploads.empty() ? msg::STATION_IDLE : msg::STATION_UPLOADING,
             "the site's " + std::string(StreamName(want)) + " share is used up");
    return;
  }
  // A segment needs two frames (one and its action); a lease with less left goes back.
  if (r.lease && (r.lease->stream != want || r.lease->left() < 2)) ReturnLease(r);
  if (!r.lease) {
    AskLease(r, *round, want);
    if (r.lease_error.empty()) {
      SetState(r, msg::STATION_OBSERVING, "waiting for a lease");
    } else {
      SetState(r, msg::STATION_FAULT, "lease refused: " + r.lease_error);
    }
    return;
  }
  SetState(r, msg::STATION_OBSERVING,
           "observing for the " + std::string(StreamName(want)) + " stream");
  if (r.queued_trigger) {
    StartRecording(r, *r.queued_trigger, *round, t, f.pose);
    r.queued_trigger.reset();
  } else {
    RunDetectors(r, f, obs, *round, now_ns);
  }
  if (r.rec && r.first_pending) {
    // A segment started at this frame (after its pre-roll, if any): this frame waits for
    // the next pose as its action.
    r.first_pending = false;
    r.pending = ToSpoolFrame(f, t, ts);
  }
}

void StationHost::Impl::RunDetectors(Run& r, const CapturedFrame& f,
                                     const std::shared_ptr<const msg::Observation>& given,
                                     const msg::RoundState& round, int64_t now_ns) {
  const uint64_t t = r.t;
  const uint64_t episode = r.episode_n;
  std::shared_ptr<const msg::Observation> obs = given;
  auto need_obs = [&] {
    if (!obs) {
      obs = MakeObservation(r.cfg, r.boot + "-e" + std::to_string(episode), t, round.task(), f,
                            now_ns);
    }
  };
  std::weak_ptr<Impl> weak = weak_from_this();
  const size_t index = r.index;
  if (r.lease->stream == msg::STREAM_POLICY) {
    r.policy->set_tau_p(round.tau_p());
    if (r.policy->Open(t)) {
      need_obs();
      msg::PolicyRequest req;
      req.header().round(round.round());
      req.observation(*obs);
      req.prompt(math::TagPrompt(r.prompt, true));
      req.model_version(round.policy_version());
      req.num_samples(r.cfg.num_samples);
      req.chunk_length(r.cfg.chunk_length);
      pool_->SamplePolicy(std::move(req), std::chrono::milliseconds(r.cfg.request_budget_ms),
                          [weak, index, t, episode](inference::PolicyOutcome out) {
                            auto self = weak.lock();
                            if (!self) return;
                            Result<std::vector<math::Chunk>> chunks = out.result.status();
                            if (out.result.ok()) {
                              std::vector<math::Chunk> cs;
                              Status bad;
                              for (size_t n = 0; n < out.result->chunks().size() && bad.ok(); ++n) {
                                auto c = ChunkFromMsg(out.result->chunks()[n], n);
                                if (c.ok())
                                  cs.push_back(std::move(*c));
                                else
                                  bad = c.status();
                              }
                              chunks = bad.ok() ? Result<std::vector<math::Chunk>>(std::move(cs))
                                                : Result<std::vector<math::Chunk>>(bad);
                            }
                            self->Post(index,
                                       [t, episode, chunks = std::move(chunks)](Run& run) mutable {
                                         if (run.episode_n != episode) return;
                                         if (!chunks.ok()) {
                                           std::lock_guard<std::mutex> lock(run.view_mu);
                                           ++run.view.requests_failed;
                                         }
                                         run.policy->OnSamples(t, std::move(chunks));
                                       });
                          });
    }
    auto action = models::ToAction(f.pose, "pose");
    if (action.ok()) r.policy->OnPose(t, *action);
    for (const PolicyVerdict& v : r.policy->TakeVerdicts()) {
      {
        std::lock_guard<std::mutex> lock(r.view_mu);
        r.view.last_es = v.energy_score;
      }
      if (v.triggered && !r.rec) {
        dataset::TriggerRecord trig;
        trig.kind = "policy_ood";
        trig.score = v.energy_score;
        trig.threshold = round.tau_p();
        trig.frame = static_cast<int64_t>(t);
        StartRecording(r, trig, round, r.cfg.pre_roll_frames > 0 ? v.frame : t, f.pose);
      }
    }
    return;
  }
  // Advantage stream.
  need_obs();
  std::shared_ptr<const msg::Observation> earlier = r.advantage->Offer(t, obs);
  if (!earlier) return;
  msg::AdvantageRequest req;
  req.header().round(round.round());
  req.earlier(*earlier);
  req.current(*obs);
  req.horizon_k(r.cfg.horizon_k);
  req.prompt(r.prompt);
  req.model_version(round.advantage_version());
  const double tau_a = round.tau_a();
  const uint32_t round_n = round.round();
  pool_->ScoreAdvantage(
      std::move(req), std::chrono::milliseconds(r.cfg.request_budget_ms),
      [weak, index, t, episode, tau_a, round_n](inference::AdvantageOutcome out) {
        auto self = weak.lock();
        if (!self) return;
        const bool ok = out.result.ok();
        const double a = ok ? out.result->advantage() : kNan;
        self->Post(index, [self = self.get(), ok, a, t, episode, tau_a, round_n](Run& run) {
          if (!ok || !std::isfinite(a)) {
            std::lock_guard<std::mutex> lock(run.view_mu);
            ++run.view.requests_failed;
            return;
          }
          {
            std::lock_guard<std::mutex> lock(run.view_mu);
            run.view.last_advantage = a;
          }
          if (a >= tau_a || run.rec || run.episode_n != episode || !run.lease ||
              run.lease->stream != msg::STREAM_ADVANTAGE || run.lease->round != round_n) {
            return;
          }
          const auto now_round = self->CurrentRound();
          if (!now_round || now_round->round() != round_n ||
              (now_round->phase() != msg::ROUND_COLLECTING &&
               now_round->phase() != msg::ROUND_SEALING)) {
            return;
          }
          dataset::TriggerRecord trig;
          trig.kind = "advantage";
          trig.score = a;
          trig.threshold = tau_a;
          trig.frame = static_cast<int64_t>(t);
          run.queued_trigger = trig;  // started at the next frame, which is then the first
        });
      });
}

void StationHost::Impl::StartRecording(Run& r, const dataset::TriggerRecord& trigger,
                                       const msg::RoundState& round, uint64_t from,
                                       const dataset::PoseVector& pose) {
  if (!r.lease || r.lease->left() < 2) return;
  // The pre-roll frames from `from` up to the one before this: consecutive by construction,
  // as many as leave 2 frames of the lease and of max_segment_frames for this frame on.
  std::vector<const SpoolFrame*> before;
  for (const SpoolFrame& p : r.pre_roll) {
    if (p.frame_id >= static_cast<int64_t>(from) && p.frame_id < static_cast<int64_t>(r.t)) {
      before.push_back(&p);
    }
  }
  if (!before.empty() && before.back()->frame_id + 1 != static_cast<int64_t>(r.t)) before.clear();
  const size_t room = std::min<size_t>(r.lease->left(), r.cfg.max_segment_frames) - 2;
  if (before.size() > room) before.erase(before.begin(), before.end() - room);
  const uint64_t first = before.empty() ? r.t : static_cast<uint64_t>(before.front()->frame_id);
  SegmentHeader h;
  const std::string episode = r.boot + "-e" + std::to_string(r.episode_n);
  h.episode_id = r.cfg.site + "-" + r.cfg.station + "-" + episode + "-f" + std::to_string(first);
  h.segment_id = r.key + "/" + episode + "/" + std::to_string(first);
  h.lease_id = r.lease->id;
  h.site = r.cfg.site;
  h.station = r.key;
  h.operator_id = r.cfg.operator_id;
  h.task = round.task();
  h.prompt = r.prompt;
  h.round = round.round();
  h.stream = r.lease->stream == msg::STREAM_ADVANTAGE ? dataset::EpisodeStream::kAdvantage
                                                      : dataset::EpisodeStream::kPolicy;
  h.trigger = trigger;
  h.start_frame = first;
  h.start_ns = before.empty() ? transport::UnixNanos()
                              : static_cast<int64_t>(before.front()->timestamp * 1e9);
  h.simulated = r.cfg.source == "sim";
  {
    std::lock_guard<std::mutex> lock(r.view_mu);
    ++r.view.triggers;
  }
  const std::string what =
      trigger.kind == "policy_ood"
          ? "ES " + std::to_string(trigger.score) + " > tau_P " + std::to_string(trigger.threshold)
          : "A_t " + std::to_string(trigger.score) + " < tau_A " +
                std::to_string(trigger.threshold);
  Event(r, msg::EVENT_TRIGGER,
        "TRIGGER (" + what + "): demonstrate from here until the subtask is done", &trigger);
  Cue(r, trigger);
  auto w = r.spool->Begin(h);
  if (!w.ok()) {
    Event(r, msg::EVENT_WARNING, "cannot record: " + w.status().message());
    SetState(r, msg::STATION_FAULT, "spool: " + w.status().message());
    return;
  }
  r.rec = std::move(*w);
  r.ending = false;
  r.pending.reset();
  r.first_pending = true;
  // The pre-roll frames, each with the next frame's pose as its action.
  for (size_t i = 0; i < before.size(); ++i) {
    SpoolFrame sf = *before[i];
    sf.action = i + 1 < before.size() ? before[i + 1]->qpos : pose;
    Status s = r.rec->Append(sf);
    if (!s.ok()) {
      Event(r, msg::EVENT_WARNING, "spool: " + s.message());
      r.first_pending = false;
      FinishRecording(r, true, "spool: " + s.message());
      SetState(r, msg::STATION_FAULT, "spool: " + s.message());
      r.pre_roll.clear();
      return;
    }
    ++r.lease->used;
  }
  r.pre_roll.clear();
  std::string pre;
  if (!before.empty()) {
    pre = " (" + std::to_string(before.size()) + " frames before the trigger, from frame " +
          std::to_string(first) +
          (first == from ? ", the probe's)"
                         : "; the probe's frame " + std::to_string(from) +
                               " was no longer kept or did not fit the lease)");
  }
  Event(r, msg::EVENT_SEGMENT_STARTED, "recording " + h.segment_id + pre);
  SetState(r, msg::STATION_RECORDING,
           "recording " + std::string(StreamName(r.lease->stream)) + " segment");
  r.status_dirty = true;
}

void StationHost::Impl::FinishRecording(Run& r, bool truncated, const std::string& why,
                                        bool with_tail) {
  if (!r.rec) return;
  // A cut segment's last frame repeats its own pose as its action (docs/dataset-format.md);
  // it is left out when it would leave a single frame in the lease (no segment could use
  // it, and the site's share would never fill). A segment left with fewer than 2 frames is
  // dropped whole (below).
  // With one frame written, leaving the last out drops the segment (fewer than 2 frames,
  // below) and gives the lease its frames back: better than a lone frame in the lease.
  const bool orphan = r.lease && r.lease->left() == 2 && r.rec->frames() >= 1;
  if (r.pending && !orphan && r.rec->frames() >= 1) {
    r.pending->action = r.pending->qpos;
    Status s = r.rec->Append(*r.pending);
    if (s.ok() && r.lease) ++r.lease->used;
  }
  r.pending.reset();
  std::unique_ptr<SpoolWriter> w = std::move(r.rec);
  r.ending = false;
  r.done_next = false;
  if (w->frames() < 2) {
    // Cut at its first frame (nothing written), or its second write failed (one frame): a
    // segment needs 2 frames (progress targets), so it is dropped, and said so.
    Event(r, msg::EVENT_WARNING,
          "segment " + w->header().segment_id + " dropped: fewer than 2 frames kept (" + why +
              "; a segment needs 2)");
    if (r.lease && w->frames() == 1) --r.lease->used;  // its frame counts for nothing
    std::error_code ec;
    const std::string dir = w->dir();
    w.reset();
    fs::remove_all(dir, ec);
    return;
  }
  if (with_tail && r.cfg.action_tail && r.cfg.chunk_length > 1) {
    SealTail(r);  // an earlier segment's tail, if one is still open, ends here
    r.tail_rec = std::move(w);
    r.tail_left = r.cfg.chunk_length - 1;
    r.tail_truncated = truncated;
    r.tail_why = why;
  } else {
    SealWriter(r, std::move(w), truncated, why);
  }
  if (r.lease && r.lease->left() < 2) {
    Event(r, msg::EVENT_BUDGET_EXHAUSTED, "lease " + r.lease->id + " used up");
    ReturnLease(r);
  }
}

void StationHost::Impl::SealTail(Run& r) {
  if (!r.tail_rec) return;
  r.tail_left = 0;
  SealWriter(r, std::move(r.tail_rec), r.tail_truncated, r.tail_why);
}

void StationHost::Impl::SealWriter(Run& r, std::unique_ptr<SpoolWriter> w, bool truncated,
                                   const std::string& why) {
  const uint32_t frames = w->frames();
  const std::string dir = w->dir();
  auto sealed = w->Seal(truncated);
  const std::string note = truncated ? " (truncated: " + why + ")" : "";
  if (sealed.ok()) {
    Sealed(r, std::move(*sealed), note);
  } else {
    // The frames stay in the spool's log: sealed again every 5 s (RetrySeals), or at the
    // next start (Recover) if the process ends first.
    Event(r, msg::EVENT_WARNING,
          "cannot seal " + dir + " (" + std::to_string(frames) +
              " frames kept in its log, sealing again every 5 s): " + sealed.status().message());
    SetState(r, msg::STATION_FAULT, "seal: " + sealed.status().message());
    r.unsealed.push_back({dir, truncated, frames});
    r.reseal_at = Clock::now() + 5s;
    r.status_dirty = true;
  }
}

void StationHost::Impl::Sealed(Run& r, SealedSegment sealed, const std::string& note) {
  r.frames_round_recorded += sealed.frames;
  {
    std::lock_guard<std::mutex> lock(r.view_mu);
    r.view.frames_recorded += sealed.frames;
    ++r.view.segments_sealed;
  }
  Event(
      r, msg::EVENT_SEGMENT_SEALED,
      "sealed " + sealed.header.segment_id + ": " + std::to_string(sealed.frames) + " frames" +
          (sealed.tail_actions > 0 ? " and " + std::to_string(sealed.tail_actions) + " tail actions"
                                   : std::string()) +
          note);
  Upload u;
  u.segment = std::move(sealed);
  const std::string id = u.segment.header.segment_id;
  r.uploads.emplace(id, std::move(u));
  r.status_dirty = true;
}

void StationHost::Impl::RetrySeals(Run& r) {
  if (r.unsealed.empty() || Clock::now() < r.reseal_at) return;
  while (!r.unsealed.empty()) {
    const Run::Unsealed& u = r.unsealed.front();
    auto sealed = r.spool->Reseal(u.dir, u.truncated);
    if (!sealed.ok()) {
      r.reseal_at = Clock::now() + 5s;
      return;
    }
    Sealed(r, std::move(*sealed),
           u.truncated ? " (truncated; sealed on a later try)" : " (sealed on a later try)");
    r.unsealed.erase(r.unsealed.begin());
  }
}

void StationHost::Impl::AskLease(Run& r, const msg::RoundState& round, msg::Stream stream) {
  if (r.lease_asking || Clock::now() < r.lease_retry_at) return;
  r.lease_asking = true;
  msg::LeaseRequest req;
  req.site(r.cfg.site);
  req.station(r.key);
  req.stream(stream);
  req.round(round.round());
  req.frames(r.cfg.lease_frames);
  std::weak_ptr<Impl> weak = weak_from_this();
  const size_t index = r.index;
  const uint32_t round_n = round.round();
  leases_->Send(
      req, options_.coordinator_id, 5000ms,
      [weak, index, stream, round_n](Result<msg::LeaseGrant> g) {
        auto self = weak.lock();
        if (!self) return;
        const bool fresh = !g.ok() || self->FreshEpoch(g->epoch());
        self->Post(index, [self = self.get(), g = std::move(g), fresh, stream, round_n](Run& run) {
          run.lease_asking = false;
          if (g.ok()) run.lease_error.clear();
          if (!g.ok()) {
            run.lease_retry_at = Clock::now() + 1s;
            if (g.status().code() == StatusCode::kInvalidArgument) {
              if (run.lease_error.empty()) {
                self->Event(run, msg::EVENT_WARNING, "lease refused: " + g.status().message());
              }
              run.lease_error = g.status().message();
              run.lease_retry_at = Clock::now() + 5s;
            }
            return;
          }
          if (!fresh || g->round() != round_n || run.seen_round != round_n) {
            run.lease_retry_at = Clock::now() + 200ms;
            if (!g->lease_id().empty()) {
              // A grant we will not use goes straight back (not for stale epochs).
              if (fresh) {
                msg::LeaseReturn ret;
                ret.lease_id(g->lease_id());
                ret.site(run.cfg.site);
                ret.station(run.key);
                ret.round(g->round());
                ret.frames_used(0);
                ret.frames_returned(g->frames_granted());
                ret.stamp_ns(transport::UnixNanos());
                (void)self->returns_->Publish(ret);
              }
            }
            return;
          }
          if (g->frames_granted() == 0 || g->lease_id().empty()) {
            const bool adv = stream == msg::STREAM_ADVANTAGE;
            (adv ? run.closed_advantage_until : run.closed_policy_until) = Clock::now() + 2s;
            bool& told = adv ? run.told_closed_advantage : run.told_closed_policy;
            if (!told) {
              told = true;
              self->Event(
                  run, msg::EVENT_BUDGET_EXHAUSTED,
                  std::string("the site's ") + StreamName(stream) + " share of round " +
                      std::to_string(round_n) + " is used up" +
                      (g->header().error().empty() ? "" : " (" + g->header().error() + ")"));
            }
            return;
          }
          Lease l;
          l.id = g->lease_id();
          l.round = g->round();
          l.stream = stream;
          l.granted = g->frames_granted();
          l.expires_ns = g->expires_ns();
          run.lease = l;
          run.status_dirty = true;
        });
      });
}

void StationHost::Impl::ReturnLease(Run& r) {
  if (!r.lease) return;
  msg::LeaseReturn ret;
  ret.lease_id(r.lease->id);
  ret.site(r.cfg.site);
  ret.station(r.key);
  ret.round(r.lease->round);
  ret.frames_used(r.lease->used);
  ret.frames_returned(r.lease->left());
  ret.stamp_ns(transport::UnixNanos());
  (void)returns_->Publish(ret);
  r.lease.reset();
  r.status_dirty = true;
}

void StationHost::Impl::SendUploads(Run& r) {
  RetrySeals(r);
  const auto now = Clock::now();
  std::weak_ptr<Impl> weak = weak_from_this();
  for (auto& [id, u] : r.uploads) {
    if (u.in_flight || now < u.retry_at) continue;
    const SealedSegment& s = u.segment;
    msg::SegmentManifest m;
    m.segment_id(s.header.segment_id);
    m.lease_id(s.header.lease_id);
    m.site(s.header.site);
    m.station(s.header.station);
    m.episode(s.header.episode_id);
    m.round(s.header.round);
    m.stream(s.header.stream == dataset::EpisodeStream::kAdvantage ? msg::STREAM_ADVANTAGE
                                                                   : msg::STREAM_POLICY);
    m.task(s.header.task);
    m.prompt(s.header.prompt);
    m.frame_count(s.frames);
    m.start_frame(s.header.start_frame);
    m.trigger(TriggerMsg(s.header.trigger));
    m.truncated(s.truncated);
    m.start_ns(s.header.start_ns);
    m.end_ns(s.end_ns);
    const size_t index = r.index;
    const std::string segment_id = id;
    Status sent = sender_->Send(m, s.file, [weak, index, segment_id](Result<msg::SegmentAck> a) {
      if (auto self = weak.lock()) {
        self->Post(index, [self = self.get(), segment_id, a = std::move(a)](Run& run) mutable {
          self->OnAck(run, segment_id, std::move(a));
        });
      }
    });
    if (sent.ok() || sent.code() == StatusCode::kAlreadyExists) {
      u.in_flight = true;
    } else {
      u.retry_at = now + 1s;
    }
  }
  std::lock_guard<std::mutex> lock(r.view_mu);
  r.view.uploads_pending = r.uploads.size();
}

void StationHost::Impl::OnAck(Run& r, const std::string& segment_id, Result<msg::SegmentAck> ack) {
  auto it = r.uploads.find(segment_id);
  if (it == r.uploads.end()) return;
  Upload& u = it->second;
  u.in_flight = false;
  if (ack.ok() && !FreshEpoch(ack->epoch())) {
    // A stale coordinator's verdict, stored or rejected, counts for nothing.
    u.retry_at = Clock::now() + 1s;
    return;
  }
  if (ack.ok() && ack->code() == msg::ACK_STORED) {
    const std::string ack_json = "{\"segment_id\": \"" + segment_id + "\", \"frames_counted\": " +
                                 std::to_string(ack->frames_counted()) +
                                 ", \"epoch\": " + std::to_string(ack->epoch()) + "}\n";
    Status removed = r.spool->Remove(u.segment, ack_json);
    if (!removed.ok()) {
      Event(r, msg::EVENT_WARNING, "spool: " + removed.message());
    }
    if (ack->frames_counted() < u.segment.frames) {
      Event(r, msg::EVENT_WARNING,
            "segment " + segment_id + ": " +
                std::to_string(u.segment.frames - ack->frames_counted()) +
                " frames were beyond its lease and not counted");
    }
    r.frames_round_acked += ack->frames_counted();
    {
      std::lock_guard<std::mutex> lock(r.view_mu);
      r.view.frames_acked += ack->frames_counted();
      ++r.view.segments_acked;
    }
    r.uploads.erase(it);
    r.status_dirty = true;
    return;
  }
  if (ack.ok() && ack->code() == msg::ACK_REJECTED) {
    // Rejected by a coordinator of the current epoch: kept, never deleted, and the operator
    // is told.
    auto kept = r.spool->Reject(u.segment, ack->error());
    Event(r, msg::EVENT_WARNING,
          "segment " + segment_id + " rejected by the coordinator (" + ack->error() + "); " +
              (kept.ok() ? "kept in " + *kept : "left in place: " + kept.status().message()));
    {
      std::lock_guard<std::mutex> lock(r.view_mu);
      ++r.view.segments_rejected;
    }
    r.uploads.erase(it);
    r.status_dirty = true;
    return;
  }
  u.retry_at = Clock::now() + 2s;
}

void StationHost::Impl::Event(Run& r, msg::OperatorEventKind kind, const std::string& message,
                              const dataset::TriggerRecord* trigger) {
  msg::OperatorEvent e;
  e.id().site(r.cfg.site);
  e.id().station(r.cfg.station);
  e.id().episode(r.boot + "-e" + std::to_string(r.episode_n));
  e.id().frame(r.t);
  e.kind(kind);
  if (trigger != nullptr) {
    e.trigger(TriggerMsg(*trigger));
  } else {
    e.trigger().kind(msg::TRIGGER_NONE);
    e.trigger().score(kNan);
    e.trigger().threshold(kNan);
    e.trigger().frame(-1);
  }
  e.message(message);
  e.stamp_ns(transport::UnixNanos());
  (void)events_->Publish(e);
  if (options_.on_event) options_.on_event(r.key, kind, message);
}

void StationHost::Impl::Cue(Run& r, const dataset::TriggerRecord& t) {
  if (r.cfg.cue_command.empty()) return;
  if (cue_children_.size() >= kMaxCueProcesses) {
    std::fprintf(stderr, "%s: cue command skipped: %zu still running\n", r.key.c_str(),
                 cue_children_.size());
    return;
  }
  std::vector<std::string> env_strings;
  for (char** e = environ; *e != nullptr; ++e) env_strings.emplace_back(*e);
  env_strings.push_back("HILUMI_CUE_STATION=" + r.key);
  env_strings.push_back("HILUMI_CUE_KIND=" + t.kind);
  env_strings.push_back("HILUMI_CUE_SCORE=" + std::to_string(t.score));
  env_strings.push_back("HILUMI_CUE_THRESHOLD=" + std::to_string(t.threshold));
  std::vector<char*> envp;
  for (auto& s : env_strings) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::string sh = "/bin/sh", dash_c = "-c", cmd = r.cfg.cue_command;
  char* argv[] = {sh.data(), dash_c.data(), cmd.data(), nullptr};
  pid_t pid = 0;
  if (::posix_spawn(&pid, "/bin/sh", nullptr, nullptr, argv, envp.data()) == 0) {
    cue_children_.push_back(pid);
  } else {
    std::fprintf(stderr, "%s: cue command could not start\n", r.key.c_str());
  }
}

void StationHost::Impl::PublishStatus(Run& r, int64_t now_ns) {
  const auto now = Clock::now();
  const std::optional<msg::RoundState> round = CurrentRound();
  uint64_t spooled = r.rec ? r.rec->frames() : 0;
  if (r.tail_rec) spooled += r.tail_rec->frames();  // ended, taking its action tail
  for (const auto& [id, u] : r.uploads) spooled += u.segment.frames;
  for (const Run::Unsealed& u : r.unsealed) spooled += u.frames;
  // A segment waiting for room to be sealed shows in every status, whatever the state.
  std::string detail = r.detail;
  if (!r.unsealed.empty()) {
    detail += (detail.empty() ? "" : "; ") + std::to_string(r.unsealed.size()) +
              (r.unsealed.size() == 1 ? " segment" : " segments") +
              " not sealed (spool disk full?), trying every 5 s";
  }
  {
    std::lock_guard<std::mutex> lock(r.view_mu);
    StationView& v = r.view;
    v.key = r.key;
    static constexpr const char* kStates[] = {"idle", "observing", "recording", "uploading",
                                              "fault"};
    v.state = kStates[static_cast<int>(r.state)];
    v.detail = detail;
    v.round = round ? round->round() : 0;
    v.stream = r.lease ? StreamName(r.lease->stream) : "";
    v.tau_p = round ? round->tau_p() : kNan;
    v.tau_a = round ? round->tau_a() : kNan;
    v.lease_left = r.lease ? r.lease->left() : 0;
    v.frames_spooled = spooled;
    v.segments_unsealed = r.unsealed.size();
    // Views() shows whole steps only: a segment sealed mid-step is never shown next to
    // the state it was sealed from.
    r.published = v;
  }
  if (!r.status_dirty &&
      now - r.last_status < std::chrono::milliseconds(options_.status_every_ms)) {
    return;
  }
  r.status_dirty = false;
  r.last_status = now;
  msg::StationStatus s;
  s.station_key(r.key);
  s.site(r.cfg.site);
  s.station(r.cfg.station);
  s.operator_id(r.cfg.operator_id);
  s.state(r.state);
  s.detail(detail);
  s.round(round ? round->round() : 0);
  s.stream(r.lease ? r.lease->stream : msg::STREAM_BASE);
  s.frames_recorded(r.frames_round_recorded);
  s.frames_spooled(spooled);
  s.frames_acked(r.frames_round_acked);
  {
    std::lock_guard<std::mutex> lock(r.view_mu);
    s.last_energy_score(r.view.last_es);
    s.last_advantage(r.view.last_advantage);
  }
  s.stamp_ns(now_ns);
  (void)statuses_->Publish(s);
}

void StationHost::Impl::StopAll() {
  {
    std::lock_guard<std::mutex> lock(stop_mu_);
    if (stopped_) return;
    stopped_ = true;
  }
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
  if (runs_.empty() || !sender_) return;
  for (auto& r : runs_) {
    DrainInbox(*r);
    FinishRecording(*r, true, "the station stopped");
    SealTail(*r);
    ReturnLease(*r);
  }
  const auto end = Clock::now() + std::chrono::milliseconds(options_.drain_ms);
  while (Clock::now() < end) {
    bool pending = false;
    for (auto& r : runs_) {
      DrainInbox(*r);
      SendUploads(*r);
      pending = pending || !r->uploads.empty();
    }
    if (!pending) break;
    std::this_thread::sleep_for(20ms);
  }
  const int64_t now_ns = transport::UnixNanos();
  for (auto& r : runs_) {
    SetState(*r, msg::STATION_IDLE, "stopped");
    r->status_dirty = true;
    PublishStatus(*r, now_ns);
  }
  for (pid_t pid : cue_children_) ::waitpid(pid, nullptr, WNOHANG);
}

std::vector<StationView> StationHost::Impl::Views() const {
  std::vector<StationView> out;
  for (const auto& r : runs_) {
    std::lock_guard<std::mutex> lock(r->view_mu);
    out.push_back(r->published);
  }
  return out;
}

Status StationHost::Impl::MarkDone(const std::string& key) {
  for (const auto& r : runs_) {
    if (r->key == key) {
      Post(r->index, [](Run& run) { run.operator_done = true; });
      return Status::Ok();
    }
  }
  return NotFoundError("no station " + key + " in this process");
}

bool StationHost::Impl::Drained() const {
  for (const auto& r : runs_) {
    std::lock_guard<std::mutex> lock(r->view_mu);
    if (r->view.uploads_pending > 0 || r->view.frames_spooled > 0) return false;
  }
  return true;
}

Result<std::unique_ptr<StationHost>> StationHost::Create(transport::Participant& participant,
                                                         HostOptions options,
                                                         std::vector<StationConfig> stations) {
  auto impl = std::make_shared<Impl>(participant, std::move(options));
  HILUMI_RETURN_IF_ERROR(impl->Init(std::move(stations)));
  return std::unique_ptr<StationHost>(new StationHost(std::move(impl)));
}

StationHost::~StationHost() {
  if (impl_) impl_->StopAll();
}
void StationHost::Start() { impl_->Start(); }
void StationHost::Stop() { impl_->StopAll(); }
std::vector<StationView> StationHost::Views() const { return impl_->Views(); }
HostStats StationHost::stats() const { return impl_->stats(); }
bool StationHost::Drained() const { return impl_->Drained(); }
Status StationHost::MarkDone(const std::string& key) { return impl_->MarkDone(key); }

}  // namespace hilumi::stations
