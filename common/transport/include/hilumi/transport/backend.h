// The vendor-neutral, byte-level DDS interface under the typed layer.
//
// A Backend is one DDS domain participant of one vendor (Fast DDS 2.9,
// Cyclone DDS 0.10, or the in-process fake). It moves opaque samples: the
// complete XCDR1 serialisation of one IDL struct *including* the 4-byte
// encapsulation header, exactly as it travels in an RTPS DATA submessage. The
// typed layer (participant.h) serialises once with fastcdr, straight into the
// buffer the middleware sends from, so both vendors put the same bytes on the
// wire by construction and nothing is zero-filled or copied on the way.
//
// Readers are pull-based: the middleware calls `on_data_available` (on one of
// its own threads; it must only post work), and the owner later calls Take()
// from its own thread. Samples wait in the DDS reader history until taken, so
// that history (its QoS depth) is the one bounded queue of a reader.
//
// Ownership: writers and readers hold a reference to the DDS participant, so
// a Backend object may be destroyed before them; the participant goes when
// the last of them goes.
// Threading: every method may be called from any thread. RawWriter::Write is
// thread-safe. RawReader::Take must not run concurrently for one reader.
// Listener functions run on middleware threads: they must not block, and must
// not call back into the reader or writer that invoked them.
#ifndef HILUMI_TRANSPORT_BACKEND_H_
#define HILUMI_TRANSPORT_BACKEND_H_

#include <array>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/transport/qos.h"

namespace hilumi::transport {

enum class Vendor { kFastDds, kCycloneDds, kInProcess };

// "fastdds", "cyclonedds" or "inproc"; anything else is INVALID_ARGUMENT.
Result<Vendor> ParseVendor(std::string_view name);
std::string_view VendorName(Vendor vendor);

class InProcessBus;

// Where and how a participant talks. The defaults keep all traffic on
// loopback with unicast discovery, which is what tests, the demo and
// single-host load tests want; deploy/ has LAN and WAN profiles.
struct ParticipantOptions {
  Vendor vendor = Vendor::kFastDds;                     // which DDS implementation
  uint32_t domain_id = 0;                               // DDS domain (0..232)
  std::string name = "hilumi";                          // participant name shown in discovery tools
  std::vector<std::string> interfaces = {"127.0.0.1"};  // IPv4 addresses to bind; empty = all
  std::vector<std::string> peers = {"127.0.0.1"};       // unicast discovery peers (IPv4)
  bool multicast = false;                               // multicast discovery (LANs that allow it)
  uint32_t max_participants_per_host = 32;  // unicast discovery probes this many per peer
  bool shared_memory = false;               // Fast DDS shared-memory transport between local peers
  // UDP socket send and receive buffer sizes asked of the kernel (it caps them
  // at net.core.rmem_max / wmem_max; deploy/setup.sh raises those). 4 MiB
  // holds a burst of fragments of several 300 KB samples: docs/performance.md.
  uint32_t socket_buffer_bytes = 4u << 20;
  int executor_threads = 1;           // threads that run this participant's callbacks (1..64)
  std::string vendor_config;          // optional vendor XML file, applied instead of ours
  std::shared_ptr<InProcessBus> bus;  // required for kInProcess, ignored otherwise
};

// Identity of a remote (or local) writer as seen by this participant. Opaque:
// only comparable within one participant.
struct WriterId {
  std::array<uint8_t, 16> bytes{};
  bool operator==(const WriterId&) const = default;
  std::string ToString() const;  // lowercase hex
};

struct WriterIdHash {
  size_t operator()(const WriterId& id) const;
};

// The RTPS key hash of an instance of a keyed topic: MD5 of the key fields
// serialised as big-endian CDR (RTPS 2.3, 9.6.3.8), as both vendors and any
// code generated from idl/ compute it. All zero for keyless topics.
using KeyHash = std::array<uint8_t, 16>;

// What became of an instance (keyed topics only).
enum class InstanceState {
  kAlive,      // a sample of it (the usual case)
  kDisposed,   // a writer disposed it
  kNoWriters,  // no live writer has it any more: unregistered, or its writers were lost
};

struct SampleInfo {
  WriterId writer;
  int64_t source_timestamp_ns = 0;  // writer's clock, Unix ns (informational across hosts)
  // When this process received the sample, on its own steady clock
  // (std::chrono::steady_clock nanoseconds since its epoch).
  int64_t arrival_steady_ns = 0;
  InstanceState state = InstanceState::kAlive;  // not kAlive: no sample bytes, only `key`
  KeyHash key{};                                // instance (keyed topics)
};

// The key hash of a serialised sample (encapsulation header included) whose
// first `key_strings` fields are its @key strings. DATA_LOSS if it is too
// short or malformed.
Result<KeyHash> KeyHashOfCdr(std::span<const uint8_t> sample, int key_strings);

struct TopicSpec {
  std::string topic_name;  // e.g. "hilumi/observation"
  std::string type_name;   // e.g. "hilumi::msg::Observation" (identical in both vendors)
  QosProfile qos = QosProfile::kEvent;
  // DDS partitions of the endpoint; empty = the default partition "". A
  // writer reaches only readers that share one of its partitions, and the
  // middleware sends a sample only to the processes of matched readers:
  // this is how a request reaches only its server (request_reply.h).
  std::vector<std::string> partitions;
  // Keyed topics: the number of leading @key string fields of the type
  // (msg::MessageTraits<T>::kKeyStrings); 0 = keyless.
  int key_strings = 0;
};

// A sample not yet laid out: the writer calls `write` once with a buffer of
// at least `max_size` bytes owned by the middleware; it returns the bytes
// written (encapsulation header included), or 0 if it could not.
struct OutgoingSample {
  size_t max_size = 0;
  size_t (*write)(const void* context, uint8_t* destination, size_t capacity) = nullptr;
  const void* context = nullptr;
  KeyHash key{};  // keyed topics: the sample's key hash, computed by the caller

