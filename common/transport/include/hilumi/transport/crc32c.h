// CRC-32C (Castagnoli), the checksum of every segment chunk on the wire:
// reflected polynomial 0x82F63B78, initial value and final xor 0xFFFFFFFF, as
// in iSCSI (RFC 3720) and SCTP. Crc32c("123456789") == 0xE3069283.
//
// Uses the SSE 4.2 crc32 instruction when the CPU has it (all x86-64 CPUs
// since 2008), a table otherwise; both give the same values.
// Threading: pure functions; thread-safe.
#ifndef HILUMI_TRANSPORT_CRC32C_H_
#define HILUMI_TRANSPORT_CRC32C_H_

#include <cstdint>
#include <span>

namespace hilumi::transport {

// CRC-32C of `data`. To checksum in pieces, pass the previous result as
// `crc`: Crc32c(b, Crc32c(a)) == Crc32c(a + b).
uint32_t Crc32c(std::span<const uint8_t> data, uint32_t crc = 0);

// The table version alone (for tests that compare the two).
uint32_t Crc32cPortable(std::span<const uint8_t> data, uint32_t crc = 0);

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_CRC32C_H_
