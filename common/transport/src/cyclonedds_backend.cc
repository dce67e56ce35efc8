// Cyclone DDS 0.10 (C API) backend. Samples enter and leave Cyclone as
// serialised bytes through a minimal sertype/serdata pair ("raw CDR"): the
// serdata simply owns the bytes, dds_writecdr() sends them and dds_takecdr()
// hands back what arrived. Cyclone's own (de)serialiser is never used, so
// the bytes on the wire are exactly fastcdr's, as with the Fast DDS backend.
//
// On write the typed layer serialises straight into the serdata's buffer; on
// receive Cyclone assembles the fragments into one serdata buffer, which the
// reader hands out without another copy.
#include <dds/dds.h>
#include <dds/ddsi/ddsi_serdata.h>
#include <dds/ddsi/ddsi_sertype.h>
#include <dds/ddsi/q_radmin.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <new>
#include <set>

#include "backends.h"

namespace hilumi::transport {
namespace {

// ---------------------------------------------------------------- serdata --

// The application-side sample of a raw sertype (only used if someone calls
// dds_write/dds_take on our entities instead of the *cdr variants).
struct RawBuffer {
  uint8_t* data;
  uint32_t size;
};

// One allocation: this header, then the sample bytes, zero-padded to a
// multiple of 4 (RTPS pads payloads so; only the pad is zeroed, not the rest).
struct RawSerdata {
  ddsi_serdata c;             // must be first: Cyclone sees only this part
  uint32_t size;              // bytes of sample
  uint32_t capacity;          // bytes allocated after the header
  int64_t arrival_steady_ns;  // when it was received (0 for local samples)
  KeyHash key;                // keyed topics: the instance's key hash
  uint8_t* data() { return reinterpret_cast<uint8_t*>(this + 1); }
  const uint8_t* data() const { return reinterpret_cast<const uint8_t*>(this + 1); }
};

uint32_t AlignUp4(size_t n) { return static_cast<uint32_t>((n + 3) & ~size_t{3}); }

// A serdata with room for `capacity` bytes; size set to `size`.
RawSerdata* NewSerdata(const ddsi_sertype* type, ddsi_serdata_kind kind, size_t capacity,
                       size_t size) {
  const uint32_t padded = AlignUp4(capacity) + 4;
  void* memory = std::malloc(sizeof(RawSerdata) + padded);
  if (memory == nullptr) return nullptr;
  auto* d = new (memory) RawSerdata();
  ddsi_serdata_init(&d->c, type, kind);
  d->size = static_cast<uint32_t>(size);
  d->capacity = padded;
  d->arrival_steady_ns = 0;
  d->key.fill(0);
  return d;
}

// ---------------------------------------------------------------- sertype --

struct RawSertype {
  ddsi_sertype c;       // must be first
  int key_strings = 0;  // leading @key string fields; 0 = keyless
};

int KeyStringsOf(const ddsi_sertype* type) {
  return type == nullptr ? 0 : reinterpret_cast<const RawSertype*>(type)->key_strings;
}

// Sets the serdata's key (and the hash Cyclone's instance tables use) from
// its bytes. False for a keyed sample whose key does not parse.
bool SetKeyFromBytes(RawSerdata* d) {
  const int key_strings = KeyStringsOf(d->c.type);
  if (key_strings == 0) return true;
  auto key = KeyHashOfCdr({d->data(), d->size}, key_strings);
  if (!key.ok()) return false;
  d->key = *key;
  std::memcpy(&d->c.hash, d->key.data(), sizeof(d->c.hash));
  return true;
}

void SetKey(RawSerdata* d, const KeyHash& key) {
  d->key = key;
  std::memcpy(&d->c.hash, d->key.data(), sizeof(d->c.hash));
}

// Zeroes the bytes between the end of the sample and the next multiple of 4.
void ZeroPad(RawSerdata* d) {
  const uint32_t end = AlignUp4(d->size);
  if (end > d->size) std::memset(d->data() + d->size, 0, end - d->size);
}

uint32_t SerdataSize(const ddsi_serdata* d) { return reinterpret_cast<const RawSerdata*>(d)->size; }

void SerdataFree(ddsi_serdata* dcmn) {
  auto* d = reinterpret_cast<RawSerdata*>(dcmn);
  d->~RawSerdata();
  std::free(d);
}

ddsi_serdata* SerdataFromSer(const ddsi_sertype* type, ddsi_serdata_kind kind,
                             const nn_rdata* fragchain, size_t size) {
  RawSerdata* d = NewSerdata(type, kind, size, size);
  if (d == nullptr) return nullptr;
  uint32_t off = 0;
  // Fragments are in order and may overlap; copy only what each one adds.
  for (const nn_rdata* frag = fragchain; frag != nullptr; frag = frag->nextfrag) {
    if (frag->maxp1 > off) {
      const unsigned char* payload = NN_RMSG_PAYLOADOFF(frag->rmsg, NN_RDATA_PAYLOAD_OFF(frag));
      std::memcpy(d->data() + off, payload + (off - frag->min), frag->maxp1 - off);
      off = frag->maxp1;
    }
  }
  ZeroPad(d);
  d->arrival_steady_ns = SteadyNanos();
  if (!SetKeyFromBytes(d)) {  // a keyed sample with a broken key: Cyclone drops it
    SerdataFree(&d->c);
    return nullptr;
  }
  return &d->c;
}

ddsi_serdata* SerdataFromSerIov(const ddsi_sertype* type, ddsi_serdata_kind kind,
                                ddsrt_msg_iovlen_t niov, const ddsrt_iovec_t* iov, size_t size) {
  RawSerdata* d = NewSerdata(type, kind, size, size);
  if (d == nullptr) return nullptr;
  size_t off = 0;
  for (ddsrt_msg_iovlen_t i = 0; i < niov && off < size; ++i) {
    const size_t n = std::min(static_cast<size_t>(iov[i].iov_len), size - off);
    std::memcpy(d->data() + off, iov[i].iov_base, n);
    off += n;
  }
  ZeroPad(d);
  d->arrival_steady_ns = SteadyNanos();
  if (!SetKeyFromBytes(d)) {
    SerdataFree(&d->c);
    return nullptr;
  }
  return &d->c;
}

// A dispose/unregister that names its instance by key hash only.
ddsi_serdata* SerdataFromKeyhash(const ddsi_sertype* type, const ddsi_keyhash* keyhash) {
  RawSerdata* d = NewSerdata(type, SDK_KEY, 0, 0);
  if (d == nullptr) return nullptr;
  KeyHash key;
  std::memcpy(key.data(), keyhash->value, 16);
  SetKey(d, key);
  return &d->c;
}

// `sample` is a RawBuffer holding a whole serialised sample. A key-only
// serdata (unregister, dispose) keeps the whole sample too, not just its
// key fields: Fast DDS 2.9 takes a key-only payload of 16 bytes or less for
// the key hash itself, so a short key ("srv-a" is 16 bytes with its header)
// would name the wrong instance, never be acknowledged and be resent
// forever. A whole sample is never that short, and every reader finds the
// key in its leading fields.
ddsi_serdata* SerdataFromSample(const ddsi_sertype* type, ddsi_serdata_kind kind,
                                const void* sample) {
  const auto* buffer = static_cast<const RawBuffer*>(sample);
  const std::span<const uint8_t> bytes(buffer->data, buffer->size);
  const size_t size = kind == SDK_EMPTY ? 0 : bytes.size();
  RawSerdata* d = NewSerdata(type, kind, size, size);
  if (d == nullptr) return nullptr;
  if (size > 0) std::memcpy(d->data(), bytes.data(), size);
  ZeroPad(d);
  if (!SetKeyFromBytes(d)) {
    SerdataFree(&d->c);
    return nullptr;
  }
  return &d->c;
}

void SerdataToSer(const ddsi_serdata* dcmn, size_t off, size_t sz, void* buf) {
  std::memcpy(buf, reinterpret_cast<const RawSerdata*>(dcmn)->data() + off, sz);
}

ddsi_serdata* SerdataToSerRef(const ddsi_serdata* dcmn, size_t off, size_t sz, ddsrt_iovec_t* ref) {
  const auto* d = reinterpret_cast<const RawSerdata*>(dcmn);
  ref->iov_base = const_cast<uint8_t*>(d->data()) + off;
  ref->iov_len = static_cast<ddsrt_iov_len_t>(sz);
  return ddsi_serdata_ref(dcmn);
}

void SerdataToSerUnref(ddsi_serdata* dcmn, const ddsrt_iovec_t*) { ddsi_serdata_unref(dcmn); }

bool SerdataToSample(const ddsi_serdata* dcmn, void* sample, void**, void*) {
  const auto* d = reinterpret_cast<const RawSerdata*>(dcmn);
  auto* buffer = static_cast<RawBuffer*>(sample);
  buffer->data = static_cast<uint8_t*>(std::malloc(d->size > 0 ? d->size : 1));
  if (buffer->data == nullptr) return false;
  std::memcpy(buffer->data, d->data(), d->size);
  buffer->size = d->size;
  return true;
}

// The instance's key, for Cyclone's table of instances; like a key-only
// serdata it keeps the whole sample (see SerdataFromSample).
ddsi_serdata* SerdataToUntyped(const ddsi_serdata* dcmn) {
  const auto* from = reinterpret_cast<const RawSerdata*>(dcmn);
  const size_t size = from->size;
  RawSerdata* d = NewSerdata(dcmn->type, SDK_KEY, size, size);
  if (d == nullptr) return nullptr;
  if (size > 0) std::memcpy(d->data(), from->data(), size);
  ZeroPad(d);
  SetKey(d, from->key);
  d->c.type = nullptr;
  return &d->c;
}

bool SerdataUntypedToSample(const ddsi_sertype*, const ddsi_serdata*, void* sample, void**, void*) {
  auto* buffer = static_cast<RawBuffer*>(sample);
  buffer->data = nullptr;
  buffer->size = 0;
  return true;
}

// Keyless topics: every key hash is zero, so all samples are one instance.
bool SerdataEqKey(const ddsi_serdata* a, const ddsi_serdata* b) {
  return reinterpret_cast<const RawSerdata*>(a)->key == reinterpret_cast<const RawSerdata*>(b)->key;
}

size_t SerdataPrint(const ddsi_sertype*, const ddsi_serdata* dcmn, char* buf, size_t size) {
  const auto* d = reinterpret_cast<const RawSerdata*>(dcmn);
  return static_cast<size_t>(std::snprintf(buf, size, "cdr(%u bytes)", d->size));
}

// Already the MD5 form: unbounded string keys are always hashed.
void SerdataGetKeyhash(const ddsi_serdata* dcmn, ddsi_keyhash* buf, bool) {
  std::memcpy(buf->value, reinterpret_cast<const RawSerdata*>(dcmn)->key.data(), 16);
}

const ddsi_serdata_ops kSerdataOps = {
    .eqkey = SerdataEqKey,
    .get_size = SerdataSize,
    .from_ser = SerdataFromSer,
    .from_ser_iov = SerdataFromSerIov,
    .from_keyhash = SerdataFromKeyhash,
    .from_sample = SerdataFromSample,
    .to_ser = SerdataToSer,
    .to_ser_ref = SerdataToSerRef,
    .to_ser_unref = SerdataToSerUnref,
    .to_sample = SerdataToSample,
    .to_untyped = SerdataToUntyped,
    .untyped_to_sample = SerdataUntypedToSample,
    .free = SerdataFree,
    .print = SerdataPrint,
    .get_keyhash = SerdataGetKeyhash,
#ifdef DDS_HAS_SHM
    .get_sample_size = nullptr,
    .from_iox_buffer = nullptr,
#endif
};

void SertypeFree(ddsi_sertype* tp) {
  ddsi_sertype_fini(tp);
  delete reinterpret_cast<RawSertype*>(tp);
}

void SertypeZeroSamples(const ddsi_sertype*, void* samples, size_t count) {
  std::memset(samples, 0, count * sizeof(RawBuffer));
}

void SertypeReallocSamples(void** ptrs, const ddsi_sertype*, void* old, size_t oldcount,
                           size_t count) {
  auto* grown = static_cast<RawBuffer*>(std::realloc(old, count * sizeof(RawBuffer)));
  if (grown != nullptr && count > oldcount) {
    std::memset(grown + oldcount, 0, (count - oldcount) * sizeof(RawBuffer));
  }
  for (size_t i = 0; i < count; ++i) ptrs[i] = grown + i;
}

void SertypeFreeSamples(const ddsi_sertype*, void** ptrs, size_t count, dds_free_op_t op) {
  if (count == 0) return;
  auto* first = static_cast<RawBuffer*>(ptrs[0]);
  if (op & DDS_FREE_CONTENTS_BIT) {
    for (size_t i = 0; i < count; ++i) {
      auto* b = static_cast<RawBuffer*>(ptrs[i]);
      std::free(b->data);
      b->data = nullptr;
      b->size = 0;
    }
  }
  if (op & DDS_FREE_ALL_BIT) std::free(first);
}

// Cyclone keeps one sertype per distinct type in a domain and shares it among
// topics: ddsi_sertype_equal() first compares the type names, ops tables and
// keyness, and only then asks us. Raw sertypes carry their name and key
// count, so two of them are the same type exactly when both are equal; the
// name is all the hash needs.
bool SertypeEqual(const ddsi_sertype* a, const ddsi_sertype* b) {
  return std::strcmp(a->type_name, b->type_name) == 0 && KeyStringsOf(a) == KeyStringsOf(b);
}
uint32_t SertypeHash(const ddsi_sertype* type) {
  uint32_t h = 2166136261u;  // FNV-1a 32
  for (const char* c = type->type_name; *c != '\0'; ++c) {
    h = (h ^ static_cast<uint8_t>(*c)) * 16777619u;
  }
  return h;
}

size_t SertypeSerializedSize(const ddsi_sertype*, const void* sample) {
  return static_cast<const RawBuffer*>(sample)->size;
}

bool SertypeSerializeInto(const ddsi_sertype*, const void* sample, void* dst, size_t dst_size) {
  const auto* b = static_cast<const RawBuffer*>(sample);
  if (b->size > dst_size) return false;
  std::memcpy(dst, b->data, b->size);
  return true;
}

const ddsi_sertype_ops kSertypeOps = {
    .version = ddsi_sertype_v0,
    .arg = nullptr,
    .free = SertypeFree,
    .zero_samples = SertypeZeroSamples,
    .realloc_samples = SertypeReallocSamples,
    .free_samples = SertypeFreeSamples,
    .equal = SertypeEqual,
    .hash = SertypeHash,
    .type_id = nullptr,
    .type_map = nullptr,
    .type_info = nullptr,
    .derive_sertype = nullptr,
    .get_serialized_size = SertypeSerializedSize,
    .serialize_into = SertypeSerializeInto,
};

ddsi_sertype* NewSertype(const std::string& type_name, int key_strings) {
  auto* st = new RawSertype();
  st->key_strings = key_strings;
  ddsi_sertype_init(&st->c, type_name.c_str(), &kSertypeOps, &kSerdataOps,
                    /*topickind_no_key=*/key_strings == 0);
  st->c.allowed_data_representation = DDS_DATA_REPRESENTATION_FLAG_XCDR1;
  return &st->c;
}

// ---------------------------------------------------------------- helpers --

std::string RetcodeText(dds_return_t rc) { return dds_strretcode(rc); }

WriterId ToWriterId(dds_instance_handle_t handle) {
  WriterId id;
  std::memcpy(id.bytes.data(), &handle, sizeof(handle));
  return id;
}

dds_qos_t* MakeQos(const QosSettings& s, int32_t depth, bool is_reader,
                   const std::vector<std::string>& partitions) {
  dds_qos_t* qos = dds_create_qos();
  dds_qset_reliability(qos, s.reliable ? DDS_RELIABILITY_RELIABLE : DDS_RELIABILITY_BEST_EFFORT,
                       DDS_MSECS(s.max_blocking_ms));
  dds_qset_durability(qos,
                      s.transient_local ? DDS_DURABILITY_TRANSIENT_LOCAL : DDS_DURABILITY_VOLATILE);
  dds_qset_history(qos, s.keep_all ? DDS_HISTORY_KEEP_ALL : DDS_HISTORY_KEEP_LAST,
                   s.keep_all ? 1 : depth);
  if (s.keep_all && s.max_samples > 0) {
    dds_qset_resource_limits(qos, s.max_samples, 1, s.max_samples);
  }
  if (s.liveliness_lease_ms > 0 && !is_reader) {
    dds_qset_liveliness(qos, DDS_LIVELINESS_AUTOMATIC, DDS_MSECS(s.liveliness_lease_ms));
  }
  if (!partitions.empty()) {
    std::vector<const char*> names;
    for (const std::string& p : partitions) names.push_back(p.c_str());
    // Set on the endpoint: Cyclone puts it on the implicit publisher/subscriber.
    dds_qset_partition(qos, static_cast<uint32_t>(names.size()), names.data());
  }
  const dds_data_representation_id_t xcdr1 = DDS_DATA_REPRESENTATION_XCDR1;
  dds_qset_data_representation(qos, 1, &xcdr1);
  return qos;
}

std::string ConfigXml(const ParticipantOptions& o) {
  std::string xml = "<CycloneDDS><Domain id=\"any\"><General>";
  if (!o.interfaces.empty()) {
    xml += "<Interfaces>";
    for (const std::string& a : o.interfaces) {
      xml += "<NetworkInterface address=\"" + a + "\"/>";
    }
    xml += "</Interfaces>";
  }
  xml += std::string("<AllowMulticast>") + (o.multicast ? "true" : "false") + "</AllowMulticast>";
  // Keep datagrams below the loopback/UDP limit; larger samples fragment.
  xml += "<MaxMessageSize>65500B</MaxMessageSize>";
  xml += "</General><Discovery><ParticipantIndex>auto</ParticipantIndex>";
  xml += "<MaxAutoParticipantIndex>" + std::to_string(o.max_participants_per_host - 1) +
         "</MaxAutoParticipantIndex>";
  if (!o.peers.empty()) {
    xml += "<Peers>";
    for (const std::string& p : o.peers) xml += "<Peer address=\"" + p + "\"/>";
    xml += "</Peers>";
  }
  // Fast DDS 2.9 readers ignore Cyclone's SEDP/SPDP disposals, so to them a
  // Cyclone peer disappears only when its participant lease runs out: keep
  // the lease short (Fast DDS's own is set to the same in fastdds_backend.cc).
  xml += "<LeaseDuration>3s</LeaseDuration>";
  xml += "</Discovery>";
  // Ask for large socket buffers but accept what the kernel gives (a "min"
  // that cannot be met would make domain creation fail).
  const std::string bytes = std::to_string(o.socket_buffer_bytes) + "B";
  xml += "<Internal><SocketReceiveBufferSize min=\"default\" max=\"" + bytes +
         "\"/><SocketSendBufferSize min=\"default\" max=\"" + bytes + "\"/>";
  // Send the key hash with keyed samples (Cyclone leaves it out by default):
  // a Fast DDS reader ignored a Cyclone unregister that carried only the key.
  xml += "<GenerateKeyhash>true</GenerateKeyhash></Internal>";
  xml += "</Domain></CycloneDDS>";
  return xml;
}

// Cyclone allows one domain object per id per process, and its configuration
// is fixed when it is created: participants share it, and a participant that
// asks for a different configuration of a domain already open is refused
// rather than silently given the first one.
class DomainRegistry {
 public:
  // Never destroyed: the last participant of a process can be released on
  // an executor thread while main() returns (a task held the last reference),
  // and a registry destroyed at exit would race with that Release (TSan).
  static DomainRegistry& Get() {
    static DomainRegistry* registry = new DomainRegistry;
    return *registry;
  }

