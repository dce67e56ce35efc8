// SegmentReceiver: see segment_transfer.h. The executor only decodes
// manifests and chunks into a bounded inbox; one worker thread owns the
// partial files, the journal writes, the syncs and the acks.
//
// On disk, under options.dir:
//   stored.index             one line per stored segment: "<sha256> <frames> <id>"
//   partial/<name>.data      the segment's bytes as they arrive (name: SegmentFileName)
//   partial/<name>.meta      its manifest (CDR), to check a resumed upload is the same
//   partial/<name>.journal   uint32 chunk indices, appended only after the data is synced
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>
#include <variant>
#include <vector>

#include "hilumi/base/file_util.h"
#include "hilumi/transport/addressed_writers.h"
#include "hilumi/transport/crc32c.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/segment_transfer.h"
#include "hilumi/transport/topics.h"
#include "segment_files.h"

namespace hilumi::transport {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr size_t kMaxMissingListed = 256;  // per ack (the lowest missing chunks)
constexpr size_t kMaxQueuedManifests = 1024;
constexpr size_t kMaxIndexBytes = size_t{1} << 30;  // stored.index: ~100 bytes a segment
constexpr size_t kMaxMetaBytes = 1 << 20;           // one manifest in CDR

struct Partial {
  msg::SegmentManifest manifest;
  std::string base;  // partial/<name>
  int data_fd = -1;
  int journal_fd = -1;
  std::vector<bool> durable;  // synced and journalled
  std::vector<bool> written;  // written, maybe not synced yet
  uint32_t durable_count = 0;
  std::vector<uint32_t> unsynced;
  bool ack_due = false;
  Clock::time_point last_activity;
  // Deferred by the handler ("not now"): not asked again before deferred_until, which
  // backs off from 1 s, doubling to 30 s, so a lasting failure costs little.
  Clock::time_point deferred_until;
  std::chrono::milliseconds defer_backoff{0};
  std::string deferred_why;
  bool handling = false;  // its handler runs now on a handler thread
  ~Partial() {
    if (data_fd >= 0) ::close(data_fd);
    if (journal_fd >= 0) ::close(journal_fd);
  }
};

struct StoredEntry {
  std::string sha256;
  uint32_t frames = 0;
};

bool SameUpload(const msg::SegmentManifest& a, const msg::SegmentManifest& b) {
  return a.sha256() == b.sha256() && a.byte_size() == b.byte_size() &&
         a.chunk_size() == b.chunk_size() && a.chunk_count() == b.chunk_count();
}

}  // namespace

struct SegmentReceiver::State {
  std::shared_ptr<ParticipantCore> core;
  Options options;
  OnSegment on_segment;
  AddressedWriters* acks = nullptr;
  std::shared_ptr<ReaderCore> manifest_reader;
  std::shared_ptr<ReaderCore> chunk_reader;

  std::mutex mutex;  // guards what follows, down to the worker
  std::condition_variable cv;
  bool stopping = false;
  std::deque<msg::SegmentManifest> manifests;
  std::deque<msg::SegmentChunk> chunks;
  Stats stats;
  std::thread worker;
  // Handler threads (options.handler_threads): complete segments to handle, and their
  // answers for the worker. Bounded: a segment is queued only while its partial is kept,
  // and partials being handled are not evicted, so at most one entry per partial.
  struct Job {
    msg::SegmentManifest manifest;
    std::string path;
  };
  struct Answer {
    std::string segment_id;
    Result<uint32_t> frames;
  };
  std::deque<Job> jobs;
  std::deque<Answer> answers;
  std::condition_variable jobs_cv;
  std::vector<std::thread> handlers;

  // Worker-only state.
  std::map<std::string, StoredEntry> stored;
  std::map<std::string, std::unique_ptr<Partial>> partial;

