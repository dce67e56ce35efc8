#include "hilumi/transport/qos.h"

namespace hilumi::transport {

QosSettings SettingsFor(QosProfile profile) {
  QosSettings s;
  switch (profile) {
    case QosProfile::kSensorStream:
      s.reliable = false;
      s.writer_depth = 1;
      // A few, not 1: the executor takes samples some time after they
      // arrive, and with depth 1 every frame that lands meanwhile replaced
      // the one before (measured on Fast DDS at 2000 frames/s: 10.5% lost
      // with depth 1, 2.1% with 8; docs/performance.md).
      s.reader_depth = 4;
      break;
    case QosProfile::kRequestReply:
      s.writer_depth = 16;
      s.reader_depth = 256;
      break;
    case QosProfile::kPresence:
      s.transient_local = true;
      // Keyed topics: depths are per instance (per server, per station).
      s.writer_depth = 1;
      s.reader_depth = 1;
      s.liveliness_lease_ms = 1000;
      break;
    case QosProfile::kState:
      s.transient_local = true;
      s.writer_depth = 8;
      s.reader_depth = 64;
      break;
    case QosProfile::kEvent:
      s.writer_depth = 64;
      s.reader_depth = 64;
      break;
    case QosProfile::kBulk:
      s.keep_all = true;
      s.max_samples = 64;
      s.max_blocking_ms = 5000;
      break;
  }
  return s;
}

std::string_view QosProfileName(QosProfile profile) {
  switch (profile) {
    case QosProfile::kSensorStream:
      return "sensor_stream";
    case QosProfile::kRequestReply:
      return "request_reply";
    case QosProfile::kPresence:
      return "presence";
    case QosProfile::kState:
      return "state";
    case QosProfile::kEvent:
      return "event";
    case QosProfile::kBulk:
      return "bulk";
  }
  return "unknown";
}

}  // namespace hilumi::transport