  Status Acquire(uint32_t domain_id, const std::string& config) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& entry = domains_[domain_id];
    if (entry.refs == 0) {
      const dds_entity_t domain = dds_create_domain(domain_id, config.c_str());
      if (domain < 0) {
        domains_.erase(domain_id);
        return UnavailableError("cyclonedds: cannot create domain " + std::to_string(domain_id) +
                                ": " + RetcodeText(domain) + " (config: " + config + ")");
      }
      entry.domain = domain;
      entry.config = config;
    } else if (entry.config != config) {
      return FailedPreconditionError(
          "cyclonedds: domain " + std::to_string(domain_id) +
          " is already open in this process with other participant options (interfaces, peers, "
          "multicast, buffers or vendor config); Cyclone DDS fixes them per domain and process. "
          "Open: " +
          entry.config + " Asked: " + config);
    }
    ++entry.refs;
    return Status::Ok();
  }

  void Release(uint32_t domain_id) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = domains_.find(domain_id);
    if (it == domains_.end()) return;
    if (--it->second.refs == 0) {
      dds_delete(it->second.domain);
      domains_.erase(it);
    }
  }

 private:
  struct Entry {
    dds_entity_t domain = 0;
    int refs = 0;
    std::string config;
  };
  std::mutex mutex_;
  std::map<uint32_t, Entry> domains_;
};