  void Loop();
  Status LoadIndex();
  void HandleManifest(const msg::SegmentManifest& m);
  void HandleChunk(const msg::SegmentChunk& c);
  Partial* OpenPartial(const msg::SegmentManifest& m, bool create);
  void Commit();
  void Complete(Partial& p);
  void Finish(Partial& p, Result<uint32_t> frames);
  void HandlerLoop();
  void Discard(const std::string& id);
  void Ack(const msg::SegmentManifest& m, msg::AckCode code, const std::string& error,
           uint32_t frames, const Partial* p);
  void Count(uint64_t Stats::*field) {
    std::lock_guard<std::mutex> lock(mutex);
    ++(stats.*field);
  }
};

Status SegmentReceiver::State::LoadIndex() {
  const std::string path = options.dir + "/stored.index";
  auto bytes = ReadFileBytes(path, kMaxIndexBytes);
  if (!bytes.ok()) {
    if (bytes.status().code() == StatusCode::kNotFound) return Status::Ok();
    return bytes.status().WithContext("segment receiver index");
  }
  // A kill during an append leaves a torn last line: cut it off, so the next
  // append starts a line of its own (that segment was never acknowledged).
  const size_t whole = bytes->rfind('\n') == std::string::npos ? 0 : bytes->rfind('\n') + 1;
  if (whole != bytes->size() && ::truncate(path.c_str(), static_cast<off_t>(whole)) != 0) {
    return DataLossError("segment receiver: cannot cut the torn last line of '" + path +
                         "': " + std::strerror(errno));
  }
  std::istringstream in(bytes->substr(0, whole));
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    StoredEntry e;
    std::string id;
    if (!(fields >> e.sha256 >> e.frames >> id) || e.sha256.size() != 64) {
      return DataLossError("segment receiver: '" + path + "' has a malformed line: '" + line + "'");
    }
    stored[id] = e;
  }
  return Status::Ok();
}

void SegmentReceiver::State::Ack(const msg::SegmentManifest& m, msg::AckCode code,
                                 const std::string& error, uint32_t frames, const Partial* p) {
  if (m.reply_to().rfind("hilumi.reply.", 0) != 0) return;  // nowhere to answer
  msg::SegmentAck ack;
  ack.segment_id(m.segment_id());
  ack.site(m.site());
  ack.station(m.station());
  ack.code(code);
  ack.error(error);
  ack.frames_counted(frames);
  ack.stamp_ns(UnixNanos());
  ack.epoch(options.epoch);
  if (p != nullptr) {
    ack.chunks_received(p->durable_count);
    for (uint32_t c = 0; c < p->durable.size() && ack.missing_chunks().size() < kMaxMissingListed;
         ++c) {
      if (!p->durable[c]) ack.missing_chunks().push_back(c);
    }
  } else if (code == msg::ACK_STORED) {
    ack.chunks_received(m.chunk_count());
  }
  (void)acks->Publish(m.reply_to(), CdrSample(ack), Clock::now() + std::chrono::seconds(5));
  Count(&Stats::acks_sent);
}

