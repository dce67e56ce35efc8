// Reliable, resumable upload of sealed segment files from stations to the
// coordinator over hilumi/segment_manifest, hilumi/segment_chunk and
// hilumi/segment_ack (protocol in docs/topics.md, "Segment transfer").
//
// The sender announces a manifest (size, SHA-256, chunking), then sends
// chunks with a CRC-32C each, keeping at most `window` chunks sent but not yet
// durably stored by the receiver (over all its transfers together). The
// receiver writes chunks to a partial file, makes them durable in groups
// (fdatasync, then a journal of the chunk indices), and acknowledges what is
// durable: chunks_received and the lowest missing chunks. A chunk still
// missing `resend_after` after it was sent is sent again; while no ack comes
// the manifest is announced again, so a receiver that restarted rebuilds its
// state from its journal and says what it lacks, and a sender that restarted
// (sending the same file again) only sends that. When every chunk is there
// the receiver checks the SHA-256 of the whole file and hands it to its
// application (the coordinator), which stores and counts it or rejects it.
//
// Idempotent: a segment id already stored with the same SHA-256 is
// acknowledged ACK_STORED again without a byte being sent; with another
// SHA-256 it is rejected, loudly. Nothing is dropped silently: a chunk that
// fails its CRC, arrives for an unknown segment or finds the receiver's queue
// full is counted and will be missing in the next ack.
//
// Resource limits are the same on both vendors: the bulk QoS caps every
// reader and writer history at 64 samples, and the sender's window (32 by
// default) keeps below it. Cyclone writers then never fail; Fast DDS 2.9
// still fails about 1 bulk write in 64 (docs/performance.md), and such a
// chunk is sent again 20 ms later, as soon as an ack lists it as missing,
// rather than after resend_after.
//
// Ownership: both keep their participant alive. Threading: each has one
// worker thread for file and DDS I/O (it never blocks the participant's
// executor); every method is thread-safe; `done` callbacks run on the
// participant's executor, except those still undelivered when the sender is
// destroyed: they run on the destroying thread before ~SegmentSender returns,
// and no callback runs after it returns.
#ifndef HILUMI_TRANSPORT_SEGMENT_TRANSFER_H_
#define HILUMI_TRANSPORT_SEGMENT_TRANSFER_H_

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/transport/participant.h"

namespace hilumi::transport {

// Segment ids become file names: 1..200 characters of [A-Za-z0-9._/-], no
// "..", not starting with '/'. INVALID_ARGUMENT otherwise.
Status ValidateSegmentId(std::string_view id);

class SegmentSender {
 public:
  struct Options {
    std::string receiver_id = "coordinator";         // the receiver's id (ValidateEndpointId)
    uint32_t chunk_size = 64 * 1024;                 // bytes per chunk, 1 KiB..1 MiB
    size_t window = 32;                              // chunks in flight over all transfers, 1..48
    std::chrono::milliseconds resend_after{1000};    // still missing this long: send again
    std::chrono::milliseconds manifest_every{1000};  // no ack this long: announce again
    size_t max_transfers = 1024;                     // queued or active transfers at once
  };

  struct Stats {
    uint64_t chunks_sent = 0;    // first sends
    uint64_t chunks_resent = 0;  // sent again because an ack said missing
    uint64_t bytes_sent = 0;     // chunk data bytes, both kinds
    uint64_t manifests_sent = 0;
    uint64_t publish_errors = 0;  // chunk or manifest writes that failed (sent again soon)
    uint64_t acks_received = 0;
    uint64_t stored = 0;    // transfers ended ACK_STORED
    uint64_t rejected = 0;  // transfers ended ACK_REJECTED
    size_t active = 0;      // transfers not ended
  };

  // The receiver's final answer, as the ack itself: ACK_STORED (with
  // frames_counted) or ACK_REJECTED (its error says why; the ack's epoch lets
  // the caller ignore a stale receiver's verdict). Local failures are errors:
  // NOT_FOUND / DATA_LOSS if the file cannot be read, UNAVAILABLE if the
  // sender is destroyed first.
  using Done = std::function<void(Result<msg::SegmentAck>)>;

  static Result<std::unique_ptr<SegmentSender>> Create(Participant& participant, Options options);
  ~SegmentSender();
  SegmentSender(const SegmentSender&) = delete;
  SegmentSender& operator=(const SegmentSender&) = delete;