// The DDS participant, shared by the backend and every writer and reader so
// that it outlives them all.
class CycloneParticipant {
 public:
  CycloneParticipant(uint32_t domain_id, dds_entity_t participant)
      : domain_id_(domain_id), participant_(participant) {}
  ~CycloneParticipant() {
    dds_delete(participant_);
    DomainRegistry::Get().Release(domain_id_);
  }
  dds_entity_t entity() const { return participant_; }

  struct TopicEntry {
    dds_entity_t topic;
    const ddsi_sertype* type;
    std::string type_name;
  };

  Result<TopicEntry> GetTopic(const TopicSpec& spec) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = topics_.find(spec.topic_name);
    if (it != topics_.end()) {
      if (it->second.type_name != spec.type_name) {
        return InvalidArgumentError("cyclonedds: topic '" + spec.topic_name +
                                    "' already has type " + it->second.type_name + ", not " +
                                    spec.type_name);
      }
      return it->second;
    }
    ddsi_sertype* type = NewSertype(spec.type_name, spec.key_strings);
    // On success `type` may be replaced by an equal sertype already known to
    // the domain; either way Cyclone owns it from here.
    const dds_entity_t topic = dds_create_topic_sertype(participant_, spec.topic_name.c_str(),
                                                        &type, nullptr, nullptr, nullptr);
    if (topic < 0) {
      SertypeFree(type);
      return InternalError("cyclonedds: cannot create topic '" + spec.topic_name +
                           "': " + RetcodeText(topic));
    }
    TopicEntry entry{topic, type, spec.type_name};
    topics_.emplace(spec.topic_name, entry);
    return entry;
  }

 private:
  uint32_t domain_id_;
  dds_entity_t participant_;
  std::mutex mutex_;
  std::map<std::string, TopicEntry> topics_;
};