Partial* SegmentReceiver::State::OpenPartial(const msg::SegmentManifest& m, bool create) {
  auto it = partial.find(m.segment_id());
  if (it != partial.end()) return it->second.get();
  const std::string base = options.dir + "/partial/" + SegmentFileName(m.segment_id());
  // A manifest on disk from before a restart: resume if it is the same upload.
  msg::SegmentManifest on_disk;
  bool resume = false;
  if (auto meta = ReadFileBytes(base + ".meta", kMaxMetaBytes); meta.ok()) {
    const std::span<const uint8_t> bytes(reinterpret_cast<const uint8_t*>(meta->data()),
                                         meta->size());
    resume = DeserializeCdr(bytes, &on_disk).ok() && SameUpload(on_disk, m);
  }
  if (!resume && !create) return nullptr;
  if (partial.size() >= options.max_partial) {
    // Evict the least recently active from memory; its files stay and resume. One being
    // handled stays (its handler holds its file); if all are, none is evicted.
    auto oldest = partial.end();
    for (auto at = partial.begin(); at != partial.end(); ++at) {
      if (!at->second->handling &&
          (oldest == partial.end() || at->second->last_activity < oldest->second->last_activity)) {
        oldest = at;
      }
    }
    if (oldest != partial.end()) partial.erase(oldest);
  }
  auto p = std::make_unique<Partial>();
  p->manifest = m;
  p->base = base;
  p->durable.assign(m.chunk_count(), false);
  p->written.assign(m.chunk_count(), false);
  p->last_activity = Clock::now();
  const int flags = O_RDWR | O_CREAT | O_CLOEXEC | (resume ? 0 : O_TRUNC);
  p->data_fd = ::open((base + ".data").c_str(), flags, 0644);
  p->journal_fd = ::open((base + ".journal").c_str(), flags | O_APPEND, 0644);
  if (p->data_fd < 0 || p->journal_fd < 0) return nullptr;
  if (resume) {
    // Every journalled index was synced before it was written down. A kill
    // during an append may leave a torn last entry: cut it off first, so
    // later appends stay aligned.
    struct stat st {};
    if (::fstat(p->journal_fd, &st) != 0 ||
        ::ftruncate(p->journal_fd,
                    st.st_size - st.st_size % static_cast<off_t>(sizeof(uint32_t))) != 0) {
      return nullptr;
    }
    uint32_t index;
    while (::read(p->journal_fd, &index, sizeof(index)) == sizeof(index)) {
      if (index < p->durable.size() && !p->durable[index]) {
        p->durable[index] = p->written[index] = true;
        ++p->durable_count;
      }
    }
  } else {
    const std::vector<uint8_t> meta = SerializeCdr(m);
    if (!WriteFileAtomically(
             base + ".meta",
             std::string_view(reinterpret_cast<const char*>(meta.data()), meta.size()))
             .ok() ||
        ::ftruncate(p->data_fd, static_cast<off_t>(m.byte_size())) != 0) {
      return nullptr;
    }
    (void)SyncDirectory(options.dir + "/partial");
  }
  Partial* raw = p.get();
  partial[m.segment_id()] = std::move(p);
  {
    std::lock_guard<std::mutex> lock(mutex);
    stats.partial = partial.size();
  }
  return raw;
}

void SegmentReceiver::State::Discard(const std::string& id) {
  auto it = partial.find(id);
  std::string base = options.dir + "/partial/" + SegmentFileName(id);
  if (it != partial.end()) partial.erase(it);
  for (const char* ext : {".data", ".meta", ".journal"}) ::unlink((base + ext).c_str());
  std::lock_guard<std::mutex> lock(mutex);
  stats.partial = partial.size();
}

