// SegmentSender: see segment_transfer.h. One worker thread owns every
// transfer; Send() and the ack reader only hand it work through `inbox`.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>
#include <vector>

#include "hilumi/transport/addressed_writers.h"
#include "hilumi/transport/crc32c.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/segment_transfer.h"
#include "hilumi/transport/topics.h"
#include "segment_files.h"

namespace hilumi::transport {

using Clock = std::chrono::steady_clock;

struct SegmentSender::State {
  std::shared_ptr<ParticipantCore> core;
  Options options;
  AddressedWriters* manifests = nullptr;  // services of `core`
  AddressedWriters* chunks = nullptr;
  std::shared_ptr<ReaderCore> acks;
  std::string reply_to;
  std::string partition;

  struct Request {
    msg::SegmentManifest manifest;
    std::string path;
    Done done;
  };

  std::mutex mutex;  // guards what follows, down to the worker
  std::condition_variable cv;
  bool stopping = false;
  std::deque<Request> incoming;
  std::deque<msg::SegmentAck> inbox;
  std::set<std::string> queued_ids;  // ids queued or active (refuse duplicates)
  Stats stats;
  std::string debug;
  // Final answers not yet handed to their callback. The executor delivers
  // them; the destructor delivers what it has not (a participant destroyed
  // right after its sender must not lose them unrun).
  std::deque<std::pair<Done, Result<msg::SegmentAck>>> outbox;
  int delivering = 0;  // callbacks running on the executor now
  std::condition_variable delivered;
  std::thread worker;
  std::weak_ptr<State> self;