// ----------------------------------------------------------------- writer --

class CycloneWriter final : public RawWriter {
 public:
  CycloneWriter(std::shared_ptr<CycloneParticipant> participant, const ddsi_sertype* type,
                std::string topic, RawWriterListener listener)
      : participant_(std::move(participant)),
        type_(type),
        keyed_(KeyStringsOf(type) > 0),
        topic_(std::move(topic)),
        listener_(std::move(listener)) {}
  ~CycloneWriter() override {
    if (writer_ > 0) dds_delete(writer_);  // waits for running listener calls
  }

  Status Start(dds_entity_t topic, const dds_qos_t* qos) {
    dds_listener_t* listener = dds_create_listener(this);
    dds_lset_publication_matched(listener, &CycloneWriter::OnPublicationMatched);
    writer_ = dds_create_writer(participant_->entity(), topic, qos, listener);
    dds_delete_listener(listener);
    if (writer_ < 0) {
      return InternalError("cyclonedds: cannot create a writer on '" + topic_ +
                           "': " + RetcodeText(writer_));
    }
    dds_get_instance_handle(writer_, &handle_);
    return Status::Ok();
  }

  Status Write(const OutgoingSample& sample) override {
    RawSerdata* d = NewSerdata(type_, SDK_DATA, sample.max_size, 0);
    if (d == nullptr) {
      return ResourceExhaustedError("cyclonedds: no memory for a sample of " +
                                    std::to_string(sample.max_size) + " bytes on '" + topic_ + "'");
    }
    const size_t written = sample.write(sample.context, d->data(), sample.max_size);
    if (written < 4 || written > sample.max_size) {
      ddsi_serdata_unref(&d->c);
      return InternalError("cyclonedds: a sample for '" + topic_ + "' did not serialise");
    }
    d->size = static_cast<uint32_t>(written);
    ZeroPad(d);
    if (keyed_) SetKey(d, sample.key);
    // Readers in this process get this very serdata: now is when they receive it.
    d->arrival_steady_ns = SteadyNanos();
    const dds_return_t rc = dds_writecdr(writer_, &d->c);  // takes the reference
    if (rc != DDS_RETCODE_OK) {
      return UnavailableError("cyclonedds: write on '" + topic_ + "' failed: " + RetcodeText(rc));
    }
    return Status::Ok();
  }