void SegmentReceiver::State::HandleManifest(const msg::SegmentManifest& m) {
  if (m.segment_id().empty()) return;  // a probe
  Status bad = ValidateSegmentId(m.segment_id());
  const uint64_t chunk = m.chunk_size();
  if (bad.ok() &&
      (m.sha256().size() != 64 || m.byte_size() > options.max_segment_bytes || chunk < 1024 ||
       chunk > (1u << 20) || m.chunk_count() != (m.byte_size() + chunk - 1) / chunk)) {
    bad = InvalidArgumentError("manifest of segment '" + m.segment_id() +
                               "' is inconsistent: " + std::to_string(m.byte_size()) +
                               " bytes in " + std::to_string(m.chunk_count()) + " chunks of " +
                               std::to_string(chunk) + " (max " +
                               std::to_string(options.max_segment_bytes) + " bytes), sha256 of " +
                               std::to_string(m.sha256().size()) + " characters");
  }
  if (!bad.ok()) {
    Count(&Stats::segments_rejected);
    Ack(m, msg::ACK_REJECTED, bad.message(), 0, nullptr);
    return;
  }
  if (auto s = stored.find(m.segment_id()); s != stored.end()) {
    if (s->second.sha256 == m.sha256()) {
      Ack(m, msg::ACK_STORED, "", s->second.frames, nullptr);  // idempotent: again
    } else {
      Count(&Stats::segments_rejected);
      Ack(m, msg::ACK_REJECTED,
          "segment '" + m.segment_id() + "' is already stored with SHA-256 " + s->second.sha256 +
              ", this upload has " + m.sha256() + "; a segment id must never be reused",
          0, nullptr);
    }
    return;
  }
  if (auto it = partial.find(m.segment_id()); it != partial.end() && it->second->handling) {
    // Its handler runs now: the answer comes when it returns (a re-sealed upload is taken
    // after that, as the sender keeps announcing).
    it->second->manifest.reply_to(m.reply_to());
    it->second->last_activity = Clock::now();
    Ack(it->second->manifest, msg::ACK_INCOMPLETE, "", 0, it->second.get());
    return;
  }
  if (auto it = partial.find(m.segment_id());
      it != partial.end() && !SameUpload(it->second->manifest, m)) {
    Discard(m.segment_id());  // the sender re-sealed it: start over
  }
  Partial* p = OpenPartial(m, /*create=*/true);
  if (p == nullptr) {
    Ack(m, msg::ACK_INCOMPLETE, "receiver cannot create its partial files", 0, nullptr);
    return;
  }
  p->manifest.reply_to(m.reply_to());  // a restarted sender answers elsewhere
  p->last_activity = Clock::now();
  if (p->durable_count == p->manifest.chunk_count() && Clock::now() < p->deferred_until) {
    Ack(p->manifest, msg::ACK_INCOMPLETE, p->deferred_why, 0, p);  // still backing off
  } else if (p->durable_count == p->manifest.chunk_count()) {
    Complete(*p);
  } else {
    Ack(p->manifest, msg::ACK_INCOMPLETE, "", 0, p);
  }
}

void SegmentReceiver::State::HandleChunk(const msg::SegmentChunk& c) {
  if (c.segment_id().empty()) return;  // a probe
  auto it = partial.find(c.segment_id());
  Partial* p = it == partial.end() ? nullptr : it->second.get();
  if (p == nullptr) {
    // After a restart or an eviction the manifest on disk is enough.
    msg::SegmentManifest m;
    m.segment_id(c.segment_id());
    if (auto meta = ReadFileBytes(
            options.dir + "/partial/" + SegmentFileName(c.segment_id()) + ".meta", kMaxMetaBytes);
        meta.ok() &&
        DeserializeCdr(
            std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(meta->data()), meta->size()),
            &m)
            .ok()) {
      p = OpenPartial(m, /*create=*/false);
    }
  }
  if (p == nullptr) {
    Count(&Stats::chunks_unknown);
    return;
  }
  const msg::SegmentManifest& m = p->manifest;
  const uint64_t expected_offset = uint64_t{c.index()} * m.chunk_size();
  const uint64_t expected_size =
      c.index() < m.chunk_count()
          ? std::min<uint64_t>(m.chunk_size(), m.byte_size() - expected_offset)
          : 0;
  if (c.index() >= m.chunk_count() || c.offset() != expected_offset ||
      c.data().size() != expected_size || Crc32c(c.data()) != c.crc32c()) {
    Count(&Stats::chunks_corrupt);
    return;
  }
  if (p->written[c.index()]) {
    Count(&Stats::chunks_duplicate);
    return;
  }
  if (!WriteAt(p->data_fd, c.data().data(), c.data().size(), c.offset(), p->base + ".data").ok()) {
    Count(&Stats::chunks_dropped);  // e.g. disk full: it stays missing and comes again
    return;
  }
  p->written[c.index()] = true;
  p->unsynced.push_back(c.index());
  p->last_activity = Clock::now();
}