  void Loop();
  void Finish(Done& done, Result<msg::SegmentAck> result, const std::string& id, bool stored);
  // Runs the oldest undelivered callback, if any; false when there was none.
  bool DeliverOne(bool counted);
};

namespace {

enum class ChunkState : uint8_t { kUnsent, kSent, kHeld };

// A chunk whose publish failed is sent again this long after the failure
// (once an ack lists it as missing).
constexpr std::chrono::milliseconds kFailedPublishRetry{20};

struct Transfer {
  msg::SegmentManifest manifest;
  std::string path;
  SegmentSender::Done done;
  int fd = -1;
  bool heard = false;  // the receiver acknowledged the manifest at least once
  std::vector<ChunkState> state;
  std::vector<Clock::time_point> sent_at;
  std::vector<uint32_t> missing;  // from the latest ack, ascending
  size_t missing_at = 0;          // next entry of `missing` to look at
  Clock::time_point last_heard;   // of an ack, or when the manifest first went out
  Clock::time_point last_manifest;
  ~Transfer() {
    if (fd >= 0) ::close(fd);
  }
};

}  // namespace

void SegmentSender::State::Finish(Done& done, Result<msg::SegmentAck> result, const std::string& id,
                                  bool stored) {
  {
    std::lock_guard<std::mutex> lock(mutex);
    queued_ids.erase(id);
    if (result.ok()) ++(stored ? stats.stored : stats.rejected);
    outbox.emplace_back(std::move(done), std::move(result));
  }
  std::weak_ptr<State> weak = self;
  core->executor().Post([weak] {
    if (auto s = weak.lock()) s->DeliverOne(true);
  });
}

bool SegmentSender::State::DeliverOne(bool counted) {
  std::unique_lock<std::mutex> lock(mutex);
  if (outbox.empty()) return false;
  auto [cb, result] = std::move(outbox.front());
  outbox.pop_front();
  if (counted) ++delivering;
  lock.unlock();
  cb(std::move(result));
  cb = nullptr;
  if (counted) {
    lock.lock();
    --delivering;
    delivered.notify_all();
  }
  return true;
}

namespace {

// The next chunk of `t` never sent that the latest ack lists as missing.
std::optional<uint32_t> NextUnsent(Transfer& t) {
  while (t.missing_at < t.missing.size()) {
    const uint32_t c = t.missing[t.missing_at++];
    if (t.state[c] == ChunkState::kUnsent) return c;
  }
  return std::nullopt;
}

// Applies an ACK_INCOMPLETE. Chunks below the last listed one and not listed
// are held by the receiver; when the list is not cut short (it holds every
// missing chunk), every chunk not listed is held.
void ApplyIncomplete(Transfer& t, const msg::SegmentAck& ack) {
  t.heard = true;
  std::vector<uint32_t> missing;
  for (uint32_t c : ack.missing_chunks()) {
    if (c < t.state.size()) missing.push_back(c);
  }
  std::sort(missing.begin(), missing.end());
  missing.erase(std::unique(missing.begin(), missing.end()), missing.end());
  const bool whole_list = ack.chunks_received() + missing.size() >= t.state.size();
  const size_t known = whole_list ? t.state.size() : (missing.empty() ? 0 : missing.back());
  size_t m = 0;
  for (uint32_t c = 0; c < known; ++c) {
    while (m < missing.size() && missing[m] < c) ++m;
    if (m < missing.size() && missing[m] == c) {
      // Held before but missing now: the receiver restarted before a sync.
      if (t.state[c] == ChunkState::kHeld) t.state[c] = ChunkState::kUnsent;
    } else {
      t.state[c] = ChunkState::kHeld;
    }
  }
  t.missing = std::move(missing);
  t.missing_at = 0;
}

}  // namespace

void SegmentSender::State::Loop() {
  std::map<std::string, std::unique_ptr<Transfer>> active;
  std::vector<uint8_t> buffer(options.chunk_size);
  size_t round_robin = 0;
  while (true) {
    std::deque<Request> fresh;
    std::deque<msg::SegmentAck> acked;
    {
      std::unique_lock<std::mutex> lock(mutex);
      // Sleep until new work, an ack, the next re-announcement, or the next
      // chunk the latest ack lists as missing is due to be sent again (a
      // failed publish is due 20 ms after it failed).
      auto wake = Clock::now() + options.manifest_every;
      for (const auto& [id, t] : active) {
        wake = std::min(wake, std::max(t->last_manifest, t->last_heard) + options.manifest_every);
        for (uint32_t c : t->missing) {
          if (t->state[c] == ChunkState::kSent) {
            wake = std::min(wake, t->sent_at[c] + options.resend_after);
          }
        }
      }
      cv.wait_until(lock, wake, [&] { return stopping || !incoming.empty() || !inbox.empty(); });
      if (stopping) break;
      fresh.swap(incoming);
      acked.swap(inbox);
    }
    const auto now = Clock::now();

    // New transfers: the file's size and SHA-256 go into the manifest.
    for (Request& r : fresh) {
      auto t = std::make_unique<Transfer>();
      t->manifest = std::move(r.manifest);
      t->path = r.path;
      t->done = std::move(r.done);
      const std::string id = t->manifest.segment_id();
      auto opened = OpenForReading(t->path);
      Result<std::string> sha =
          opened.ok() ? Sha256OfFd(opened->fd, opened->size) : Result<std::string>(opened.status());
      if (opened.ok()) t->fd = opened->fd;
      if (!sha.ok()) {
        Finish(t->done, sha.status().WithContext("segment '" + id + "'"), id, false);
        continue;
      }
      const uint64_t size = opened->size;
      const auto count =
          static_cast<uint32_t>((size + options.chunk_size - 1) / options.chunk_size);
      t->manifest.byte_size(size);
      t->manifest.sha256(*sha);
      t->manifest.chunk_size(options.chunk_size);
      t->manifest.chunk_count(count);
      t->manifest.reply_to(reply_to);
      t->state.assign(count, ChunkState::kUnsent);
      t->sent_at.assign(count, Clock::time_point{});
      t->last_heard = now;
      active[id] = std::move(t);
    }

    // Acks: the final ones end their transfer.
    for (const msg::SegmentAck& ack : acked) {
      auto it = active.find(ack.segment_id());
      if (it == active.end()) continue;  // a late ack of a finished transfer
      Transfer& t = *it->second;
      t.last_heard = now;
      if (ack.code() == msg::ACK_STORED) {
        Finish(t.done, ack, ack.segment_id(), true);
        active.erase(it);
      } else if (ack.code() == msg::ACK_REJECTED) {
        Finish(t.done, ack, ack.segment_id(), false);
        active.erase(it);
      } else {
        ApplyIncomplete(t, ack);
      }
    }

    // Manifests: the first announcement, and again while the receiver is quiet.
    for (auto& [id, t] : active) {
      const bool never = t->last_manifest == Clock::time_point{};
      if (!never && now - std::max(t->last_manifest, t->last_heard) < options.manifest_every) {
        continue;
      }
      const bool published =
          manifests->Publish(partition, CdrSample(t->manifest), now + options.manifest_every).ok();
      t->last_manifest = now;
      std::lock_guard<std::mutex> lock(mutex);
      ++(published ? stats.manifests_sent : stats.publish_errors);  // failed: announced again
    }

    // Chunks. Sent again first, whatever the window: what the latest ack
    // still lists as missing `resend_after` after it was sent (lost with a
    // receiver that restarted; they hold the window until sent again). Then
    // new chunks, round robin over the transfers the receiver has answered,
    // while fewer than `window` are in flight.
    std::set<std::string> failed;
    const auto send = [&](Transfer& t, uint32_t c) {
      const uint64_t offset = uint64_t{c} * options.chunk_size;
      const auto length = static_cast<size_t>(
          std::min<uint64_t>(options.chunk_size, t.manifest.byte_size() - offset));
      Status read = ReadAt(t.fd, buffer.data(), length, offset, t.path);
      if (!read.ok()) {
        Finish(t.done, read, t.manifest.segment_id(), false);
        failed.insert(t.manifest.segment_id());
        return false;
      }
      msg::SegmentChunk chunk;
      chunk.segment_id(t.manifest.segment_id());
      chunk.index(c);
      chunk.offset(offset);
      chunk.data().assign(buffer.begin(), buffer.begin() + static_cast<std::ptrdiff_t>(length));
      chunk.crc32c(Crc32c(chunk.data()));
      // A failed publish (a full history past max_blocking_time; Fast DDS
      // 2.9 fails about 1 bulk write in 64 well before it) leaves the chunk
      // in flight: it is missing in the next ack and is sent again
      // kFailedPublishRetry after the failure, not resend_after (which is
      // for chunks lost on the way and would stall the transfer's end).
      const bool published =
          chunks->Publish(partition, CdrSample(chunk), now + options.resend_after).ok();
      const bool resend = t.state[c] == ChunkState::kSent;
      t.state[c] = ChunkState::kSent;
      t.sent_at[c] = published
                         ? now
                         : now - options.resend_after +
                               std::min<Clock::duration>(kFailedPublishRetry, options.resend_after);
      std::lock_guard<std::mutex> lock(mutex);
      if (!published) ++stats.publish_errors;
      ++(resend ? stats.chunks_resent : stats.chunks_sent);
      stats.bytes_sent += length;
      return true;
    };
    size_t in_flight = 0;
    std::vector<Transfer*> order;
    for (const auto& [id, t] : active) {
      if (!t->heard) continue;
      order.push_back(t.get());
      for (uint32_t c : t->missing) {
        if (t->state[c] == ChunkState::kSent && now - t->sent_at[c] >= options.resend_after &&
            !send(*t, c)) {
          break;
        }
      }
      for (ChunkState st : t->state) in_flight += st == ChunkState::kSent;
    }
    for (size_t idle = 0; in_flight < options.window && idle < order.size(); ++round_robin) {
      Transfer& t = *order[round_robin % order.size()];
      const std::optional<uint32_t> c =
          failed.count(t.manifest.segment_id()) > 0 ? std::nullopt : NextUnsent(t);
      if (!c) {
        ++idle;
        continue;
      }
      idle = 0;
      if (send(t, *c)) ++in_flight;
    }
    for (const std::string& id : failed) active.erase(id);
    std::lock_guard<std::mutex> lock(mutex);
    stats.active = active.size() + incoming.size();
    debug.clear();
    for (const auto& [id, t] : active) {
      size_t unsent = 0, sent = 0, held = 0;
      for (ChunkState st : t->state) {
        unsent += st == ChunkState::kUnsent;
        sent += st == ChunkState::kSent;
        held += st == ChunkState::kHeld;
      }
      debug += id + ": heard " + std::to_string(t->heard) + " unsent " + std::to_string(unsent) +
               " sent " + std::to_string(sent) + " held " + std::to_string(held) + " missing " +
               std::to_string(t->missing.size()) + " at " + std::to_string(t->missing_at) +
               " in_flight " + std::to_string(in_flight) + "\n";
    }
  }
  // Stopping: every unfinished transfer ends, once, with UNAVAILABLE.
  for (auto& [id, t] : active) {
    Finish(t->done, UnavailableError("segment '" + id + "': sender stopped before it was stored"),
           id, false);
  }
  std::deque<Request> never_started;
  {
    std::lock_guard<std::mutex> lock(mutex);
    never_started.swap(incoming);
  }
  for (Request& r : never_started) {
    Finish(r.done,
           UnavailableError("segment '" + r.manifest.segment_id() +
                            "': sender stopped before it was sent"),
           r.manifest.segment_id(), false);
  }
}

Result<std::unique_ptr<SegmentSender>> SegmentSender::Create(Participant& participant,
                                                             Options options) {
  HILUMI_RETURN_IF_ERROR(ValidateEndpointId(options.receiver_id, "segment receiver id"));
  if (options.chunk_size < 1024 || options.chunk_size > (1u << 20)) {
    return InvalidArgumentError("segment chunk_size is " + std::to_string(options.chunk_size) +
                                ", expected 1 KiB..1 MiB");
  }
  const int history = SettingsFor(QosProfile::kBulk).max_samples;
  if (options.window == 0 || options.window > static_cast<size_t>(history * 3 / 4)) {
    return InvalidArgumentError("segment window is " + std::to_string(options.window) +
                                ", expected 1.." + std::to_string(history * 3 / 4) +
                                " (below the bulk history of " + std::to_string(history) + ")");
  }
  if (options.resend_after.count() <= 0 || options.manifest_every.count() <= 0) {
    return InvalidArgumentError("segment resend_after and manifest_every must be > 0 ms");
  }
  auto state = std::make_shared<State>();
  state->self = state;
  state->core = participant.core();
  state->options = options;
  state->partition = ServerPartition(options.receiver_id);
  state->reply_to = ReplyPartition(state->core->incarnation());
  ParticipantCore& core = *state->core;
  HILUMI_ASSIGN_OR_RETURN(state->manifests,
                          core.Service<AddressedWriters>(topics::kSegmentManifest.name, [&] {
                            AddressedWriters::Options o;
                            o.probe = SerializeCdr(msg::SegmentManifest());  // empty id: ignored
                            return AddressedWriters::Create(
                                core, SpecFor<msg::SegmentManifest>(topics::kSegmentManifest), o);
                          }));
  HILUMI_ASSIGN_OR_RETURN(
      state->chunks, core.Service<AddressedWriters>(topics::kSegmentChunk.name, [&] {
        AddressedWriters::Options o;
        o.probe = SerializeCdr(msg::SegmentChunk());
        return AddressedWriters::Create(core, SpecFor<msg::SegmentChunk>(topics::kSegmentChunk), o);
      }));
  std::weak_ptr<State> weak = state;
  ReaderCore::Handlers handlers;
  handlers.on_sample = [weak](std::span<const uint8_t> bytes, const SampleInfo&) {
    msg::SegmentAck ack;
    if (!DeserializeCdr(bytes, &ack).ok()) return false;
    if (ack.segment_id().empty()) return true;  // a probe
    if (auto s = weak.lock()) {
      {
        std::lock_guard<std::mutex> lock(s->mutex);
        if (s->inbox.size() >= 4096) s->inbox.pop_front();  // the newest ack says the most
        s->inbox.push_back(std::move(ack));
        ++s->stats.acks_received;
      }
      s->cv.notify_one();
    }
    return true;
  };
  HILUMI_ASSIGN_OR_RETURN(
      state->acks,
      ReaderCore::Create(core, SpecFor<msg::SegmentAck>(topics::kSegmentAck, {state->reply_to}),
                         std::move(handlers)));
  state->worker = std::thread([raw = state.get()] { raw->Loop(); });
  return std::unique_ptr<SegmentSender>(new SegmentSender(std::move(state)));
}

SegmentSender::~SegmentSender() {
  state_->acks->Close();
  {
    std::lock_guard<std::mutex> lock(state_->mutex);
    state_->stopping = true;
  }
  state_->cv.notify_all();
  state_->worker.join();
  // Every answer not yet delivered runs here, on the destroying thread; then
  // wait for those the executor is running (unless this is one of them).
  while (state_->DeliverOne(false)) {
  }
  if (!state_->core->executor().InExecutorThread()) {
    std::unique_lock<std::mutex> lock(state_->mutex);
    state_->delivered.wait(lock, [&] { return state_->delivering == 0; });
  }
}

Status SegmentSender::Send(msg::SegmentManifest manifest, const std::string& path, Done done) {
  HILUMI_RETURN_IF_ERROR(ValidateSegmentId(manifest.segment_id()));
  if (!done) return InvalidArgumentError("segment sender: no done callback");
  {
    std::lock_guard<std::mutex> lock(state_->mutex);
    if (state_->queued_ids.count(manifest.segment_id()) > 0) {
      return AlreadyExistsError("segment '" + manifest.segment_id() + "' is already being sent");
    }
    if (state_->queued_ids.size() >= state_->options.max_transfers) {
      return ResourceExhaustedError(std::to_string(state_->options.max_transfers) +
                                    " segments already queued or being sent");
    }
    state_->queued_ids.insert(manifest.segment_id());
    state_->incoming.push_back(State::Request{std::move(manifest), path, std::move(done)});
  }
  state_->cv.notify_one();
  return Status::Ok();
}

std::string SegmentSender::DebugState() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->debug;
}

SegmentSender::Stats SegmentSender::stats() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->stats;
}

}  // namespace hilumi::transport