  Status Unregister(const OutgoingSample& sample) override {
    std::vector<uint8_t> bytes(sample.max_size);
    const size_t n = sample.write(sample.context, bytes.data(), bytes.size());
    if (n < 4) return InternalError("cyclonedds: a sample for '" + topic_ + "' did not serialise");
    RawBuffer buffer{bytes.data(), static_cast<uint32_t>(n)};
    const dds_return_t rc = dds_unregister_instance(writer_, &buffer);
    if (rc != DDS_RETCODE_OK) {
      return FailedPreconditionError("cyclonedds: unregister on '" + topic_ +
                                     "' failed: " + RetcodeText(rc));
    }
    return Status::Ok();
  }

  Status WaitForAcknowledgments(std::chrono::milliseconds timeout) override {
    const dds_return_t rc = dds_wait_for_acks(writer_, DDS_MSECS(timeout.count()));
    if (rc != DDS_RETCODE_OK) {
      return DeadlineExceededError("cyclonedds: readers of '" + topic_ +
                                   "' did not acknowledge within " +
                                   std::to_string(timeout.count()) + " ms: " + RetcodeText(rc));
    }
    return Status::Ok();
  }

  size_t MatchedReaders() const override {
    const dds_return_t n = dds_get_matched_subscriptions(writer_, nullptr, 0);
    return n < 0 ? 0 : static_cast<size_t>(n);
  }