  // Uploads the file at `path` as the segment `manifest` describes (its
  // segment_id and metadata; byte_size, sha256, chunk_count, chunk_size and
  // reply_to are filled in here). When Send() returns OK, `done` is called
  // exactly once. When it returns an error (INVALID_ARGUMENT for a bad id or
  // no callback, ALREADY_EXISTS for an id already queued, RESOURCE_EXHAUSTED
  // past max_transfers) nothing was queued and `done` is never called.
  [[nodiscard]] Status Send(msg::SegmentManifest manifest, const std::string& path, Done done);

  Stats stats() const;
  // One line per transfer: chunks unsent / in flight / held, for diagnosis.
  std::string DebugState() const;

 private:
  struct State;
  explicit SegmentSender(std::shared_ptr<State> state) : state_(std::move(state)) {}
  std::shared_ptr<State> state_;
};

class SegmentReceiver {
 public:
  struct Options {
    std::string receiver_id = "coordinator";  // answers manifests addressed to this id
    std::string dir;                          // partial/ and stored.index live here (required)
    uint64_t epoch = 0;                       // coordinator epoch stamped on every ack
    uint64_t max_segment_bytes = uint64_t{1} << 30;
    size_t max_partial = 256;                  // segments being assembled at once
    size_t queue = 256;                        // chunks taken from DDS waiting for the disk
    std::chrono::milliseconds sync_every{20};  // durability group commit period, at most
    size_t commit_chunks = 16;  // commit sooner once this many chunks wait (half the window)
    // 0: the handler runs on the worker thread, so no chunk is written while it runs. N > 0:
    // on N handler threads of the receiver's own, while the worker goes on receiving; a
    // segment being handled is answered ACK_INCOMPLETE (all chunks held, no reason) until its
    // handler returns, and is neither handled twice nor evicted meanwhile.
    size_t handler_threads = 0;
  };

  struct Stats {
    uint64_t chunks_stored = 0;      // written and made durable
    uint64_t chunks_duplicate = 0;   // already held
    uint64_t chunks_corrupt = 0;     // CRC-32C, offset or size wrong
    uint64_t chunks_unknown = 0;     // for a segment without a manifest (yet)
    uint64_t chunks_dropped = 0;     // the disk queue was full, or a write failed
    uint64_t manifests_dropped = 0;  // the manifest queue was full (senders announce again)
    uint64_t index_errors = 0;       // stored.index could not be appended (not acked; retried)
    uint64_t segments_stored = 0;
    uint64_t segments_rejected = 0;
    uint64_t segments_deferred = 0;  // handler calls that said UNAVAILABLE (kept, tried again)
    uint64_t acks_sent = 0;
    size_t partial = 0;  // segments being assembled now
  };

  // Called on the worker thread (or on one of the handler threads, see handler_threads:
  // then for different segments at once, never twice at once for one) with a complete file
  // whose SHA-256 matched:
  // keep it (hard-link or copy it; do not move or change it, the receiver
  // removes it once it has recorded the segment) and return the frames it
  // counts, or return an error to reject the segment (the sender hears
  // ACK_REJECTED with it), or UNAVAILABLE for "not now" (the handler could
  // not do its work for a reason that is not the segment's: a checker that
  // would not start, a full disk): the complete file is kept, the sender
  // hears ACK_INCOMPLETE with the reason and keeps announcing, and an
  // announcement tries the handler again once a back-off has passed (1 s
  // after the first deferral, doubling up to 30 s). Must be idempotent: if the receiver is killed
  // after the handler returned but before its record is durable, the handler
  // is called again for the same segment id and SHA-256 after the restart,
  // and must give the same answer without counting the segment twice.
  using OnSegment = std::function<Result<uint32_t>(const msg::SegmentManifest& manifest,
                                                   const std::string& path)>;

  static Result<std::unique_ptr<SegmentReceiver>> Create(Participant& participant, Options options,
                                                         OnSegment on_segment);
  ~SegmentReceiver();
  SegmentReceiver(const SegmentReceiver&) = delete;
  SegmentReceiver& operator=(const SegmentReceiver&) = delete;

  Stats stats() const;

 private:
  struct State;
  explicit SegmentReceiver(std::shared_ptr<State> state) : state_(std::move(state)) {}
  std::shared_ptr<State> state_;
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_SEGMENT_TRANSFER_H_
