// Vendor selection, option validation and the small shared helpers.
#include <arpa/inet.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>

#include "backends.h"
#include "hilumi/transport/backend.h"
#include "hilumi/transport/cdr.h"
#include "hilumi/transport/participant.h"
#include "hilumi/transport/request_reply.h"

namespace hilumi::transport {
namespace {

bool IsIpv4(const std::string& text) {
  in_addr addr{};
  return inet_pton(AF_INET, text.c_str(), &addr) == 1;
}

Status ValidateOptions(const ParticipantOptions& o) {
  // RTPS port mapping: 7400 + 250 * domain + offsets must stay below 65536.
  if (o.domain_id > 232) {
    return InvalidArgumentError("dds domain id " + std::to_string(o.domain_id) +
                                " is out of range, expected 0..232");
  }
  for (const std::string& a : o.interfaces) {
    if (!IsIpv4(a)) {
      return InvalidArgumentError("dds interface '" + a + "' is not an IPv4 address");
    }
  }
  for (const std::string& a : o.peers) {
    if (!IsIpv4(a)) {
      return InvalidArgumentError("dds peer '" + a + "' is not an IPv4 address");
    }
  }
  if (!o.multicast && o.peers.empty()) {
    return InvalidArgumentError(
        "dds discovery: multicast is off and no unicast peers are given, so no participant "
        "could ever be found; give peers (e.g. 127.0.0.1) or enable multicast");
  }
  if (o.max_participants_per_host == 0 || o.max_participants_per_host > 119) {
    return InvalidArgumentError("dds max_participants_per_host is " +
                                std::to_string(o.max_participants_per_host) +
                                ", expected 1..119 (Cyclone DDS 0.10 limit)");
  }
  if (o.vendor == Vendor::kInProcess && !o.bus) {
    return InvalidArgumentError("inproc transport needs an InProcessBus (options.bus)");
  }
  return Status::Ok();
}

}  // namespace

Result<Vendor> ParseVendor(std::string_view name) {
  if (name == "fastdds") return Vendor::kFastDds;
  if (name == "cyclonedds") return Vendor::kCycloneDds;
  if (name == "inproc") return Vendor::kInProcess;
  return InvalidArgumentError("dds vendor '" + std::string(name) +
                              "' is unknown, expected fastdds or cyclonedds");
}

std::string_view VendorName(Vendor vendor) {
  switch (vendor) {
    case Vendor::kFastDds:
      return "fastdds";
    case Vendor::kCycloneDds:
      return "cyclonedds";
    case Vendor::kInProcess:
      return "inproc";
  }
  return "unknown";
}

std::string WriterId::ToString() const {
  std::string out;
  out.reserve(32);
  char hex[3];
  for (uint8_t b : bytes) {
    std::snprintf(hex, sizeof(hex), "%02x", b);
    out += hex;
  }
  return out;
}

size_t WriterIdHash::operator()(const WriterId& id) const {
  // FNV-1a over the 16 bytes.
  uint64_t h = 1469598103934665603ull;
  for (uint8_t b : id.bytes) {
    h ^= b;
    h *= 1099511628211ull;
  }
  return static_cast<size_t>(h);
}

Result<std::unique_ptr<Backend>> CreateBackend(const ParticipantOptions& options) {
  HILUMI_RETURN_IF_ERROR(ValidateOptions(options));
  switch (options.vendor) {
    case Vendor::kFastDds:
      return CreateFastDdsBackend(options);
    case Vendor::kCycloneDds:
      return CreateCycloneDdsBackend(options);
    case Vendor::kInProcess:
      return CreateInProcessBackend(options);
  }
  return InternalError("unknown vendor");
}

Result<std::unique_ptr<Participant>> Participant::Create(const ParticipantOptions& options) {
  HILUMI_ASSIGN_OR_RETURN(auto core, ParticipantCore::Create(options));
  return std::unique_ptr<Participant>(new Participant(std::move(core)));
}

OutgoingSample OutgoingSample::FromBytes(const std::span<const uint8_t>& bytes) {
  OutgoingSample sample;
  sample.max_size = bytes.size();
  sample.context = &bytes;
  sample.write = [](const void* context, uint8_t* destination, size_t capacity) -> size_t {
    const auto* source = static_cast<const std::span<const uint8_t>*>(context);
    if (source->size() > capacity) return 0;
    std::memcpy(destination, source->data(), source->size());
    return source->size();
  };
  return sample;
}

Status CheckEncapsulation(std::span<const uint8_t> sample, const char* type_name) {
  if (sample.size() < kEncapsulationHeaderSize) {
    return DataLossError(std::string(type_name) + ": sample of " + std::to_string(sample.size()) +
                         " bytes is shorter than the 4-byte encapsulation header");
  }
  // Byte 0 is always 0 for the standard kinds; byte 1: 0 = CDR_BE, 1 = CDR_LE.
  if (sample[0] != 0 || sample[1] > 1) {
    char kind[8];
    std::snprintf(kind, sizeof(kind), "%02x%02x", sample[0], sample[1]);
    return DataLossError(std::string(type_name) + ": encapsulation kind 0x" + kind +
                         " is not plain CDR (0x0000/0x0001); the peer must send XCDR1 for "
                         "@final types");
  }
  return Status::Ok();
}

int64_t UnixNanos() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

int64_t SteadyNanos() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

Status ValidateEndpointId(std::string_view id, std::string_view what) {
  if (id.empty() || id.size() > 64) {
    return InvalidArgumentError(std::string(what) + " '" + std::string(id) + "' has " +
                                std::to_string(id.size()) + " characters, expected 1..64");
  }
  for (char c : id) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '/' || c == '-';
    if (!ok) {
      return InvalidArgumentError(std::string(what) + " '" + std::string(id) + "' contains '" +
                                  std::string(1, c) +
                                  "', expected only letters, digits and . _ / - (it becomes a "
                                  "DDS partition name, where * ? [ ] are wildcards)");
    }
  }
  return Status::Ok();
}

std::string ServerPartition(std::string_view server_id) {
  if (server_id.empty()) return "hilumi.any";
  return "hilumi.server." + std::string(server_id);
}

std::string ReplyPartition(uint64_t incarnation) {
  char hex[17];
  std::snprintf(hex, sizeof(hex), "%016llx", static_cast<unsigned long long>(incarnation));
  return std::string("hilumi.reply.") + hex;
}

namespace internal {
uint64_t NextOwnerId() {
  static std::atomic<uint64_t> next{1};
  return next.fetch_add(1);
}
}  // namespace internal

Status StatusFromReply(const msg::ReplyHeader& header) {
  const std::string where = "server '" + header.server_id() + "'";
  switch (header.code()) {
    case msg::REPLY_OK:
      return Status::Ok();
    case msg::REPLY_INVALID_ARGUMENT:
      return InvalidArgumentError(where + ": " + header.error());
    case msg::REPLY_WRONG_MODEL:
      return FailedPreconditionError(where + ": " + header.error());
    case msg::REPLY_RESOURCE_EXHAUSTED:
      return ResourceExhaustedError(where + " is full: " + header.error());
    case msg::REPLY_UNAVAILABLE:
      return UnavailableError(where + " is not serving: " + header.error());
    case msg::REPLY_DEADLINE_EXCEEDED:
      return DeadlineExceededError(where + ": " + header.error());
    case msg::REPLY_INTERNAL:
      return InternalError(where + ": " + header.error());
  }
  return InternalError(where + ": unknown reply code " +
                       std::to_string(static_cast<int>(header.code())));
}

}  // namespace hilumi::transport