  WriterId id() const override { return ToWriterId(handle_); }

 private:
  static void OnPublicationMatched(dds_entity_t, const dds_publication_matched_status_t status,
                                   void* arg) {
    auto* self = static_cast<CycloneWriter*>(arg);
    if (self->listener_.on_matched) self->listener_.on_matched(status.current_count);
  }

  std::shared_ptr<CycloneParticipant> participant_;
  const ddsi_sertype* type_;
  bool keyed_;
  std::string topic_;
  RawWriterListener listener_;
  dds_entity_t writer_ = 0;
  dds_instance_handle_t handle_ = 0;
};

// ----------------------------------------------------------------- reader --

class CycloneReader final : public RawReader {
 public:
  CycloneReader(std::shared_ptr<CycloneParticipant> participant, RawReaderListener listener)
      : participant_(std::move(participant)), listener_(std::move(listener)) {}
  ~CycloneReader() override {
    if (reader_ > 0) dds_delete(reader_);  // waits for running listener calls
  }

  Status Start(dds_entity_t topic, const dds_qos_t* qos) {
    dds_listener_t* listener = dds_create_listener(this);
    dds_lset_data_available(listener, &CycloneReader::OnDataAvailable);
    dds_lset_liveliness_changed(listener, &CycloneReader::OnLivelinessChanged);
    dds_lset_subscription_matched(listener, &CycloneReader::OnSubscriptionMatched);
    reader_ = dds_create_reader(participant_->entity(), topic, qos, listener);
    dds_delete_listener(listener);
    if (reader_ < 0) {
      return InternalError("cyclonedds: cannot create a reader: " + RetcodeText(reader_));
    }
    return Status::Ok();
  }