  // An already serialised sample. It points at the span object itself, so
  // both the span and its bytes must outlive the Write() call; a temporary
  // span (one made from a vector in the call) does not compile.
  static OutgoingSample FromBytes(const std::span<const uint8_t>& bytes);
  static OutgoingSample FromBytes(std::span<const uint8_t>&& bytes) = delete;
};

// Called on middleware threads: post work, do not block.
struct RawWriterListener {
  // The number of matched readers changed to `matched`.
  std::function<void(size_t matched)> on_matched = nullptr;
};

class RawWriter {
 public:
  virtual ~RawWriter() = default;
  // Publishes one sample. Reliable writers may block up to the profile's
  // max_blocking_ms when the history is full; the error then says so.
  [[nodiscard]] virtual Status Write(const OutgoingSample& sample) = 0;
  [[nodiscard]] Status WriteBytes(std::span<const uint8_t> bytes) {
    return Write(OutgoingSample::FromBytes(bytes));
  }
  // Keyed topics: this writer no longer publishes the instance of `sample`
  // (its key is what counts); readers see kNoWriters once no writer has it.
  [[nodiscard]] virtual Status Unregister(const OutgoingSample& sample) = 0;
  // Blocks until every matched reliable reader acknowledged all samples.
  [[nodiscard]] virtual Status WaitForAcknowledgments(std::chrono::milliseconds timeout) = 0;
  virtual size_t MatchedReaders() const = 0;
  virtual WriterId id() const = 0;
};

// Called on middleware threads: post work, do not block.
struct RawReaderListener {
  // One or more samples can be taken.
  std::function<void()> on_data_available = nullptr;
  // A writer matched or regained liveliness.
  std::function<void(const WriterId& writer)> on_writer_alive = nullptr;
  // A writer lost liveliness or unmatched (process died, network cut, shut down).
  std::function<void(const WriterId& writer)> on_writer_lost = nullptr;
};

// Loss the middleware itself reports (best-effort sequence gaps, samples it
// rejected for lack of resources).
struct ReaderLossCounts {
  uint64_t lost = 0;
  uint64_t rejected = 0;
};

class RawReader {
 public:
  using SampleFn = std::function<void(std::span<const uint8_t> sample, const SampleInfo& info)>;
  virtual ~RawReader() = default;
  // Takes up to `max_samples` from the reader history, calling `fn` for each
  // (the bytes are valid only during the call; empty when info.state is not
  // kAlive). Returns how many it took.
  virtual size_t Take(size_t max_samples, const SampleFn& fn) = 0;
  virtual size_t MatchedWriters() const = 0;
  virtual ReaderLossCounts loss() const = 0;
};

class Backend {
 public:
  virtual ~Backend() = default;
  virtual Vendor vendor() const = 0;
  virtual Result<std::unique_ptr<RawWriter>> CreateWriter(const TopicSpec& topic,
                                                          RawWriterListener listener) = 0;
  virtual Result<std::unique_ptr<RawReader>> CreateReader(const TopicSpec& topic,
                                                          RawReaderListener listener) = 0;
};

// Creates a backend for options.vendor, validating the options first.
Result<std::unique_ptr<Backend>> CreateBackend(const ParticipantOptions& options);

// Steady-clock nanoseconds, the time base of SampleInfo::arrival_steady_ns.
int64_t SteadyNanos();
// Wall-clock time in Unix nanoseconds (the time base of every *_ns field).
int64_t UnixNanos();

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_BACKEND_H_