void SegmentReceiver::State::Commit() {
  std::vector<Partial*> finished;
  for (auto& [id, p] : partial) {
    if (p->unsynced.empty()) continue;
    // Data first, then the journal that says it is there.
    if (!SyncData(p->data_fd, p->base + ".data").ok()) continue;
    const auto bytes = p->unsynced.size() * sizeof(uint32_t);
    const off_t before = ::lseek(p->journal_fd, 0, SEEK_END);
    if (::write(p->journal_fd, p->unsynced.data(), bytes) != static_cast<ssize_t>(bytes) ||
        !SyncData(p->journal_fd, p->base + ".journal").ok()) {
      // The next commit retries; nothing is acked before it is durable. A
      // short write is cut off first, so later entries stay aligned.
      if (before >= 0) (void)!::ftruncate(p->journal_fd, before);
      continue;
    }
    for (uint32_t c : p->unsynced) {
      if (!p->durable[c]) {
        p->durable[c] = true;
        ++p->durable_count;
      }
    }
    {
      std::lock_guard<std::mutex> lock(mutex);
      stats.chunks_stored += p->unsynced.size();
    }
    p->unsynced.clear();
    p->ack_due = true;
    if (p->durable_count == p->manifest.chunk_count()) finished.push_back(p.get());
  }
  for (Partial* p : finished) {
    p->ack_due = false;
    Complete(*p);  // may erase it from `partial`
  }
  for (auto& [id, p] : partial) {
    if (!p->ack_due) continue;
    p->ack_due = false;
    Ack(p->manifest, msg::ACK_INCOMPLETE, "", 0, p.get());
  }
}

void SegmentReceiver::State::Complete(Partial& p) {
  const msg::SegmentManifest m = p.manifest;
  auto sha = Sha256OfFd(p.data_fd, m.byte_size());
  if (!sha.ok() || *sha != m.sha256()) {
    Count(&Stats::segments_rejected);
    Ack(m, msg::ACK_REJECTED,
        "SHA-256 of the assembled segment '" + m.segment_id() + "' is " +
            (sha.ok() ? *sha : sha.status().ToString()) + ", its manifest says " + m.sha256(),
        0, nullptr);
    Discard(m.segment_id());
    return;
  }
  if (!handlers.empty()) {
    p.handling = true;
    {
      std::lock_guard<std::mutex> lock(mutex);
      jobs.push_back(Job{m, p.base + ".data"});
    }
    jobs_cv.notify_one();
    return;  // Finish() runs on the worker once the answer is back
  }
  Finish(p, on_segment(m, p.base + ".data"));
}

void SegmentReceiver::State::HandlerLoop() {
  while (true) {
    Job job;
    {
      std::unique_lock<std::mutex> lock(mutex);
      jobs_cv.wait(lock, [&] { return stopping || !jobs.empty(); });
      if (stopping) return;  // what is queued is handled again after a restart
      job = std::move(jobs.front());
      jobs.pop_front();
    }
    Result<uint32_t> frames = on_segment(job.manifest, job.path);
    {
      std::lock_guard<std::mutex> lock(mutex);
      answers.push_back(Answer{job.manifest.segment_id(), std::move(frames)});
    }
    cv.notify_one();
  }
}