  size_t Take(size_t max_samples, const SampleFn& fn) override {
    size_t taken = 0;
    ddsi_serdata* d = nullptr;
    dds_sample_info_t info;
    while (taken < max_samples && dds_takecdr(reader_, &d, 1, &info, DDS_ANY_STATE) == 1) {
      ++taken;
      if (d->ops == &kSerdataOps) {
        const auto* raw = reinterpret_cast<const RawSerdata*>(d);
        SampleInfo meta{ToWriterId(info.publication_handle), info.source_timestamp,
                        raw->arrival_steady_ns != 0 ? raw->arrival_steady_ns : SteadyNanos()};
        meta.key = raw->key;
        if (info.valid_data) {
          fn({raw->data(), raw->size}, meta);
        } else if (info.instance_state != DDS_IST_ALIVE) {
          // An instance went away (keyed topics); no sample bytes.
          meta.state = info.instance_state == DDS_IST_NOT_ALIVE_DISPOSED
                           ? InstanceState::kDisposed
                           : InstanceState::kNoWriters;
          fn({}, meta);
        }
      }
      ddsi_serdata_unref(d);
      d = nullptr;
    }
    return taken;
  }

  size_t MatchedWriters() const override {
    const dds_return_t n = dds_get_matched_publications(reader_, nullptr, 0);
    return n < 0 ? 0 : static_cast<size_t>(n);
  }

  ReaderLossCounts loss() const override {
    ReaderLossCounts counts;
    dds_sample_lost_status_t lost;
    if (dds_get_sample_lost_status(reader_, &lost) == DDS_RETCODE_OK) {
      counts.lost = lost.total_count;
    }
    dds_sample_rejected_status_t rejected;
    if (dds_get_sample_rejected_status(reader_, &rejected) == DDS_RETCODE_OK) {
      counts.rejected = rejected.total_count;
    }
    return counts;
  }

 private:
  static void OnDataAvailable(dds_entity_t, void* arg) {
    auto* self = static_cast<CycloneReader*>(arg);
    if (self->listener_.on_data_available) self->listener_.on_data_available();
  }

  static void OnLivelinessChanged(dds_entity_t, const dds_liveliness_changed_status_t status,
                                  void* arg) {
    auto* self = static_cast<CycloneReader*>(arg);
    if (status.alive_count_change > 0) self->Alive(status.last_publication_handle);
    if (status.not_alive_count_change > 0) self->Lost(status.last_publication_handle);
  }

