// Private: factory functions of the three backends. Options are validated by
// CreateBackend() before these are called.
#ifndef HILUMI_TRANSPORT_SRC_BACKENDS_H_
#define HILUMI_TRANSPORT_SRC_BACKENDS_H_

#include <memory>
#include <string>

#include "hilumi/transport/backend.h"

namespace hilumi::transport {

Result<std::unique_ptr<Backend>> CreateFastDdsBackend(const ParticipantOptions& options);
Result<std::unique_ptr<Backend>> CreateCycloneDdsBackend(const ParticipantOptions& options);
Result<std::unique_ptr<Backend>> CreateInProcessBackend(const ParticipantOptions& options);

// RTPS well-known port of participant `index`'s unicast discovery traffic on
// `domain` (PB 7400, DG 250, PG 2, d1 10): the same in both vendors.
inline uint32_t DiscoveryUnicastPort(uint32_t domain, uint32_t index) {
  return 7400 + 250 * domain + 10 + 2 * index;
}

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_SRC_BACKENDS_H_