// What follows the handler's answer for a complete, verified segment (worker thread).
void SegmentReceiver::State::Finish(Partial& p, Result<uint32_t> frames) {
  p.handling = false;
  const msg::SegmentManifest m = p.manifest;
  if (!frames.ok() && frames.status().code() == StatusCode::kUnavailable) {
    // Not now: the complete partial stays, and a later announcement of the
    // manifest runs the handler again, after the back-off.
    Count(&Stats::segments_deferred);
    p.defer_backoff = std::min<std::chrono::milliseconds>(
        std::chrono::seconds(30),
        std::max<std::chrono::milliseconds>(std::chrono::seconds(1), 2 * p.defer_backoff));
    p.deferred_until = Clock::now() + p.defer_backoff;
    p.deferred_why = frames.status().message();
    Ack(m, msg::ACK_INCOMPLETE, p.deferred_why, 0, &p);
    return;
  }
  if (!frames.ok()) {
    Count(&Stats::segments_rejected);
    Ack(m, msg::ACK_REJECTED, frames.status().message(), 0, nullptr);
    Discard(m.segment_id());
    return;
  }
  // Recorded, durably, before the ack and before the partial files go. A
  // crash before the record means the handler runs again for this upload
  // (it is idempotent); after it, the next manifest is answered from here.
  const std::string line = m.sha256() + " " + std::to_string(*frames) + " " + m.segment_id() + "\n";
  const std::string index = options.dir + "/stored.index";
  const int fd = ::open(index.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  const bool written =
      fd >= 0 && ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size());
  const Status synced = fd >= 0 && written ? SyncData(fd, index) : Status::Ok();
  if (fd >= 0) ::close(fd);
  if (!written || !synced.ok()) {
    // Not acknowledged: the partial stays complete and the next manifest
    // tries again. Counted, so a full disk is visible.
    Count(&Stats::index_errors);
    return;
  }
  stored[m.segment_id()] = StoredEntry{m.sha256(), *frames};
  Discard(m.segment_id());
  Count(&Stats::segments_stored);
  Ack(m, msg::ACK_STORED, "", *frames, nullptr);
}

void SegmentReceiver::State::Loop() {
  auto next_commit = Clock::now() + options.sync_every;
  while (true) {
    std::deque<msg::SegmentManifest> ms;
    std::deque<msg::SegmentChunk> cs;
    std::deque<Answer> as;
    bool pending = false;
    for (const auto& [id, p] : partial) pending |= !p->unsynced.empty();
    {
      std::unique_lock<std::mutex> lock(mutex);
      auto ready = [&] {
        return stopping || !manifests.empty() || !chunks.empty() || !answers.empty();
      };
      if (pending) {
        cv.wait_until(lock, next_commit, ready);
      } else {
        cv.wait(lock, ready);
        next_commit = Clock::now() + options.sync_every;
      }
      if (stopping) break;
      ms.swap(manifests);
      cs.swap(chunks);
      as.swap(answers);
    }
    for (auto& a : as) {
      // A partial being handled is never evicted or discarded, so it is still here.
      auto it = partial.find(a.segment_id);
      if (it != partial.end()) Finish(*it->second, std::move(a.frames));
    }
    for (const auto& m : ms) HandleManifest(m);
    size_t unsynced = 0;
    for (const auto& c : cs) HandleChunk(c);
    for (const auto& [id, p] : partial) unsynced += p->unsynced.size();
    // Group commit: when the period is up, or when enough chunks wait that
    // the sender's window would otherwise stall for the rest of the period.
    if (unsynced > 0 && (Clock::now() >= next_commit || unsynced >= options.commit_chunks)) {
      Commit();
      next_commit = Clock::now() + options.sync_every;
    }
  }
  Commit();  // what arrived is made durable before stopping
}