  static void OnSubscriptionMatched(dds_entity_t, const dds_subscription_matched_status_t status,
                                    void* arg) {
    auto* self = static_cast<CycloneReader*>(arg);
    if (status.current_count_change > 0) self->Alive(status.last_publication_handle);
    if (status.current_count_change < 0) self->Lost(status.last_publication_handle);
  }

  void Alive(dds_instance_handle_t handle) {
    bool inserted;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      inserted = alive_.insert(handle).second;
    }
    if (inserted && listener_.on_writer_alive) listener_.on_writer_alive(ToWriterId(handle));
  }

  void Lost(dds_instance_handle_t handle) {
    bool erased;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      erased = alive_.erase(handle) > 0;
    }
    if (erased && listener_.on_writer_lost) listener_.on_writer_lost(ToWriterId(handle));
  }

  std::shared_ptr<CycloneParticipant> participant_;
  RawReaderListener listener_;
  dds_entity_t reader_ = 0;
  std::mutex mutex_;
  std::set<dds_instance_handle_t> alive_;
};

// ---------------------------------------------------------------- backend --

class CycloneBackend final : public Backend {
 public:
  static Result<std::unique_ptr<Backend>> Create(const ParticipantOptions& options) {
    // A lab's own Cyclone configuration (file path or XML) replaces ours.
    const std::string config =
        options.vendor_config.empty() ? ConfigXml(options) : "file://" + options.vendor_config;
    HILUMI_RETURN_IF_ERROR(DomainRegistry::Get().Acquire(options.domain_id, config));
    dds_qos_t* qos = dds_create_qos();
    dds_qset_entity_name(qos, options.name.c_str());
    const dds_entity_t participant = dds_create_participant(options.domain_id, qos, nullptr);
    dds_delete_qos(qos);
    if (participant < 0) {
      DomainRegistry::Get().Release(options.domain_id);
      return UnavailableError("cyclonedds: cannot create a participant on domain " +
                              std::to_string(options.domain_id) + ": " + RetcodeText(participant));
    }
    return std::unique_ptr<Backend>(
        new CycloneBackend(std::make_shared<CycloneParticipant>(options.domain_id, participant)));
  }

  Vendor vendor() const override { return Vendor::kCycloneDds; }

  Result<std::unique_ptr<RawWriter>> CreateWriter(const TopicSpec& spec,
                                                  RawWriterListener listener) override {
    HILUMI_ASSIGN_OR_RETURN(CycloneParticipant::TopicEntry entry, participant_->GetTopic(spec));
    const QosSettings s = SettingsFor(spec.qos);
    dds_qos_t* qos = MakeQos(s, s.writer_depth, /*is_reader=*/false, spec.partitions);
    auto writer = std::make_unique<CycloneWriter>(participant_, entry.type, spec.topic_name,
                                                  std::move(listener));
    Status status = writer->Start(entry.topic, qos);
    dds_delete_qos(qos);
    HILUMI_RETURN_IF_ERROR(status);
    return std::unique_ptr<RawWriter>(std::move(writer));
  }

  Result<std::unique_ptr<RawReader>> CreateReader(const TopicSpec& spec,
                                                  RawReaderListener listener) override {
    HILUMI_ASSIGN_OR_RETURN(CycloneParticipant::TopicEntry entry, participant_->GetTopic(spec));
    const QosSettings s = SettingsFor(spec.qos);
    dds_qos_t* qos = MakeQos(s, s.reader_depth, /*is_reader=*/true, spec.partitions);
    auto reader = std::make_unique<CycloneReader>(participant_, std::move(listener));
    Status status = reader->Start(entry.topic, qos);
    dds_delete_qos(qos);
    HILUMI_RETURN_IF_ERROR(status.WithContext("topic '" + spec.topic_name + "'"));
    return std::unique_ptr<RawReader>(std::move(reader));
  }

 private:
  explicit CycloneBackend(std::shared_ptr<CycloneParticipant> participant)
      : participant_(std::move(participant)) {}

  std::shared_ptr<CycloneParticipant> participant_;
};

}  // namespace

Result<std::unique_ptr<Backend>> CreateCycloneDdsBackend(const ParticipantOptions& options) {
  return CycloneBackend::Create(options);
}

}  // namespace hilumi::transport
