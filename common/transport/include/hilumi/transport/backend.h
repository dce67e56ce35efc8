// The vendor-neutral, byte-level DDS interface under the typed layer.
//
// A Backend is one DDS domain participant of one vendor (Fast DDS 2.9,
// Cyclone DDS 0.10, or the in-process fake). It moves opaque samples: the
// complete XCDR1 serialisation of one IDL struct *including* the 4-byte
// encapsulation header, exactly as it travels in an RTPS DATA submessage. The
// typed layer (participant.h) serialises once with fastcdr, so both vendors
// put the same bytes on the wire by construction.
//
// Ownership: a Backend must outlive every RawWriter/RawReader it created.
// Threading: CreateWriter/CreateReader may be called from any thread.
// RawWriter::Write is thread-safe. Reader callbacks run on a middleware
// thread, one at a time per reader; they must not block for long and must
// not destroy their own reader.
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
  std::string vendor_config;                // optional vendor XML file, applied on top
  std::shared_ptr<InProcessBus> bus;        // required for kInProcess, ignored otherwise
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

struct SampleInfo {
  WriterId writer;
  int64_t source_timestamp_ns = 0;  // writer's clock, Unix ns
};

struct TopicSpec {
  std::string topic_name;  // e.g. "hilumi/observation"
  std::string type_name;   // e.g. "hilumi::msg::Observation" (identical in both vendors)
  QosProfile qos = QosProfile::kEvent;
};

class RawWriter {
 public:
  virtual ~RawWriter() = default;
  // Publishes one serialised sample (encapsulation header + XCDR1 body).
  [[nodiscard]] virtual Status Write(std::span<const uint8_t> sample) = 0;
  // Blocks until every matched reliable reader acknowledged all samples.
  [[nodiscard]] virtual Status WaitForAcknowledgments(std::chrono::milliseconds timeout) = 0;
  virtual size_t MatchedReaders() const = 0;
  virtual WriterId id() const = 0;
};

struct RawReaderCallbacks {
  // A sample arrived. `sample` is only valid during the call.
  std::function<void(std::span<const uint8_t> sample, const SampleInfo& info)> on_data = nullptr;
  // A writer matched or regained liveliness.
  std::function<void(const WriterId& writer)> on_writer_alive = nullptr;
  // A writer lost liveliness or unmatched (process died, network cut, shut down).
  std::function<void(const WriterId& writer)> on_writer_lost = nullptr;
};

class RawReader {
 public:
  virtual ~RawReader() = default;
  virtual size_t MatchedWriters() const = 0;
};

class Backend {
 public:
  virtual ~Backend() = default;
  virtual Vendor vendor() const = 0;
  virtual Result<std::unique_ptr<RawWriter>> CreateWriter(const TopicSpec& topic) = 0;
  virtual Result<std::unique_ptr<RawReader>> CreateReader(const TopicSpec& topic,
                                                          RawReaderCallbacks callbacks) = 0;
};

// Creates a backend for options.vendor, validating the options first.
Result<std::unique_ptr<Backend>> CreateBackend(const ParticipantOptions& options);

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_BACKEND_H_