Result<std::unique_ptr<SegmentReceiver>> SegmentReceiver::Create(Participant& participant,
                                                                 Options options,
                                                                 OnSegment on_segment) {
  HILUMI_RETURN_IF_ERROR(ValidateEndpointId(options.receiver_id, "segment receiver id"));
  if (options.dir.empty()) return InvalidArgumentError("segment receiver: no directory given");
  if (!on_segment) return InvalidArgumentError("segment receiver: no on_segment handler");
  if (options.queue == 0 || options.max_partial == 0 || options.sync_every.count() <= 0 ||
      options.commit_chunks == 0) {
    return InvalidArgumentError(
        "segment receiver: queue, max_partial, sync_every and commit_chunks must be > 0");
  }
  std::error_code ec;
  fs::create_directories(options.dir + "/partial", ec);
  if (ec) {
    return FailedPreconditionError("segment receiver: cannot create '" + options.dir +
                                   "/partial': " + ec.message());
  }
  auto state = std::make_shared<State>();
  state->core = participant.core();
  state->options = options;
  state->on_segment = std::move(on_segment);
  HILUMI_RETURN_IF_ERROR(state->LoadIndex());
  ParticipantCore& core = *state->core;
  HILUMI_ASSIGN_OR_RETURN(
      state->acks, core.Service<AddressedWriters>(topics::kSegmentAck.name, [&] {
        AddressedWriters::Options o;
        o.probe = SerializeCdr(msg::SegmentAck());  // empty id: ignored
        return AddressedWriters::Create(core, SpecFor<msg::SegmentAck>(topics::kSegmentAck), o);
      }));
  const std::vector<std::string> partition = {ServerPartition(options.receiver_id)};
  std::weak_ptr<State> weak = state;
  ReaderCore::Handlers on_manifest;
  on_manifest.on_sample = [weak](std::span<const uint8_t> bytes, const SampleInfo&) {
    msg::SegmentManifest m;
    if (!DeserializeCdr(bytes, &m).ok()) return false;
    auto s = weak.lock();
    if (!s) return true;
    {
      std::lock_guard<std::mutex> lock(s->mutex);
      if (s->manifests.size() >= kMaxQueuedManifests) {
        s->manifests.pop_front();  // its sender announces again
        ++s->stats.manifests_dropped;
      }
      s->manifests.push_back(std::move(m));
    }
    s->cv.notify_one();
    return true;
  };
  ReaderCore::Handlers on_chunk;
  on_chunk.on_sample = [weak](std::span<const uint8_t> bytes, const SampleInfo&) {
    msg::SegmentChunk c;
    if (!DeserializeCdr(bytes, &c).ok()) return false;
    auto s = weak.lock();
    if (!s) return true;
    {
      std::lock_guard<std::mutex> lock(s->mutex);
      if (s->chunks.size() >= s->options.queue) {
        ++s->stats.chunks_dropped;  // counted; missing in the next ack, sent again
        return true;
      }
      s->chunks.push_back(std::move(c));
    }
    s->cv.notify_one();
    return true;
  };
  HILUMI_ASSIGN_OR_RETURN(
      state->manifest_reader,
      ReaderCore::Create(core, SpecFor<msg::SegmentManifest>(topics::kSegmentManifest, partition),
                         std::move(on_manifest)));
  HILUMI_ASSIGN_OR_RETURN(
      state->chunk_reader,
      ReaderCore::Create(core, SpecFor<msg::SegmentChunk>(topics::kSegmentChunk, partition),
                         std::move(on_chunk)));
  // The handler threads first: the worker reads `handlers` without a lock.
  for (size_t i = 0; i < state->options.handler_threads; ++i) {
    state->handlers.emplace_back([raw = state.get()] { raw->HandlerLoop(); });
  }
  state->worker = std::thread([raw = state.get()] { raw->Loop(); });
  return std::unique_ptr<SegmentReceiver>(new SegmentReceiver(std::move(state)));
}

SegmentReceiver::~SegmentReceiver() {
  state_->manifest_reader->Close();
  state_->chunk_reader->Close();
  {
    std::lock_guard<std::mutex> lock(state_->mutex);
    state_->stopping = true;
  }
  state_->cv.notify_all();
  state_->jobs_cv.notify_all();
  state_->worker.join();
  // A handler running now finishes its call (its answer is not recorded: after a restart
  // the segment is handled again, which the handler answers idempotently).
  for (std::thread& t : state_->handlers) t.join();
}

SegmentReceiver::Stats SegmentReceiver::stats() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->stats;
}

}  // namespace hilumi::transport
