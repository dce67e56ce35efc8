// QoS profiles named by purpose. Every topic in hilumi uses one of these; the
// table in docs/topics.md says which and why. Both backends translate a
// profile to the same DDS policies, so Fast DDS and Cyclone DDS endpoints of
// one topic always match.
//
// Threading: constants and pure functions; thread-safe.
#ifndef HILUMI_TRANSPORT_QOS_H_
#define HILUMI_TRANSPORT_QOS_H_

#include <cstdint>
#include <string_view>

namespace hilumi::transport {

enum class QosProfile {
  // Camera/pose stream: BEST_EFFORT, VOLATILE, writer KEEP_LAST 1, reader
  // KEEP_LAST 4 (frames that arrive while the executor is busy wait instead
  // of replacing each other). A late frame is worthless; the station spool,
  // not the network, is the record.
  kSensorStream,
  // Requests and their replies (inference, leases, admin): RELIABLE,
  // VOLATILE, writer KEEP_LAST 16, reader KEEP_LAST 256 (one reader takes
  // the requests of every station). Retried at the application level by
  // deadline; a full server answers RESOURCE_EXHAUSTED instead of queueing.
  kRequestReply,
  // Presence of a process (server, station status): keyed per server or
  // station; RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 1 per instance on both
  // sides, AUTOMATIC liveliness with a 1 s lease so a dead process is
  // noticed within about a second.
  kPresence,
  // Latest state that late joiners need (round state, model versions):
  // RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 8.
  kState,
  // Events that must arrive but need no history (operator cues, lease
  // returns, acks): RELIABLE, VOLATILE, KEEP_LAST 64.
  kEvent,
  // Bulk transfer (segment manifests and chunks): RELIABLE, VOLATILE,
  // KEEP_ALL with at most 64 samples in a writer's or reader's history on
  // both vendors, so a writer blocks (bounded) rather than drops when
  // readers lag, and buffers the same amount whichever vendor it is.
  kBulk,
};

// The DDS policies a profile stands for.
struct QosSettings {
  bool reliable = true;
  bool transient_local = false;
  bool keep_all = false;
  int32_t writer_depth = 1;         // KEEP_LAST depth of writers (ignored if keep_all)
  int32_t reader_depth = 1;         // KEEP_LAST depth of readers (ignored if keep_all)
  int64_t liveliness_lease_ms = 0;  // AUTOMATIC liveliness lease; 0 = infinite
  int64_t max_blocking_ms = 1000;   // how long a reliable write may block on a full history
  int32_t max_samples = 0;          // resource limit on every history (0 = none; KEEP_ALL only)
  int64_t heartbeat_ms = 100;       // reliable writers' heartbeat period (repair latency)
  // Fast DDS: write() sends on the caller's thread (true) or hands the sample
  // to a background thread (false). Synchronous measured faster at every
  // size, see docs/performance.md; Cyclone always sends synchronously.
  bool synchronous_publish = true;
};

QosSettings SettingsFor(QosProfile profile);

// "sensor_stream", "request_reply", ...
std::string_view QosProfileName(QosProfile profile);

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_QOS_H_
